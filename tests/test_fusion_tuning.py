"""The fusion confidences from data (hil_sim.experiments.fusion_tuning): each term's
error against the simulator's truth is what the sensors put into it."""
import numpy as np

from firmware.config import Config
from hil_sim.experiments import cases, fusion_tuning


def _errors(seed=17, **sections):
    base = cases.scenario
    def noisy(*a, **kw):
        return base(*a, **{**kw, **sections})
    cases.scenario = noisy
    try:
        tr = cases.e6_run(seed=seed)
    finally:
        cases.scenario = base
    return fusion_tuning.term_errors(tr, Config().geometry.accel_distance_m)


def test_each_terms_error_is_its_sensors_and_the_accelerometers_noise_shows_in_e5_alone():
    quiet = _errors()
    rms = {k: float(np.sqrt(np.mean(v * v))) for k, v in quiet.items()}
    # kinematics the firmware computes from good angles: gravity and the centripetal
    # term are known far better than the drum's second derivative or the accelerometer
    assert rms["e3"] < rms["e2"] < rms["e1"]
    assert rms["e4"] < rms["e1"] and rms["e3"] < 0.01
    # and the accelerometer's error is its noise and bias: twice the noise density, about
    # twice the noise part of its error, nothing else moves
    loud = _errors(accelerometer={"noise_z_ug_per_rthz": 700.0})
    r2 = {k: float(np.sqrt(np.mean(v * v))) for k, v in loud.items()}
    noise = lambda e: float(np.std(e))  # (the bias is the mean)  # noqa: E731
    assert 1.6 < noise(loud["e5"]) / noise(quiet["e5"]) < 2.4
    for k in ("e1", "e2", "e3", "e4"):
        assert abs(r2[k] - rms[k]) <= 0.25 * rms[k] + 1e-4, k


def test_the_procedure_writes_the_sigmas_it_prints(tmp_path, monkeypatch):
    monkeypatch.setattr("sys.argv", ["fusion_tuning", "--out", str(tmp_path), "--seeds", "17"])
    assert fusion_tuning.main() == 0
    import json
    import tomllib
    result = json.loads((tmp_path / "sigmas.json").read_text())
    toml = tomllib.loads((tmp_path / "sigmas.toml").read_text())["vertical"]
    for k in fusion_tuning.TERMS:
        rms = result["terms"][k]["rms_mps2"]
        assert rms > 0 and result["terms"][k]["samples"] > 1000
        assert toml[f"sigma_{k}_mps2"] == float(f"{rms:.2g}")
