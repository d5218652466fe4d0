"""The drives' feedback in SI: the cycle's first step on a CANopen network.

A standard CiA 402 drive answers every SYNC with its TPDO1: the status word 0x6041 and
the position actual value 0x6064, in its own counts. The velocity actual value 0x606C
would need a second PDO, which the bus budget has no room for (README, the network
plan), so the velocity is differenced here from consecutive positions, over the
periods that really passed between the two frames (a lost frame makes the difference
span two periods, not a jump), as the drives of the earlier network did themselves.

Which SYNC a TPDO1 answered, the frame does not say (a standard drive's carries no
counter). A frame in the window after SYNC k answered SYNC k, unless the drive is late: a
drive whose answer to SYNC k-1 missed its window, answering it in SYNC k's (seen on the
simulator's stalls, several a second on a loaded machine), would read as two periods'
travel done in three, a third too slow, and the winch acceleration differenced from it as
a spike of 6 m/s^2 (a false implausible accelerometer in the real-time float case). So the
drive's answers are counted too (every TPDO1 received, late or not): between two frames
used, a drive that is late has sent more answers than the periods say, one whose frame was
lost fewer. When the two counts differ (by five or less: a drive silent longer has timed
out), the span between them that keeps the velocity nearest the last one is taken, and the
frame after such a choice may span one period more or less than its counts say (a late
answer followed by a lost one agree, and are not right); when they agree after a frame
whose period was not in doubt, as always on a healthy bus, that is the span.
"""
from __future__ import annotations

import dataclasses

from drivers.dbc import PERIOD_S
from drivers.frames import DrivePdoStatus, DriveStatus

from .inputs import DRIVE_STATUSES

FIELDS = ("drive_x", "drive_y", "drive_z")


class DriveFeedback:
    """One drive's TPDO1 (counts) as ``DriveStatus`` (m, m/s)."""

    __slots__ = ("counts_per_m", "_counts", "_cycle", "_status", "_offset_counts", "_rereference", "_answers",
                 "_step_counts", "_uncertain")

    #: the answer count and the periods may disagree by this much and be reconciled (five
    #: periods: a drive silent longer has timed out, [safety] sensor_timeout_cycles); beyond
    #: it the periods are the span
    MAX_AMBIGUITY = 5

    def __init__(self, counts_per_m: float):
        self.counts_per_m = counts_per_m
        self._counts: int | None = None
        self._cycle = 0
        self._status: DriveStatus | None = None
        #: added to the drive's counts: where its counter started again after a reset
        self._offset_counts = 0
        self._rereference = False
        #: the drive's answers received when the last frame was used (None: not counted)
        self._answers: int | None = None
        #: the last velocity in counts a period (what the span's choice keeps nearest)
        self._step_counts: float | None = None
        #: the last frame's period was a choice, not two counts agreeing: the next span may
        #: be one more or one less than its counts say
        self._uncertain = False

    def rereference(self) -> None:
        """The drive may have reset (its boot-up, or it left operational): its position
        counter may have started again from 0, or kept counting (an absolute encoder, or no
        reset after all). At its next TPDO1 the hypothesis that implies the shorter travel
        since the last position known is taken: counted on from that position (a restart:
        the counts since it are the travel while the drive was down), or as it was."""
        self._rereference = True

    def _span(self, delta: int, periods: int, answers: int | None) -> int:
        """The periods between the last frame used and this one (at least 1).

        Among the spans the two counts allow (one wider either way when the last frame's
        period was itself a choice, and that one was not), the one whose velocity is nearest the last; of equals
        (a drive standing still), the one nearest the periods, so that nothing lags the clock."""
        if answers is None or self._answers is None or self._step_counts is None:
            self._uncertain = False
            return periods
        since = answers - self._answers
        lo, hi = sorted((since, periods))
        if hi - lo > self.MAX_AMBIGUITY:
            self._uncertain = True
            return periods
        widened = self._uncertain
        if widened:
            lo, hi = lo - 1, hi + 1
        lo = max(lo, 1)
        if lo >= hi:
            span = lo
        else:
            last = self._step_counts
            span = min(range(lo, hi + 1), key=lambda n: (abs(delta / n - last), abs(n - periods)))
        # (never widened twice in a row: a choice made on a wrong last velocity would keep
        # itself going, each frame read over one period too many)
        self._uncertain = not widened and not span == since == periods
        return span

    def step(self, frame, fresh: bool, cycle: int, answers: int | None = None) -> DriveStatus | None:
        """This period's status in SI. ``cycle``: the period's number; ``answers``: the
        drive's TPDO1s received so far, late ones included (None: not counted, the periods
        alone are the span)."""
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
                self._cycle = cycle
            else:
                span = self._span(counts - self._counts, elapsed, answers)
                self._step_counts = (counts - self._counts) / span
                velocity = self._step_counts / (self.counts_per_m * PERIOD_S)
                # the period it answered (a late answer: before this one); the next span counts from it
                self._cycle = min(self._cycle + span, cycle)
            self._counts, self._answers = counts, answers
            self._status = DriveStatus(frame.status_word, counts / self.counts_per_m, velocity)
        return self._status


def drive_feedback(feedback: tuple[DriveFeedback, ...], inp, period: int):
    """The inputs with each drive's TPDO1 in SI (``inputs.CycleInputs``); ``period``: the
    number of the period now (the cycle's own count: after a pause of the loop its steps
    are fewer than the periods that passed, and the drive moved on for every one)."""
    changes = {}
    for fb, name, frame, answers in zip(feedback, FIELDS, DRIVE_STATUSES, inp.drive_answers):
        raw = getattr(inp, name)
        if raw is not None and isinstance(raw, DrivePdoStatus):
            changes[name] = fb.step(raw, frame in inp.fresh, period, answers)
    return dataclasses.replace(inp, **changes) if changes else inp
