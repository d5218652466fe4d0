"""What a built wheel holds: every package of the tree, and the data files the
programs load at run time (the DBC, the default configuration, the scenarios)."""
import importlib.util
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dbc", "drivers", "firmware", "hil_sim")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    if importlib.util.find_spec("wheel") is None:
        pytest.skip("the wheel package is not installed (it comes with the test extra)")
    src = tmp_path_factory.mktemp("src")
    # a copy, so building leaves nothing in the work tree
    for name in (*PACKAGES, "pyproject.toml", "README.md"):
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy)(
            ROOT / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")}
                                        if (ROOT / name).is_dir() else {}))
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "--disable-pip-version-check", "-q", "-w", str(out), str(src)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (path,) = out.glob("*.whl")
    return zipfile.ZipFile(path)


def test_every_package_is_in_the_wheel(wheel):
    names = set(wheel.namelist())
    packages = sorted({str(p.parent.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")})
    assert "hil_sim/experiments" in packages
    missing = [p for p in packages if f"{p}/__init__.py" not in names]
    assert not missing, missing
    modules = [str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    assert not [m for m in modules if m not in names]


def test_the_data_files_are_in_the_wheel(wheel):
    names = set(wheel.namelist())
    data = ["dbc/crane.dbc", "dbc/cia402_drive.eds", "firmware/config/default.toml",
            *(str(p.relative_to(ROOT)) for p in (ROOT / "hil_sim" / "scenarios").glob("*.toml"))]
    assert len(data) > 5 and not [d for d in data if d not in names]


def test_the_crane_pc_does_not_need_matplotlib(wheel):
    meta = next(n for n in wheel.namelist() if n.endswith(".dist-info/METADATA"))
    requires = [line for line in wheel.read(meta).decode().splitlines() if line.startswith("Requires-Dist:")]
    plain = [r for r in requires if "extra ==" not in r]
    assert not [r for r in plain if "matplotlib" in r]
    assert any("matplotlib" in r and 'extra == "plot"' in r for r in requires)
    assert {"python-can", "cantools", "numpy", "filterpy", "canopen"} <= {r.split()[1].split(">")[0] for r in plain}
