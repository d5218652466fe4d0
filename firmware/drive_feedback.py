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
        """The drive reset (its boot-up): its position counter starts again from 0. Its
        next TPDO1 is taken as the last position known, and counted on from there."""
        self._rereference = True

    def step(self, frame, fresh: bool, cycle: int) -> DriveStatus | None:
        if frame is None:
            return None
        if not isinstance(frame, DrivePdoStatus):
            return frame  # already in SI (a test's or a plant model's own frame)
        if fresh or self._status is None:
            restarted = self._rereference and fresh and self._counts is not None
            if fresh:
                self._rereference = False
            if restarted:
                self._offset_counts = self._counts - frame.position_actual
            counts, elapsed = frame.position_actual + self._offset_counts, cycle - self._cycle
            if restarted or self._counts is None or elapsed <= 0:
                # (a drive that restarted stood disabled: nothing to difference across its reset)
                velocity = self._status.velocity_mps if self._status is not None and not restarted else 0.0
            else:
                velocity = (counts - self._counts) / (self.counts_per_m * elapsed * PERIOD_S)
            self._counts, self._cycle = counts, cycle
            self._status = DriveStatus(frame.status_word, counts / self.counts_per_m, velocity)
        return self._status


def drive_feedback(feedback: tuple[DriveFeedback, ...], inp):
    """The inputs with each drive's TPDO1 in SI (``inputs.CycleInputs``)."""
    changes = {}
    for fb, name, frame in zip(feedback, FIELDS, FRAMES):
        raw = getattr(inp, name)
        if raw is not None and isinstance(raw, DrivePdoStatus):
            changes[name] = fb.step(raw, frame in inp.fresh, inp.cycle)
    return dataclasses.replace(inp, **changes) if changes else inp
