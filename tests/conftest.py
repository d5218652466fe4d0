import os

import pytest

from drivers.codec import Codec

ON_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def must_run_on_ci(ok: bool, reason: str) -> None:
    """Skip when a bus is missing here, but fail on CI, where it must run."""
    if ok:
        return
    if ON_CI:
        pytest.fail(f"required on CI but unavailable: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def codec() -> Codec:
    return Codec()


def pytest_configure(config):
    config.addinivalue_line("markers", "breaks_invariants: the test makes the firmware's commands break a SPEC 14 "
                                       "invariant on purpose (the shared checker does not fail it)")


@pytest.fixture(autouse=True)
def _invariants_hold_on_every_lockstep_run(request, monkeypatch):
    """SPEC 14 on every simulated run of the suite: each Lockstep made in a test
    checks the invariants on every period; any violation fails the test."""
    from hil_sim import lockstep

    made = []
    original = lockstep.Lockstep.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(lockstep.Lockstep, "__init__", init)
    yield
    if request.node.get_closest_marker("breaks_invariants"):
        return
    broken = [v for ls in made for v in ls.violations]
    assert not broken, f"SPEC 14 invariants broken in a lockstep run: {broken[:5]}"
