"""Trace files: every format python-can reads and writes, chosen by suffix
(candump .log, .asc, .blf, .trc, .csv, and .gz compressed)."""
from __future__ import annotations

import math
from pathlib import Path

import can


class TraceWriter:
    """Writes frames with their timestamps to a trace file."""

    def __init__(self, path: str | Path):
        problem = unwritable_format(path)
        if problem:
            raise TraceError(problem)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._logger = can.Logger(str(path))

    def write(self, msg: can.Message, timestamp_s: float | None = None, channel: str = "can0") -> None:
        if timestamp_s is not None or msg.channel is None:
            msg = can.Message(timestamp=msg.timestamp if timestamp_s is None else timestamp_s,
                              arbitration_id=msg.arbitration_id, data=msg.data,
                              is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, channel=channel, check=False)
        self._logger(msg)

    def close(self) -> None:
        self._logger.stop()

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TraceError(ValueError):
    """A trace that cannot be read; the message says which file and why, in one line."""


SUFFIXES = (".log", ".asc", ".blf", ".trc", ".csv")
#: what python-can writes gzip-compressed (not BLF, which compresses its own way)
GZ_WRITABLE = (".log", ".asc", ".trc", ".csv")


def unwritable_format(path: str | Path) -> str | None:
    """Why a trace cannot be written in the format its suffix names, or None."""
    name = Path(path).name
    plain = name[:-3] if name.endswith(".gz") else name
    if plain.endswith(SUFFIXES) and (plain == name or plain.endswith(GZ_WRITABLE)):
        return None
    return (f"{path}: the suffix picks the trace format: one of {', '.join(SUFFIXES)}, "
            f"or {', '.join(s + '.gz' for s in GZ_WRITABLE)}")


def read_trace(path: str | Path) -> list[can.Message]:
    """Every frame of a trace file, by its suffix (.gz allowed); raises TraceError."""
    p = Path(path)
    name = p.name[:-3] if p.name.endswith(".gz") else p.name
    if not name.endswith(SUFFIXES):
        raise TraceError(f"{p}: unknown trace format (suffix must be one of "
                         f"{', '.join(SUFFIXES)}, optionally .gz)")
    if not p.exists():
        raise TraceError(f"{p}: no such file")
    if not p.is_file():  # a directory, or a FIFO that would block the reader for good
        raise TraceError(f"{p}: not a regular file")
    try:
        reader = can.LogReader(str(p))
        frames = list(reader)
    except Exception as exc:  # every reader raises its own kinds on bad content
        raise TraceError(f"{p}: not a readable {name.rsplit('.', 1)[-1]} trace "
                         f"({type(exc).__name__}: {str(exc)[:120] or 'truncated or corrupt'})") from None
    # python-can's BLF reader stops quietly at a cut: its header says how big it was
    size_said = getattr(reader, "file_size", None)
    if name.endswith(".blf") and not p.name.endswith(".gz") and size_said and p.stat().st_size < size_said:
        raise TraceError(f"{p}: truncated BLF trace ({p.stat().st_size} of {size_said} bytes, "
                         f"{len(frames)} of {getattr(reader, 'object_count', '?')} objects readable)")
    if not frames:
        raise TraceError(f"{p}: no frames in it (empty, truncated or not a trace)")
    bad = next((k for k, m in enumerate(frames) if not math.isfinite(m.timestamp)), None)
    if bad is not None:
        raise TraceError(f"{p}: frame {bad + 1} has no time ({frames[bad].timestamp}): not a readable trace")
    return frames


class _CandumpLog:
    """The candump .log lines python-can's writer makes, for classic CAN frames, at a
    tenth of its cost: the black box runs beside the live loop and shares its GIL
    (python-can's writer costs the loop periods on a busy machine). Rotates like
    ``can.SizedRotatingLogger``: files of at most ``max_bytes``, numbered."""

    def __init__(self, path: Path, max_bytes: int):
        self.path, self.max_bytes = path, max_bytes
        self.rollover_count = 0
        self._open(path)

    def _open(self, path: Path) -> None:
        self._file = open(path, "w", buffering=1 << 16)
        self._size = 0

    def __call__(self, msg: can.Message, timestamp_s: float, is_rx: bool) -> None:
        if msg.is_error_frame:
            line = f"({timestamp_s:f}) can0 20000080#\n"
        else:
            ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
            data = "R" if msg.is_remote_frame else msg.data.hex().upper()
            line = f"({timestamp_s:f}) can0 {ident}#{data} {'R' if is_rx else 'T'}\n"
        if self._size + len(line) > self.max_bytes:
            self._file.close()
            self.rollover_count += 1
            self._open(self.path.with_name(f"{self.path.stem}_{self.rollover_count:06d}{self.path.suffix}"))
        self._file.write(line)
        self._size += len(line)

    def stop(self) -> None:
        self._file.close()


class BlackBox:
    """A rotating recording of every frame seen and sent, bounded in size.

    Files of at most ``max_bytes`` each; when a file is full the next one starts
    and only the newest ``keep_files`` are kept, so the disk use is bounded.
    """

    def __init__(self, path: str | Path, max_bytes: int, keep_files: int):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.keep_files = keep_files
        self._fast = self.path.suffix == ".log"  # candump text: our own cheap writer
        self._logger = _CandumpLog(self.path, max_bytes) if self._fast else \
            can.SizedRotatingLogger(str(self.path), max_bytes=max_bytes)

    def record(self, msg: can.Message, timestamp_s: float, is_rx: bool = True) -> None:
        """One frame; ``is_rx`` False for a frame this node sent."""
        before = self._logger.rollover_count
        if self._fast:
            self._logger(msg, timestamp_s, is_rx)
        else:
            self._logger(can.Message(timestamp=timestamp_s, arbitration_id=msg.arbitration_id, data=msg.data,
                                     is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                     is_error_frame=msg.is_error_frame, is_rx=is_rx, channel="can0",
                                     check=False))
        if self._logger.rollover_count != before:
            self._prune()

    def record_many(self, frames: list[tuple[can.Message, float, bool]]) -> None:
        """Frames as (message, timestamp, is_rx), in order."""
        for msg, t, rx in frames:
            self.record(msg, t, rx)

    def files(self) -> list[Path]:
        stem, suffix = self.path.stem, "".join(self.path.suffixes)
        found = sorted(self.path.parent.glob(f"{stem}*{suffix}"), key=lambda p: p.stat().st_mtime)
        return found

    def _prune(self) -> None:
        files = self.files()
        for old in files[:-self.keep_files]:
            old.unlink(missing_ok=True)

    def close(self) -> None:
        self._logger.stop()
