"""The README's failure table (hil_sim.experiments.failures.table) from outcomes: the worst
detection over the modes, where a moving mode never detects it, the harmless ones named."""
from hil_sim.experiments import failures as fm


def _o(failure, source, mode, detected_s, fault="fault: implausible_physics (x)", moved=0.2):
    seen = detected_s is not None
    return fm.Outcome(failure, source, mode, detected_s, fault if seen else "", moved if seen else 0.0,
                      True, True, "FAULT" if seen else mode.upper(), 0)


def test_the_worst_detection_over_the_modes_and_where_it_is_never_seen():
    rows = fm.table([_o("old frames", "DRIVE_Z_STATUS", "cooperation", None),
                     _o("old frames", "DRIVE_Z_STATUS", "autonomous", None),
                     _o("old frames", "DRIVE_Z_STATUS", "float", 0.0, moved=0.011),
                     _o("rail", "LOAD_CELL", "cooperation", 0.004, "fault: overload"),
                     _o("rail", "LOAD_CELL", "float", 0.012, "fault: overload", moved=0.32)])
    assert rows[2] == ("| old frames | DRIVE_Z_STATUS | 0 ms, never in cooperation, autonomous | "
                       "implausible_physics | 11 mm |")
    assert rows[3] == "| rail | LOAD_CELL | 12 ms | overload | 320 mm |"


def test_a_case_at_rest_is_named_harmless_not_never():
    assert ("frozen", "DRIVE_X_STATUS", "float") in fm.AT_REST
    rows = fm.table([_o("frozen", "DRIVE_X_STATUS", "float", None), _o("frozen", "DRIVE_X_STATUS", "cooperation", 0.1)])
    assert rows[2] == ("| frozen | DRIVE_X_STATUS | 100 ms (axis at rest in float: harmless there) | "
                       "implausible_physics | 200 mm |")
