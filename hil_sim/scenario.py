"""Scenarios are data: a TOML file says the payload, the gantry, the sensors,
the pendant, the operator's script and the faults to inject.

Validated like the firmware configuration: every bad field is named with its
value and what is allowed, unknown keys are errors. Sensor noise, offsets and
drifts come from the parts' datasheets and are fixed here, never tuned to make
an experiment come out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.schema import ConfigError, build, build_sections, choice, flag, num, read_toml, text
from firmware.inputs import SOURCE_NAMES

SCENARIO_DIR = Path(__file__).parent / "scenarios"
INF = math.inf


@dataclass(frozen=True)
class RunSection:
    name: str = text("unnamed")
    duration_s: float = num(10.0, 0.0, 1e6, lo_open=True)
    seed: int = num(1, 0, 2 ** 31)


@dataclass(frozen=True)
class PayloadSection:
    mass_kg: float = num(45.0, 0.1, 500.0)
    cable_length_m: float = num(1.25, 0.3, 5.0, doc="L_c at the start: pivot to attachment")
    cm_offset_m: float = num(0.1, 0.0, 2.0, doc="delta_cm: attachment to centre of mass")


@dataclass(frozen=True)
class GantrySection:
    x_m: float = num(1.65, 0.0, 50.0)
    y_m: float = num(1.075, 0.0, 50.0)
    mass_x_kg: float = num(350.0, 1.0, 1e5, doc="bridge moving mass (paper: about 350 kg)")
    mass_y_kg: float = num(170.0, 1.0, 1e5, doc="trolley moving mass (paper: about 170 kg)")
    friction_x_Nspm: float = num(30.0, 0.0, 1e5, doc="viscous friction of the bridge (assumed, typical)")
    friction_y_Nspm: float = num(20.0, 0.0, 1e5, doc="viscous friction of the trolley (assumed, typical)")
    coulomb_x_N: float = num(40.0, 0.0, 1e4, doc="Coulomb friction of the bridge's drive train (gearbox, "
                             "pinion, seals), kinetic (assumed, typical: about 1 % of the drive's force limit)")
    coulomb_y_N: float = num(25.0, 0.0, 1e4, doc="Coulomb friction of the trolley's drive train, kinetic "
                             "(assumed, typical)")
    rolling_coefficient: float = num(0.005, 0.0, 0.1, doc="rolling resistance of the wheels on their rails "
                                     "per newton of load, (cart + payload) g, on bridge and trolley (assumed, "
                                     "typical: crane design tables give 3-7 N/kN for wheels on rolling bearings)")
    breakaway_ratio: float = num(1.5, 1.0, 5.0, doc="static (breakaway) over kinetic Coulomb friction: a cart "
                                 "at rest moves only once the force on it exceeds this times its Coulomb "
                                 "friction (assumed, typical Stribeck ratio of greased gears and bearings)")
    hold_carts: bool = flag(False, doc="carts clamped (physics tests)")


@dataclass(frozen=True)
class DrivesSection:
    bandwidth_hz: float = num(15.0, 0.1, 200.0, doc="cart velocity loop")
    force_max_N: float = num(2500.0, 1.0, 1e6)
    accel_max_mps2: float = num(3.0, 0.01, 100.0)
    quick_stop_mps2: float = num(2.5, 0.01, 100.0)
    watchdog_s: float = num(0.05, 0.004, 10.0, doc="no valid command this long: quick stop")
    heartbeat_consumer_s: float = num(0.03, 0.004, 10.0, doc="the drives' consumer time of the firmware's "
                                      "heartbeat (0x1016, the network plan's 30 ms) as commissioned: silent this "
                                      "long after it was first heard, each drive does what 0x6007 says (a quick "
                                      "stop) and sends EMCY 0x8130. The firmware's start-up writes its own "
                                      "([drives] drive_consumer_s) over it")
    winch_bandwidth_hz: float = num(20.0, 0.1, 200.0, doc="winch velocity loop (PI on the drum's inertia "
                                    "and the payload)")
    winch_accel_max_mps2: float = num(3.0, 0.01, 100.0, doc="the winch drive's reference ramp")
    winch_mass_kg: float = num(20.0, 0.5, 1e4, doc="motor, gearbox and drum inertia seen at the cable, "
                               "J / r^2 (assumed, typical: a 750 W servo of 1.5e-4 kg m^2 through 10:1 onto the "
                               "0.2 m drum gives 15 kg, the drum and gearbox the rest)")
    winch_force_max_N: float = num(2200.0, 1.0, 1e6, doc="winch torque limit at the cable (assumed, typical: "
                                   "3 x the rated 2.4 N m of that servo, 10:1, drum radius 31.8 mm)")
    winch_friction_Nspm: float = num(50.0, 0.0, 1e5, doc="winch viscous friction at the cable (assumed, typical)")
    winch_coulomb_N: float = num(15.0, 0.0, 1e4, doc="winch gearbox Coulomb friction at the cable (assumed, "
                                 "typical)")
    cart_count_m: float = num(1e-5, 1e-7, 1e-2, doc="cart drive encoder resolution: a 4096-count motor encoder "
                              "through 5:1 onto a 0.2 m pinion circumference gives 9.8 um (assumed, typical; the "
                              "DBC's 10 um LSB)")
    winch_count_m: float = num(1e-5, 1e-7, 1e-2, doc="winch drive encoder resolution: the servo's 4096-count "
                               "motor encoder through the 10:1 gearbox onto the 0.2 m drum circumference gives 4.9 um "
                               "(assumed, typical), as the status frame's 10 um LSB carries it; the winch sensor "
                               "node's own drum encoder is the coarse 50 um one")
    feedback_delay_cycles: int = num(1, 0, 10, doc="transport delay of a drive's reported position and velocity "
                                     "in periods (the drive latches at one SYNC, sends at the next)")
    product_code: int = num(0x402, 0, 0xFFFF_FFFF, doc="the drives' product code, 0x1018:02 (the shipped EDS's "
                            "0x402): another is a drive the firmware's start-up refuses, as a wrong drive fitted")
    cyclic_sync_velocity: bool = flag(True, doc="the drives support cyclic synchronous velocity (0x6060 = 9); "
                                      "without it a write of 9 is refused (SDO abort 0x06090030), as a drive "
                                      "with profile velocity only refuses it")


@dataclass(frozen=True)
class AngleSensorSection:
    encoder_zero1_counts: int = num(137, -1000, 1000, doc="count at power-up (arbitrary zero)")
    encoder_zero2_counts: int = num(-52, -1000, 1000)
    hall_offset1_rad: float = num(0.004, -0.2, 0.2)
    hall_offset2_rad: float = num(-0.003, -0.2, 0.2)
    hall_gain1: float = num(1.02, 0.5, 1.5)
    hall_gain2: float = num(0.985, 0.5, 1.5)
    hall_cubic_per_rad2: float = num(0.05, -5.0, 5.0, doc="nonlinearity: h = g theta (1 + k theta^2)")
    hall_noise_deg: float = num(0.3, 0.0, 10.0)
    vibration_deg: float = num(0.05, 0.0, 5.0, doc="small fast cable vibration on the angle (amplitude; "
                               "its peak rate is 2 pi f A: 0.2 deg at 9 Hz gives 11.3 deg/s, beyond an 8 deg/s "
                               "rate limiter; tests/data/scenarios/vibration_rate.toml)")
    vibration_hz: float = num(9.0, 0.1, 200.0)
    vibration_phase_deg: float = num(-1.0, -1.0, 360.0, doc="the vibration's phase at t = 0; -1: drawn from "
                                     "the run's seed (one phase for all would meet a let-go at the same "
                                     "point of the vibration on every seed)")


@dataclass(frozen=True)
class WinchSensorSection:
    hall_noise_m: float = num(0.003, 0.0, 1.0)
    hall_offset_m: float = num(0.002, -0.5, 0.5)


@dataclass(frozen=True)
class LoadCellSection:
    noise_N: float = num(0.5, 0.0, 100.0)
    filter_hz: float = num(0.0, 0.0, 1000.0, doc="first-order low-pass of the load cell's amplifier (0: none; "
                           "assumed, typical amplifiers 10-500 Hz)")
    full_scale_deflection_mm: float = num(0.25, 0.001, 10.0, doc="the load cell's deflection at its 200 lbf "
                                          "(889.6 N) rating, in series with the rope when [rope] elastic: "
                                          "0.25 mm (0.010 in), the nominal full-scale deflection S-beam cells "
                                          "of this size (Omega LC101/LC111 class) list, gives 3.6 MN/m "
                                          "(assumed from that class's datasheets, not measured on our part)")


@dataclass(frozen=True)
class RopeSection:
    elastic: bool = flag(True, doc="the wire rope as an axial spring-damper in series with the load cell "
                         "(hil_sim/plant.py); false: the rigid cable")
    diameter_mm: float = num(6.0, 1.0, 50.0, doc="nominal diameter d of the wire rope (6 mm 6x19, fibre core)")
    metallic_factor: float = num(0.384, 0.2, 0.8, doc="C in the rope's metallic cross-section A = C d^2: 0.384 "
                                 "for 6x19 with a fibre core (the calculation factors of EN 12385-4 as rope "
                                 "makers tabulate them, e.g. Vornbaeumen's technical notes; fill factor "
                                 "C / (pi/4) = 0.49); 13.8 mm^2 at 6 mm")
    modulus_GPa: float = num(90.0, 10.0, 210.0, doc="the rope's effective (apparent) axial modulus on its metallic "
                             "area: stranded six-strand ropes lie about 90-110 kN/mm^2 in wire-rope handbooks "
                             "(Feyrer, Wire Ropes; rope makers' technical notes), the lower end for a fibre "
                             "core and a used rope past its constructional stretch; the steel wire's own is 196-210")
    damping_ratio: float = num(0.03, 0.0, 0.5, doc="structural damping of the axial mode, a ratio of critical: "
                               "the friction between the wires and strands (assumed, 2-5 % is the order "
                               "measured on stranded steel ropes; taken as a loss factor 2 zeta, the same "
                               "ratio whatever the masses on the rope's ends)")


@dataclass(frozen=True)
class AccelerometerSection:
    distance_m: float = num(0.9, 0.05, 5.0, doc="L_a")
    noise_xy_ug_per_rthz: float = num(280.0, 0.0, 1e5, doc="ADXL330 datasheet")
    noise_z_ug_per_rthz: float = num(350.0, 0.0, 1e5, doc="ADXL330 datasheet")
    bandwidth_hz: float = num(250.0, 1.0, 5000.0, doc="band of the white noise at the output filter's input "
                              "(the 500 Hz sampling's Nyquist)")
    bias_mps2: float = num(0.03, -5.0, 5.0, doc="axial bias at power-up")
    bias_walk_mps2_per_rts: float = num(0.002, 0.0, 1.0, doc="bias random walk (drift)")
    filter_hz: float = num(50.0, 0.5, 1600.0, doc="output low-pass, first order, set by the filter capacitor: "
                           "f = 5 uF / C (ADXL330 datasheet), 0.1 uF gives 50 Hz")
    gain_x: float = num(1.03, 0.8, 1.2, doc="sensitivity over nominal, X: the ADXL330 datasheet gives 270-330 "
                        "mV/g about 300 (+-10 %); a sample, not the worst case")
    gain_y: float = num(0.975, 0.8, 1.2, doc="sensitivity over nominal, Y (a sample within +-10 %)")
    gain_z: float = num(1.02, 0.8, 1.2, doc="sensitivity over nominal, Z (a sample within +-10 %)")
    cross_xy: float = num(0.008, -0.05, 0.05, doc="cross-axis sensitivity: Y's share in X's output (ADXL330 "
                          "datasheet: +-1 % typical; allowed here up to +-5 %); a sample")
    cross_xz: float = num(-0.006, -0.05, 0.05, doc="Z's share in X's output (a sample)")
    cross_yx: float = num(-0.004, -0.05, 0.05, doc="X's share in Y's output (a sample)")
    cross_yz: float = num(0.01, -0.05, 0.05, doc="Z's share in Y's output (a sample)")
    cross_zx: float = num(0.005, -0.05, 0.05, doc="X's share in Z's output (a sample)")
    cross_zy: float = num(-0.007, -0.05, 0.05, doc="Y's share in Z's output (a sample)")
    draw_part: bool = flag(False, doc="draw the gains (uniform within +-10 %) and the cross-axis shares (within "
                           "+-2 %) from the run's seed instead of the sample above")
    tempco_xy_mps2_per_K: float = num(0.8e-3 * 9.80665, -0.1, 0.1, doc="0 g offset drift with temperature, X "
                                      "and Y (ADXL330 datasheet: of the order of 1 mg/degC; a sample)")
    tempco_z_mps2_per_K: float = num(-1.0e-3 * 9.80665, -0.1, 0.1, doc="0 g offset drift with temperature, Z")
    warmup_K: float = num(4.0, -50.0, 50.0, doc="temperature rise of the sensor after power-up, reached "
                          "exponentially (assumed, typical self-heating of a sealed housing)")
    warmup_time_s: float = num(300.0, 1.0, 1e6, doc="time constant of that warm-up (assumed, typical)")


@dataclass(frozen=True)
class PendantSection:
    deadman: bool = flag(True)
    mode: str = choice("none", ("none", "idle", "cooperation", "autonomous"))
    float_on: bool = flag(False)


@dataclass(frozen=True)
class Sections:
    run: RunSection = field(default_factory=RunSection)
    payload: PayloadSection = field(default_factory=PayloadSection)
    gantry: GantrySection = field(default_factory=GantrySection)
    drives: DrivesSection = field(default_factory=DrivesSection)
    angle_sensor: AngleSensorSection = field(default_factory=AngleSensorSection)
    winch_sensor: WinchSensorSection = field(default_factory=WinchSensorSection)
    load_cell: LoadCellSection = field(default_factory=LoadCellSection)
    rope: RopeSection = field(default_factory=RopeSection)
    accelerometer: AccelerometerSection = field(default_factory=AccelerometerSection)
    pendant: PendantSection = field(default_factory=PendantSection)


MODES = ("none", "idle", "cooperation", "autonomous")


@dataclass(frozen=True)
class PendantEvent:
    at_s: float = num(0.0, 0.0, 1e6)
    deadman: str = choice("keep", ("keep", "on", "off"))
    mode: str = choice("keep", ("keep", *MODES))
    float_on: str = choice("keep", ("keep", "on", "off"))
    fault_reset: str = choice("keep", ("keep", "on", "off"))
    stop: str = choice("keep", ("keep", "on", "off"))
    target_x_m: float = num(math.nan, 0.0, 6.5)
    target_y_m: float = num(math.nan, 0.0, 6.5)
    target_length_m: float = num(math.nan, 0.0, 4.0, doc="autonomous target cable length (0: none)")
    when_ready: bool = flag(False, doc="not before the firmware reports IDLE (its FW_STATUS): an operator who "
                                       "waits for the ready lamp (a start-up slowed by a loaded machine); the "
                                       "script waits with him: the events, the operator's actions and the "
                                       "faults written after it come as much later (the truth's script_t_s "
                                       "is the scenario's clock); while he waits nothing scripted acts, and "
                                       "after 10 s he presses anyway")


@dataclass(frozen=True)
class OperatorAction:
    kind: str = choice("steady", ("impulse", "steady", "hold_speed", "arm"),
                       doc="hold_speed: a force source (force from the delayed speed error); arm: a "
                           "person holding the payload through a compliant arm (hil_sim/operator_model.py)")
    start_s: float = num(0.0, 0.0, 1e6)
    duration_s: float = num(0.1, 0.0, 1e6)
    force_x_N: float = num(0.0, -2000.0, 2000.0)
    force_y_N: float = num(0.0, -2000.0, 2000.0)
    force_z_N: float = num(0.0, -2000.0, 2000.0)
    speed_x_mps: float = num(0.0, -2.0, 2.0)
    speed_y_mps: float = num(0.0, -2.0, 2.0)
    speed_z_mps: float = num(0.0, -2.0, 2.0, doc="payload up positive")
    gain_Nspm: float = num(150.0, 0.0, 1e5, doc="human model: force per speed error")
    integral_gain_Nspm_per_s: float = num(0.0, 0.0, 1e5,
                                          doc="human model: force per integrated speed error (a person "
                                              "who keeps pushing harder until he gets the speed)")
    max_force_N: float = num(80.0, 0.0, 2000.0)
    delay_s: float = num(0.15, 0.0, 2.0, doc="human reaction delay")
    arm_stiffness_Npm: float = num(400.0, 1.0, 1e5, doc="arm: stiffness between hand and payload")
    arm_damping_Nspm: float = num(25.0, 0.0, 1e4, doc="arm: damping between hand and payload")
    hand_bandwidth_hz: float = num(0.8, 0.05, 20.0, doc="arm: how briskly the person brings his hand "
                                                        "to the speed he wants (critically damped)")
    correction_gain: float = num(0.1, 0.0, 10.0, doc="arm: hand speed added per m/s of payload speed "
                                                      "error seen a reaction delay ago")


#: the frames the nodes send: those the firmware listens to
FRAME_SOURCES = SOURCE_NAMES


@dataclass(frozen=True)
class FaultAction:
    kind: str = choice("drop", ("drop", "delay", "repeat", "corrupt", "stuck", "drift", "offset", "noise",
                                "rail", "old", "drive_fault", "drive_stall", "forge", "overload", "slack",
                                "sim_crash", "drive_reboot", "heartbeat_loss", "encoder_counts", "encoder_slip"),
                       doc="stuck: the frame's values frozen, its counter live; offset, noise, rail: a step, a "
                           "noise burst or the DBC rail on the source's analogue value (a drive: its position); "
                           "old: after each of the source's frames, its frame of delay_cycles ago once more; drive_stall: "
                           "the axis stops following its commands (a jam) while its drive reports operation "
                           "enabled; forge: a node sends the firmware's own DRIVE_<source>_CMD, enabled, at "
                           "offset m/s, with a good CRC and counter (its drive hears it too); sim_crash: "
                           "the simulator process dies on the spot (SIGKILL) at start_s; drive_reboot: the "
                           "drive resets at start_s (boot-up, then NMT pre-operational: no PDOs, its position "
                           "counted from 0 again) until an NMT start; heartbeat_loss: the drive sends no "
                           "heartbeat while active (its PDOs go on); encoder_counts: the theta1 encoder "
                           "jumps by offset (rad, in whole counts) and stays there (counts lost or gained); "
                           "encoder_slip: it loses drift_per_s (rad/s, in whole counts) from start_s on")
    start_s: float = num(0.0, 0.0, 1e6)
    duration_s: float = num(INF, 0.0, INF)
    source: str = choice("CABLE_ANGLE", (*FRAME_SOURCES, "X", "Y", "Z"))
    delay_cycles: int = num(5, 1, 10000)
    drift_per_s: float = num(0.01, -1e3, 1e3, doc="rad/s, m/s, N/s or m/s^2/s by source")
    offset: float = num(0.05, -1e3, 1e3, doc="offset step (rad, m, N or m/s^2 by source)")
    noise: float = num(0.05, 0.0, 1e3, doc="noise burst, 1 sigma (rad, m, N or m/s^2 by source)")
    extra_mass_kg: float = num(20.0, -1000.0, 1000.0, doc="overload: mass added (negative: taken off)")
    extra_force_N: float = num(30.0, 0.0, 5000.0, doc="slack: lift this much beyond the weight")

    def active(self, t: float) -> bool:
        eps = 1e-9  # times are whole periods: do not let rounding move a window's edge
        return self.start_s - eps <= t < self.start_s + self.duration_s - eps


@dataclass(frozen=True)
class Scenario:
    sections: Sections
    pendant_events: tuple[PendantEvent, ...]
    operator: tuple[OperatorAction, ...]
    faults: tuple[FaultAction, ...]
    source: str = "scenario"

    def __getattr__(self, name: str):
        return getattr(self.sections, name)


_LISTS = {"pendant_events": PendantEvent, "operator": OperatorAction, "faults": FaultAction}


#: the sources a drift fault can act on (the sensors with an analogue value)
DRIFT_SOURCES = ("CABLE_ANGLE", "WINCH_SENSOR", "LOAD_CELL", "ACCELEROMETER")
#: the analogue value an offset, noise or rail fault acts on, per source (a drive's TPDO1
#: carries its position in counts: the fault's offset and noise are given in metres)
ANALOGUE = {"CABLE_ANGLE": "theta1_hall_rad", "WINCH_SENSOR": "cable_hall_m", "LOAD_CELL": "tension_N",
            "ACCELEROMETER": "accel_z_mps2", "DRIVE_X_STATUS": "position_actual",
            "DRIVE_Y_STATUS": "position_actual", "DRIVE_Z_STATUS": "position_actual"}


def from_dict(data: dict[str, Any], source: str = "scenario") -> Scenario:
    if not isinstance(data, dict):
        raise ConfigError([f"must be a mapping of sections, not {type(data).__name__}"], source)
    problems: list[str] = []
    data = dict(data)
    lists = {}
    for key, cls in _LISTS.items():
        entries = data.pop(key, [])
        if not isinstance(entries, list):
            problems.append(f"{key}: must be an array of tables [[{key}]]")
            entries = []
        lists[key] = tuple(build(cls, e, f"{key}[{i}]", problems) if isinstance(e, dict) else
                           problems.append(f"{key}[{i}]: must be a table") for i, e in enumerate(entries))
    built = build_sections(Sections, data, problems)
    faults = lists["faults"]
    for i, f in enumerate(faults):
        if f is None:
            continue
        frame_kinds = ("drop", "delay", "repeat", "corrupt", "stuck", "drift", "offset", "noise", "rail", "old")
        if f.kind in frame_kinds and f.source not in FRAME_SOURCES:
            problems.append(f"faults[{i}].source = {f.source!r}: a {f.kind} fault needs a frame source")
        if f.kind == "drift" and f.source in FRAME_SOURCES and f.source not in DRIFT_SOURCES:
            problems.append(f"faults[{i}].source = {f.source!r}: a drift acts on {', '.join(DRIFT_SOURCES)}")
        if f.kind in ("offset", "noise", "rail") and f.source not in ANALOGUE:
            problems.append(f"faults[{i}].source = {f.source!r}: {f.kind} acts on {', '.join(ANALOGUE)}")
        if f.kind in ("encoder_counts", "encoder_slip") and f.source != "CABLE_ANGLE":
            problems.append(f"faults[{i}].source = {f.source!r}: a {f.kind} acts on CABLE_ANGLE's theta1 encoder")
        if f.kind in ("drive_fault", "drive_stall", "forge", "drive_reboot", "heartbeat_loss") \
                and f.source not in ("X", "Y", "Z"):
            problems.append(f"faults[{i}].source = {f.source!r}: a {f.kind} needs X, Y or Z")
    if problems:
        raise ConfigError(problems, source)
    return Scenario(Sections(**built), lists["pendant_events"], lists["operator"], faults, source)


def load(path: str | Path) -> Scenario:
    """A scenario by path, or by name from the shipped ones (``push_release``)."""
    p = Path(path)
    if not p.exists() and (SCENARIO_DIR / f"{path}.toml").exists():
        p = SCENARIO_DIR / f"{path}.toml"
    return from_dict(read_toml(p), str(p))


def shipped() -> list[Path]:
    return sorted(SCENARIO_DIR.glob("*.toml"))
