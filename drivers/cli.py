"""The command line every program of the product shares: one-line errors and
checked argument types.

Bad input is one line on stderr, ``program: what is wrong: detail``, and exit
status 2, never a traceback and never argparse's usage block (``--help`` shows
it). Each type below is a plain argparse ``type=`` function: it returns the
value or raises ``argparse.ArgumentTypeError`` with what is allowed.
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from .tracelog import unwritable_format

#: classical CAN: the slowest rate CiA lists to the fastest there is
BITRATE_MIN, BITRATE_MAX = 10_000, 1_000_000


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line and exit status 2 (sub-commands inherit it)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog.removeprefix('python -m ')}: {message}\n")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def positive_number(text: str) -> float:
    """A number above 0 and finite (not nan, not inf)."""
    value = _number(text)
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number above 0")
    return value


def non_negative_number(text: str) -> float:
    """A number from 0 up, finite."""
    value = _number(text)
    if not 0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number, 0 or more")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def int_in(lo: int, hi: int):
    """A type for an integer in [lo, hi]."""
    def check(text: str) -> int:
        value = _integer(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}: must be an integer in [{lo}, {hi}]")
        return value
    check.__name__ = f"integer in [{lo}, {hi}]"
    return check


def bitrate(text: str) -> int:
    """A CAN bit rate in bit/s, an integer in [BITRATE_MIN, BITRATE_MAX]."""
    value = _integer(text)
    if not BITRATE_MIN <= value <= BITRATE_MAX:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a bit rate in bit/s, "
                                         f"{BITRATE_MIN} to {BITRATE_MAX} (classical CAN)")
    return value


def unwritable(path: str | Path) -> str | None:
    """Why a file cannot be written at ``path`` (its directory missing, not a regular
    file, writing refused there), or None. It is tried, not guessed from the mode bits
    (root passes those, a read-only place refuses anyway); a file made to try is removed."""
    target = Path(path)
    if target.exists() and not target.is_file():  # a directory, a FIFO nobody reads...
        return f"{path}: not a regular file"
    folder = Path(os.path.abspath(target)).parent
    if not folder.is_dir():
        return f"{path}: no directory {folder}"
    try:
        if target.exists():
            open(target, "ab").close()  # appends nothing: the file stays as it is
        else:
            os.close(os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            target.unlink()
    except OSError as exc:
        return f"{path}: cannot write there: {exc.strerror or exc}"
    return None


def output_file(text: str) -> str:
    """A path a file can be written at, refused before anything starts."""
    problem = unwritable(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


def output_trace(text: str) -> str:
    """A path a trace can be written at, in a format python-can writes (by suffix)."""
    problem = unwritable_format(text) or unwritable(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text
