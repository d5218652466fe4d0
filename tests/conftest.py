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
