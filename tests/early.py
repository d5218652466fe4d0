"""Run the suite's early batches in a process of their own, before pytest starts.

``make test`` starts this beside its first pass (the user-mode Linux lockstep batch is
deterministic and needs no quiet machine), so that the second pass, given the same folder
in CRANE_EARLY_DIR, finds the batch done instead of starting it and waiting for it
(the batch takes about six minutes; the second pass's own tests about three).

    python tests/early.py --out DIR tests/test_hil.py [...]

imports the named test modules (each registers its batches with ``register_early``),
runs every batch they registered into DIR/<name>, and leaves there ``result.json``
(written when the batch has ended) and ``pid`` (this process, while it runs).
"""
import argparse
import dataclasses
import importlib.util
import json
import os
import signal
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import conftest  # noqa: E402  (the registry the test modules fill)

RESULT = "result.json"


def write_result(folder: Path, value) -> None:
    """``value`` (a dataclass such as drivers.uml.UmlResult, or None) as result.json, whole or not at all."""
    data = {"none": True} if value is None else dataclasses.asdict(value)
    part = folder / (RESULT + ".part")
    part.write_text(json.dumps(data))
    part.replace(folder / RESULT)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("modules", nargs="+")
    args = p.parse_args()
    groups: list[int] = []  # the batches' own sessions (user-mode Linux runs in one of its own)

    def stop(signum, frame):  # make test ends before the batch has: nothing left behind
        for group in groups:
            try:
                os.killpg(group, signal.SIGKILL)
            except ProcessLookupError:
                pass
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    for path in args.modules:
        spec = importlib.util.spec_from_file_location(Path(path).stem, path)
        spec.loader.exec_module(importlib.util.module_from_spec(spec))
    for name, (_, fn) in conftest.EARLY.items():
        folder = Path(args.out) / name
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "pid").write_text(str(os.getpid()))
        try:
            write_result(folder, fn(folder, groups.append))
        except Exception as exc:  # noqa: BLE001  (the test that uses it reports it)
            (folder / "error").write_text(f"{type(exc).__name__}: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
