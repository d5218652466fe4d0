"""The bench where there is no kernel bus and no root: both programs in one process
on python-can's virtual bus (what make run falls back to)."""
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
