"""Receive checks: one monitor per source, trusting nothing unchecked.

A frame updates a source's data only when its length, CRC, alive counter and
value ranges are good. Each source counts its errors and goes invalid when no
good frame came for more than its timeout, counted in cycles (SYNC periods).
Nothing here raises on bad input: every frame fed in lands in exactly one
counter, so a test can account for all of them.

The alive counter is checked as AUTOSAR E2E profile 1 does: a repeat is
dropped, a step of up to ``max_counter_step`` is taken (frames were lost), a
larger step is a wrong sequence: the frame is dropped and the source
resynchronises on it, taking data again only after ``resync_frames`` frames in
order. So a frame older than its predecessor (a step of 16 - k) never replaces
newer data. Frames with identifiers the owner sends itself (``own_ids``) come
from another node: they are counted, and reported to the safety logic.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import can

from .codec import Codec, FrameError, FrameSpec
from .e2e import counter_delta


@dataclass(slots=True)
class SourceHealth:
    """Error counters of one source; the first nine partition its frames."""

    frames_ok: int = 0
    #: good frames that came after their period's window had closed: they keep the
    #: alive counter in step but their data is never used
    late_frames: int = 0
    length_errors: int = 0
    crc_errors: int = 0
    decode_errors: int = 0
    range_errors: int = 0
    repeats: int = 0
    #: steps beyond the largest allowed (data dropped, the source resynchronises)
    wrong_sequence: int = 0
    #: good frames in order while resynchronising after a wrong sequence (not used)
    resync_frames: int = 0
    #: counter jumps seen and the frames they imply were lost (diagnostic)
    counter_jumps: int = 0
    lost_frames: int = 0
    #: times the source went from valid to stale
    timeouts: int = 0
    #: a second frame of a source without E2E in one period (diagnostic; the frame is
    #: also counted as good: the newest is used)
    duplicates: int = 0

    def frames_seen(self) -> int:
        return (self.frames_ok + self.late_frames + self.length_errors + self.crc_errors
                + self.decode_errors + self.range_errors + self.repeats + self.wrong_sequence
                + self.resync_frames)

    def errors(self) -> int:
        """Everything that should not happen on a healthy bus (a late frame is the
        receiver's timing, not the bus's fault)."""
        return (self.frames_seen() - self.frames_ok - self.late_frames - self.resync_frames
                + self.counter_jumps)


class SourceMonitor:
    """The latest good frame of one source, its age in cycles and its health."""

    def __init__(self, spec: FrameSpec, timeout_cycles: int, max_counter_step: int = 15,
                 resync_frames: int = 0, asynchronous: bool = False, once_per_cycle: bool = False):
        if timeout_cycles < 1:
            raise ValueError(f"{spec.name}: timeout_cycles must be at least 1")
        if not 1 <= max_counter_step <= 15:
            raise ValueError(f"{spec.name}: max_counter_step must be 1 to 15")
        self.spec = spec
        #: sent on the node's own timer or on an event (a heartbeat, an EMCY), not in
        #: answer to a SYNC: never late, whenever in the period it comes
        self.asynchronous = asynchronous
        #: a synchronous frame without E2E (a standard drive's TPDO1) answers each SYNC once:
        #: a second one in a period is counted (``health.duplicates``); the newest is used,
        #: as with an alive counter a frame of the last SYNC come late is followed by this one's
        self.once_per_cycle = once_per_cycle
        self.timeout_cycles = timeout_cycles
        self.max_counter_step = max_counter_step
        self.resync_needed = resync_frames
        #: frames in order still needed before data is taken again (after a wrong sequence)
        self.resync_left = 0
        self.health = SourceHealth()
        self.latest = None
        self.latest_timestamp_s: float | None = None
        #: when the latest good frame was received (the caller's monotonic clock), for its age
        self.arrival_s: float | None = None
        self.age_cycles = 0
        #: cycles since any frame of this source arrived (good, late or bad): is the node there?
        self.silent_cycles = 0
        #: a good frame arrived since the last tick
        self.fresh = False
        #: the first good frame since the last tick (``latest`` is the last): of two EMCYs
        #: in one period, an error and its reset, the error is not to be lost
        self.first_this_cycle = None
        #: an error was seen since the last tick (for the safety logic)
        self.error_this_cycle = False
        self._counter: int | None = None
        self._valid = False

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def valid(self) -> bool:
        """A good frame is at hand and it is no older than the timeout."""
        return self._valid

    def _reject(self, kind: str) -> None:
        setattr(self.health, f"{kind}_errors", getattr(self.health, f"{kind}_errors") + 1)
        self.error_this_cycle = True

    def accept(self, codec: Codec, data: bytes | bytearray, timestamp_s: float | None,
               arrival_s: float | None = None, late: bool = False) -> bool:
        """Check and take one frame's data; False if it was not used. A ``late`` frame
        is checked and keeps the alive counter in step, but its data is not taken."""
        self.silent_cycles = 0
        try:
            frame, counter = codec.decode(self.spec, data)
        except FrameError as exc:
            self._reject(exc.kind)
            return False
        if self.once_per_cycle and self.fresh and not late:
            self.health.duplicates += 1
        if counter is not None and self._counter is not None:
            delta = counter_delta(self._counter, counter)
            if delta == 0:
                self.health.repeats += 1
                self.error_this_cycle = True
                return False
            if delta > self.max_counter_step:
                # wrong sequence: an old frame, or too many lost to trust the order
                self._counter = counter
                self.resync_left = self.resync_needed
                self.health.wrong_sequence += 1
                self.error_this_cycle = True
                return False
            if delta > 1:
                self.health.counter_jumps += 1
                self.health.lost_frames += delta - 1
                self.error_this_cycle = True
            if self.resync_left:
                # in order again? (a step restarts the count)
                self.resync_left = self.resync_needed if delta > 1 else self.resync_left - 1
                self._counter = counter
                self.health.resync_frames += 1
                return False
        self._counter = counter
        if late and not self.asynchronous:
            self.health.late_frames += 1
            return False
        self.health.frames_ok += 1
        if not self.fresh:
            self.first_this_cycle = frame
        self.latest = frame
        self.latest_timestamp_s = timestamp_s
        self.arrival_s = arrival_s
        self.age_cycles = 0
        self.fresh = True
        self._valid = True
        return True

    def tick(self) -> None:
        """End of one cycle: age the data and decide validity for the next."""
        self.silent_cycles += 1
        if not self.fresh:
            self.age_cycles += 1
            if self._valid and self.age_cycles > self.timeout_cycles:
                self._valid = False
                self.health.timeouts += 1
        self.fresh = False
        self.error_this_cycle = False


@dataclass(slots=True)
class BusCounters:
    """Frames that belong to no monitored source."""

    unknown_ids: int = 0
    not_monitored: int = 0
    #: frames with an identifier the owner sends itself: another node sends them
    foreign_own: int = 0
    foreign_own_ids: set[int] = field(default_factory=set)
    #: error frames, remote frames, extended or CAN FD frames: never data
    not_data: int = 0
    unknown_id_set: set[int] = field(default_factory=set)


class Receiver:
    """Dispatches received frames to the monitors of the sources it watches."""

    def __init__(self, codec: Codec, timeouts_cycles: dict[str, int], max_counter_step: int = 15,
                 resync_frames: int = 0, own_ids: frozenset[int] = frozenset(),
                 asynchronous: frozenset[str] = frozenset(), once_per_cycle: frozenset[str] = frozenset()):
        self.codec = codec
        self.monitors: dict[str, SourceMonitor] = {
            name: SourceMonitor(codec.specs[name], t, max_counter_step, resync_frames, name in asynchronous,
                                name in once_per_cycle)
            for name, t in timeouts_cycles.items()}
        self._by_id = {m.spec.frame_id: m for m in self.monitors.values()}
        self.own_ids = own_ids
        self.counters = BusCounters()
        #: frames with the owner's identifiers since the last tick
        self.foreign_this_cycle = 0

    def feed(self, msg: can.Message, arrival_s: float | None = None, late: bool = False) -> str | None:
        """Take one received frame; returns its name if its data was used. ``arrival_s``:
        when it was received; ``late``: after its period's window (checked, not used)."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            self.counters.not_data += 1
            return None
        monitor = self._by_id.get(msg.arbitration_id)
        if monitor is None:
            if msg.arbitration_id in self.own_ids:
                self.counters.foreign_own += 1
                self.counters.foreign_own_ids.add(msg.arbitration_id)
                self.foreign_this_cycle += 1
            elif msg.arbitration_id in self.codec.by_id:
                self.counters.not_monitored += 1
            else:
                self.counters.unknown_ids += 1
                if len(self.counters.unknown_id_set) < 64:
                    self.counters.unknown_id_set.add(msg.arbitration_id)
            return None
        return monitor.name if monitor.accept(self.codec, msg.data, msg.timestamp, arrival_s, late) else None

    def tick(self) -> None:
        for monitor in self.monitors.values():
            monitor.tick()
        self.foreign_this_cycle = 0

    def latest(self, name: str):
        """The last good frame of ``name`` if it is valid, else None."""
        monitor = self.monitors[name]
        return monitor.latest if monitor.valid else None

    def __getitem__(self, name: str) -> SourceMonitor:
        return self.monitors[name]
