import json
import os
import signal
import threading
import time
from pathlib import Path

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


#: batches that start in the background as soon as the tests are collected, when a selected
#: test needs them: name -> (nodeid prefix of the tests that use it, function(out folder))
EARLY: dict[str, tuple[str, object]] = {}
_started: dict[str, "_Background"] = {}


class _Background:
    """One early batch on a thread of its own (it waits on its subprocess: the GIL is free)."""

    def __init__(self, fn, out):
        self.out = out
        self._value = self._error = None
        self._group: int | None = None
        self._thread = threading.Thread(target=self._run, args=(fn, out), daemon=True)
        self._thread.start()

    def _run(self, fn, out):
        try:
            self._value = fn(out, self._started)
        except BaseException as exc:  # handed to the test that waits for it
            self._error = exc

    def _started(self, group: int) -> None:
        self._group = group

    def cancel(self) -> None:
        """The session ends with the batch still running (its tests deselected by -x, or
        interrupted): its process group killed, nothing left behind."""
        if self._thread.is_alive() and self._group is not None:
            try:
                os.killpg(self._group, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._thread.join(10)

    def result(self, timeout_s: float):
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise TimeoutError(f"the background batch in {self.out} still runs after {timeout_s:g} s")
        if self._error is not None:
            raise self._error
        return self._value


def register_early(name: str, nodeid_prefix: str, fn) -> None:
    """``fn(out, on_start)`` (``on_start(pid)`` with its subprocess's process group, so
    that the session's end can kill it) runs in the background from the end of collection on when a selected
    test's node ID starts with ``nodeid_prefix`` (the user-mode Linux lockstep batch: its
    own kernel on the second core while the rest of the suite runs on the first). With
    CRANE_EARLY_DIR set and a folder of the batch's name in it, the batch was started before
    this pytest (tests/early.py, by make test) and its result is waited for there."""
    EARLY[name] = (nodeid_prefix, fn)


class _Handed:
    """An early batch that ``make test`` started before this pytest (tests/early.py, its
    folder in CRANE_EARLY_DIR): waited for by its result file."""

    def __init__(self, folder: Path):
        self.out = folder

    def cancel(self) -> None:  # (make test stops it)
        pass

    def result(self, timeout_s: float):
        from drivers.uml import UmlResult

        end = time.monotonic() + timeout_s
        done, error = self.out / "result.json", self.out / "error"
        while not done.exists():
            if error.exists():
                raise RuntimeError(f"the early batch in {self.out}: {error.read_text()}")
            if time.monotonic() > end or not _alive(self.out / "pid"):
                if done.exists():
                    break
                raise TimeoutError(f"the early batch in {self.out} ended without a result, or still runs "
                                   f"after {timeout_s:g} s")
            time.sleep(0.5)
        data = json.loads(done.read_text())
        return None if data.get("none") else UmlResult(**data)


def _alive(pid_file: Path) -> bool:
    """The process named in ``pid_file`` still runs (no file yet: the launcher is starting)."""
    try:
        pid = int(pid_file.read_text())
    except (OSError, ValueError):
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def early(name: str, timeout_s: float):
    """(out folder, what ``fn`` returned) of an early batch, waited for; None when it
    was not started (its tests not selected, or collected too late)."""
    batch = _started.get(name)
    return None if batch is None else (batch.out, batch.result(timeout_s))


def wait_for_early_batches(timeout_s: float) -> None:
    """Wait until every early batch has ended (a real-time run wants the cores to itself)."""
    for batch in list(_started.values()):
        try:
            batch.result(timeout_s)
        except Exception:  # noqa: BLE001  (its own test reports it)
            pass


def pytest_collection_finish(session):
    handed = os.environ.get("CRANE_EARLY_DIR", "")
    for name, (prefix, fn) in EARLY.items():
        if name not in _started and any(item.nodeid.startswith(prefix) for item in session.items):
            folder = Path(handed) / name if handed else None
            if folder is not None and folder.is_dir():
                _started[name] = _Handed(folder)
            else:
                _started[name] = _Background(fn, session.config._tmp_path_factory.mktemp(name))


def pytest_sessionfinish(session, exitstatus):
    for batch in _started.values():
        batch.cancel()


#: the first pass's longest tests (and module fixtures), started first so that its two
#: workers do not end with one of them alone on them (ci80: the failure matrix's fixture,
#: 184 s, and the experiments' ran wherever the order put them)
LONG_FIRST = ("tests/test_supervision.py::test_every_failure", "tests/test_supervision.py::test_the_harmless",
              "tests/test_supervision.py::test_after_detection", "tests/test_experiments.py",
              "tests/test_fusion_tuning.py")


def pytest_collection_modifyitems(config, items):
    """The longest tests first (LONG_FIRST; the failure matrix's three on one worker, by
    their xdist group). Under ``make mutants`` (mutmut names the mutant in
    MUTANT_UNDER_TEST and runs in mutants/, beside its stats): the mutant's tests fastest
    first instead, so a killed mutant ends at its cheapest failing test rather than
    wherever the set's order put it (the verdicts are the same; the run over the six
    modules takes a fraction of the time)."""
    mutant = os.environ.get("MUTANT_UNDER_TEST", "")
    stats = Path("mutmut-stats.json")
    if "__mutmut_" not in mutant or not stats.exists():
        items.sort(key=lambda item: next((k for k, p in enumerate(LONG_FIRST) if item.nodeid.startswith(p)),
                                         len(LONG_FIRST)))
        return
    durations = json.loads(stats.read_text()).get("duration_by_test", {})
    items.sort(key=lambda item: (durations.get(item.nodeid, 0.0), item.nodeid))


def pytest_configure(config):
    config.addinivalue_line("markers", "breaks_invariants: the test makes the firmware's commands break a SPEC 14 "
                                       "invariant on purpose (the shared checker does not fail it)")
    config.addinivalue_line("markers", "known_violation(kind, why): the run breaks the invariant ``kind`` (its "
                                       "violations' prefix, e.g. intent) in a way the README lists as not met; the "
                                       "checker still fails every other kind, and fails the test if ``kind`` is not "
                                       "broken any more (the mark is then to go)")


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
    known = request.node.get_closest_marker("known_violation")
    if known is not None:
        kind = known.args[0] + ":"
        assert any(what.startswith(kind) for _, what in broken), \
            f"marked known_violation({known.args[0]!r}) but no such violation any more: {known.args[1]}"
        broken = [v for v in broken if not v[1].startswith(kind)]
    assert not broken, f"SPEC 14 invariants broken in a lockstep run: {broken[:5]}"
