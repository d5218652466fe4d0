"""The bench where there is no kernel bus and no root: both programs in one process
on python-can's virtual bus (what make run falls back to)."""
from pathlib import Path

from hil_sim.bench import run_threads_virtual


def test_the_virtual_bench_runs_both_programs_and_records(tmp_path, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text('[run]\nname = "short"\nduration_s = 0.6\n')
    result = run_threads_virtual(str(scenario), tmp_path / "out", status_line=True)
    # real time: about 300 in 0.6 s, fewer on a loaded machine (136 in CI with four simulations
    # running beside it on the two cores)
    assert result.stats["cycles"] > 75
    truth = (tmp_path / "out" / "truth.csv").read_text().splitlines()
    assert len(truth) > 250 and truth[0].startswith("t_s,")
    assert (tmp_path / "out" / "signals.csv").read_text().startswith("t_s,theta1_rad")
    assert "STARTUP" in capsys.readouterr().err  # the live status line


def test_the_bench_runs_the_firmware_with_the_hil_tests_timing_limits_and_says_so(tmp_path, capsys):
    """make run's firmware: the product's configuration with the HIL tests' timing limits
    (a shared machine), said on the console; the product's own are unchanged."""
    from firmware import config as cfgmod
    from hil_sim import scenario as scmod
    from hil_sim.bench import _as_deployed
    deployed = _as_deployed(tmp_path)
    bench = cfgmod.load(deployed["config"])
    product = cfgmod.Config()
    hil = cfgmod.load(str(Path(__file__).parent / "data" / "hil_firmware.toml"))
    for section, key in (("safety", "overrun_limit"), ("safety", "late_wakeup_limit_s"),
                         ("safety", "sensor_timeout_cycles"), ("safety", "pendant_timeout_cycles"),
                         ("drives", "drive_consumer_s")):
        ours = getattr(getattr(bench, section), key)
        assert ours == getattr(getattr(hil, section), key) != getattr(getattr(product, section), key), key
    assert bench.kalman == product.kalman and bench.cooperation == product.cooperation
    assert "timing limits" in capsys.readouterr().out
    drives = scmod.load("demo").drives  # the simulated drives' watchdogs, as the HIL scenarios'
    assert drives.watchdog_s == drives.heartbeat_consumer_s == 0.2
