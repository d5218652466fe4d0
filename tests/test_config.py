import pytest

from drivers.dbc import PERIOD_S
from firmware import config as cfgmod
from firmware.config import Config, ConfigError


def test_default_file_loads_and_equals_the_defaults():
    assert cfgmod.load() == Config()


def test_default_file_is_the_commented_defaults():
    assert cfgmod.DEFAULT_PATH.read_text() == cfgmod.defaults_as_toml()
    text = cfgmod.DEFAULT_PATH.read_text()
    keys = [line for line in text.splitlines() if "=" in line and not line.startswith("#")]
    comments = [line for line in text.splitlines() if line.startswith("# ") and "allowed" in line]
    assert len(keys) == len(comments) > 60


def test_paper_defaults():
    c = Config()
    assert PERIOD_S == 0.002  # 500 Hz, the DBC's SYNC
    assert c.horizontal.zeta == 0.9 and c.angle_processing.deadband_deg == 1.0
    assert c.geometry.accel_distance_m == 0.9 and c.mass.rating_kg == 45.0
    assert (c.geometry.workspace_x_m, c.geometry.workspace_y_m) == (3.3, 2.15)
    assert c.float.max_length_m - c.float.min_length_m == pytest.approx(1.0)
    assert c.horizontal.reference_tau_s == 0.8


def test_each_bad_field_gives_one_message_naming_field_value_and_what_is_allowed():
    with pytest.raises(ConfigError) as err:
        cfgmod.from_dict({"horizontal": {"zeta": 5.0, "controller": "pid"},
                          "kalman": {"model": 3}, "safety": {"overrun_limit": 2.5},
                          "angle_processing": {"sway_path": "yes"}})
    problems = err.value.problems
    assert len(problems) == 5
    assert "horizontal.zeta = 5.0: must be in [0.05, 2]" in problems
    assert "horizontal.controller = 'pid': must be one of adaptive, fixed_gain" in problems
    assert any(p.startswith("kalman.model = 3: must be one of") for p in problems)
    assert "safety.overrun_limit = 2.5: must be an integer" in problems
    assert "angle_processing.sway_path = 'yes': must be true or false" in problems


def test_unknown_keys_and_sections_are_errors():
    with pytest.raises(ConfigError) as err:
        cfgmod.from_dict({"horizontal": {"zetta": 0.9}, "horizontl": {}})
    text = str(err.value)
    assert "horizontal.zetta: unknown key" in text and "[horizontl]: unknown section" in text


def test_open_bounds_and_cross_checks():
    with pytest.raises(ConfigError, match=r"cooperation_omega_ratio = 1.0: must be in \(1, 10\]"):
        cfgmod.from_dict({"horizontal": {"cooperation_omega_ratio": 1.0}})
    with pytest.raises(ConfigError, match="stop_deceleration_mps2"):
        cfgmod.from_dict({"safety": {"stop_deceleration_mps2": 3.0}})
    with pytest.raises(ConfigError, match="float.min_length_m"):
        cfgmod.from_dict({"float": {"min_length_m": 2.0, "max_length_m": 1.9}})


def test_a_file_with_bad_toml_or_missing_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[horizontal\nzeta = 0.9\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        cfgmod.load(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        cfgmod.load(tmp_path / "missing.toml")


def test_partial_file_overrides_only_what_it_says(tmp_path):
    f = tmp_path / "site.toml"
    f.write_text("[horizontal]\nzeta = 0.5\n[kalman]\nmodel = \"kinematic3\"\n")
    c = cfgmod.load(f)
    assert c.horizontal.zeta == 0.5 and c.kalman.model == "kinematic3"
    assert c.limits == Config().limits


def test_with_validates():
    assert Config().with_(horizontal={"zeta": 0.4}).horizontal.zeta == 0.4
    with pytest.raises(ConfigError):
        Config().with_(horizontal={"zeta": -1})


def test_a_config_error_keeps_its_problems_across_processes():
    """Raised in a worker process (a ProcessPoolExecutor's), it arrived as one problem per
    letter of its message ("configuration: c; o; m; ...")."""
    import pickle

    from drivers.schema import ConfigError

    err = pickle.loads(pickle.dumps(ConfigError(["a.b = 2: must be in [0, 1]"], "site.toml")))
    assert err.problems == ["a.b = 2: must be in [0, 1]"] and err.source == "site.toml"
    assert str(err) == "site.toml: a.b = 2: must be in [0, 1]"
