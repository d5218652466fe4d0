"""The drives' feedback in SI: the cycle's first step on a CANopen network.

A standard CiA 402 drive answers every SYNC with its TPDO1: the status word 0x6041 and
the position actual value 0x6064, in its own counts. The velocity actual value 0x606C
would need a second PDO, which the bus budget has no room for (README, the network
plan), so the velocity is differenced here from consecutive positions, over the
periods that really passed between the two frames (a lost frame makes the difference
span two periods, not a jump), as the drives of the earlier network did themselves.
"""
from __future__ import annotations

import dataclasses

from drivers.dbc import PERIOD_S
from drivers.frames import DrivePdoStatus, DriveStatus

FIELDS = ("drive_x", "drive_y", "drive_z")
FRAMES = ("DRIVE_X_STATUS", "DRIVE_Y_STATUS", "DRIVE_Z_STATUS")


class DriveFeedback:
    """One drive's TPDO1 (counts) as ``DriveStatus`` (m, m/s)."""

    __slots__ = ("counts_per_m", "_counts", "_cycle", "_status", "_offset_counts", "_rereference")

    def __init__(self, counts_per_m: float):
        self.counts_per_m = counts_per_m
        self._counts: int | None = None
        self._cycle = 0
        self._status: DriveStatus | None = None
        #: added to the drive's counts: where its counter started again after a reset
        self._offset_counts = 0
        self._rereference = False

    def rereference(self) -> None:
        """The drive may have reset (its boot-up, or it left operational): its position
        counter may have started again from 0, or kept counting (an absolute encoder, or no
        reset after all). At its next TPDO1 the hypothesis that implies the shorter travel
        since the last position known is taken: counted on from that position (a restart:
        the counts since it are the travel while the drive was down), or as it was."""
        self._rereference = True

    def step(self, frame, fresh: bool, cycle: int) -> DriveStatus | None:
        if frame is None:
            return None
        if not isinstance(frame, DrivePdoStatus):
            return frame  # already in SI (a test's or a plant model's own frame)
        if fresh or self._status is None:
            if self._rereference and fresh:
                self._rereference = False
                if self._counts is not None:
                    kept = frame.position_actual + self._offset_counts
                    restarted = frame.position_actual + self._counts
                    if abs(restarted - self._counts) < abs(kept - self._counts):
                        self._offset_counts = self._counts
            counts, elapsed = frame.position_actual + self._offset_counts, cycle - self._cycle
            if self._counts is None or elapsed <= 0:
                velocity = self._status.velocity_mps if self._status is not None else 0.0
            else:
                velocity = (counts - self._counts) / (self.counts_per_m * elapsed * PERIOD_S)
            self._counts, self._cycle = counts, cycle
            self._status = DriveStatus(frame.status_word, counts / self.counts_per_m, velocity)
        return self._status


def drive_feedback(feedback: tuple[DriveFeedback, ...], inp, period: int):
    """The inputs with each drive's TPDO1 in SI (``inputs.CycleInputs``); ``period``: the
    number of the period now (the cycle's own count: after a pause of the loop its steps
    are fewer than the periods that passed, and the drive moved on for every one)."""
    changes = {}
    for fb, name, frame in zip(feedback, FIELDS, FRAMES):
        raw = getattr(inp, name)
        if raw is not None and isinstance(raw, DrivePdoStatus):
            changes[name] = fb.step(raw, frame in inp.fresh, period)
    return dataclasses.replace(inp, **changes) if changes else inp
