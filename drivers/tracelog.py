"""Trace files: every format python-can reads and writes, chosen by suffix
(candump .log, .asc, .blf, .trc, .csv, and .gz compressed)."""
from __future__ import annotations

from pathlib import Path

import can


class TraceWriter:
    """Writes frames with their timestamps to a trace file."""

    def __init__(self, path: str | Path):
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

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_trace(path: str | Path):
    """Iterate over the frames of a trace file (python-can's LogReader)."""
    return can.LogReader(str(path))
