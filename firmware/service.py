"""The firmware on the bus: the 500 Hz loop around ``cycle.step``.

Read, update, write on absolute deadlines of the monotonic clock: at each
deadline send SYNC, collect the frames the nodes answer with, run ``step``,
send the three drive commands (and, when due, FW_STATUS and FW_LOOP_STATS).
Deadlines advance by whole periods (``next += period``) so there is no drift;
a wake-up later than a whole period skips the missed cycles and counts them.
In lockstep (tests, benches) there is no sleeping: the next SYNC goes as soon
as the commands are out, and collecting waits for every node's answer.
"""
from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field

import can

from drivers.bus import CanPort
from drivers.codec import Codec, Packer
from drivers.frames import DRIVE_COMMANDS, SENSOR_FRAMES, Sync
from drivers.receiver import Receiver

from .config import Config
from .cycle import CycleOutputs, initial_state, inputs_from_receiver, source_timeouts, step
from .loopstats import LoopStatistics
from .realtime import SystemdNotifier


class SignalsCsv:
    """The cycle's internal signals, every ``every``-th cycle, as CSV (for plots)."""

    def __init__(self, path, every: int = 5, period_s: float = 0.002):
        self._fh = open(path, "w")
        self.every = every
        self.period_s = period_s
        self._columns: list[str] = []

    def write(self, cycle: int, out: CycleOutputs) -> None:
        if cycle % self.every:
            return
        if not self._columns:
            self._columns = list(out.signals)
            self._fh.write(",".join(["t_s", *self._columns]) + "\n")
        sig = out.signals
        self._fh.write(f"{cycle * self.period_s:.3f}," + ",".join(f"{sig[c]:.6g}" for c in self._columns) + "\n")

    def close(self) -> None:
        self._fh.close()


@dataclass
class LoopHooks:
    """What the caller may watch; all optional."""

    on_cycle: object = None   # callable(cycle, outputs) after each cycle
    on_event: object = None   # callable(cycle, text) for mode transitions and faults
    should_stop: object = None  # callable() -> bool: begin the shutdown
    recorder: object = None   # callable(msg, sent: bool) for the black box


@dataclass
class LoopResult:
    cycles: int
    stats: LoopStatistics
    outputs: CycleOutputs | None
    reason: str
    final_faults: int = 0
    events: list = field(default_factory=list)
    #: source -> its receive error counters, for the sources that had any
    receive_errors: dict = field(default_factory=dict)


class FirmwareLoop:
    def __init__(self, port: CanPort, config: Config, lockstep: bool = False,
                 codec: Codec | None = None, hooks: LoopHooks | None = None):
        self.port = port
        self.config = config
        self.lockstep = lockstep
        self.codec = codec or Codec()
        self.packer = Packer(self.codec)
        self.receiver = Receiver(self.codec, source_timeouts(config))
        self.state = initial_state(config)
        self.stats = LoopStatistics()
        self.hooks = hooks or LoopHooks()
        self.period_s = config.cycle.period_s
        self._ids = {n: self.codec.specs[n].frame_id for n in SENSOR_FRAMES}
        self._status_spec = self.codec.specs["FW_STATUS"]
        self._stats_spec = self.codec.specs["FW_LOOP_STATS"]
        self._sync = self.packer.pack("SYNC", Sync())
        self._notifier = SystemdNotifier()

    def _send(self, msg: can.Message) -> None:
        self.port.send(msg)
        if self.hooks.recorder is not None:
            self.hooks.recorder(msg, True)

    def _collect(self, t_sync: float) -> None:
        """The frames of this period: until every node answered, or the window closes.

        A node has answered when any frame of it came, good or bad; one whose source
        is already invalid is not waited for (in lockstep that would cost the whole
        timeout every period, for nothing).
        """
        monitors = self.receiver.monitors
        waiting = {self._ids[n] for n in SENSOR_FRAMES if monitors[n].valid or not monitors[n].health.frames_seen()}
        timeout = (self.config.service.lockstep_timeout_s if self.lockstep
                   else self.config.service.collect_timeout_us * 1e-6)
        end = t_sync + timeout
        while waiting:
            remaining = end - time.monotonic()
            if remaining <= 0:
                return
            msg = self.port.recv(remaining)
            if msg is None:
                return
            if self.hooks.recorder is not None:
                self.hooks.recorder(msg, False)
            self.receiver.feed(msg)
            waiting.discard(msg.arbitration_id)

    def run(self, duration_s: float | None = None) -> LoopResult:
        cfg = self.config
        period = self.period_s
        stop_timeout_cycles = round((cfg.safety.stop_timeout_s + 0.5) / period)
        max_cycles = None if duration_s is None else round(duration_s / period)
        watchdog_every = max(1, round(cfg.service.watchdog_interval_s / period))
        spin_s = cfg.service.spin_us * 1e-6
        self._notifier.notify("READY=1")
        gc.collect()
        gc.freeze()  # what exists now is never scanned again
        gc.disable()  # collections run in the slack after a cycle, never inside one
        cycle = 0
        shutdown_cycles = None
        reason = "duration reached"
        events = []
        out = None
        deadline = time.monotonic() + period
        try:
            while True:
                if not self.lockstep:
                    # sleep to just before the deadline, then spin the last stretch:
                    # a plain sleep oversleeps by a scheduler tick's worth of jitter
                    now = time.monotonic()
                    if deadline - spin_s > now:
                        time.sleep(deadline - spin_s - now)
                    while time.monotonic() < deadline:
                        pass
                    wake = time.monotonic()
                    late = wake - deadline
                    if late >= period:
                        missed = int(late // period)
                        self.stats.missed_cycles += missed
                        deadline += missed * period
                    jitter_us = max(0.0, (wake - deadline) * 1e6)
                else:
                    jitter_us = 0.0
                t_sync = time.monotonic()
                self._send(self._sync)
                self._collect(t_sync)
                shutting = shutdown_cycles is not None
                inputs = inputs_from_receiver(self.receiver, cycle, self.stats.overruns_in_row, shutting)
                self.receiver.tick()
                t0 = time.monotonic()
                self.state, out = step(self.state, inputs, cfg)
                compute_us = (time.monotonic() - t0) * 1e6
                for name, cmd in zip(DRIVE_COMMANDS, out.commands):
                    self._send(self.packer.pack(name, cmd))
                t_cmd = time.monotonic()
                if self._status_spec.schedule.due(cycle) or shutting:
                    self._send(self.packer.pack("FW_STATUS", out.status))
                if self._stats_spec.schedule.due(cycle):
                    self._send(self.packer.pack("FW_LOOP_STATS", self.stats.frame()))
                overrun = not self.lockstep and time.monotonic() > deadline + period
                self.stats.record(jitter_us, compute_us, (t_cmd - t_sync) * 1e6, overrun)
                for e in out.events:
                    events.append((cycle, e))
                    if self.hooks.on_event:
                        self.hooks.on_event(cycle, e)
                if self.hooks.on_cycle:
                    self.hooks.on_cycle(cycle, out)
                cycle += 1
                deadline += period
                if cycle % watchdog_every == 0:
                    self._notifier.notify("WATCHDOG=1")
                if gc.get_count()[0] > 700 and (self.lockstep or deadline - time.monotonic() > 0.0008):
                    gc.collect(0)
                # shutting down: controlled stop (the cycle ramps every axis down), then
                # one more period with the drives disabled, then out
                if shutdown_cycles is None:
                    if self.hooks.should_stop and self.hooks.should_stop():
                        shutdown_cycles, reason = 0, "stopped"
                    elif max_cycles is not None and cycle >= max_cycles:
                        shutdown_cycles = 0  # the duration is over: stop as on SIGTERM
                    if shutdown_cycles is not None:
                        self._notifier.notify("STOPPING=1")
                else:
                    shutdown_cycles += 1
                    at_rest = all(c.target_velocity_mps == 0.0 for c in out.commands)
                    if (at_rest and out.commands[0].control_word != 15) or shutdown_cycles > stop_timeout_cycles:
                        break
        finally:
            gc.enable()
            gc.unfreeze()
        from dataclasses import asdict

        errors = {n: {k: v for k, v in asdict(m.health).items() if v and k != "frames_ok"}
                  for n, m in self.receiver.monitors.items() if m.health.errors()}
        return LoopResult(cycle, self.stats, out, reason, self.state.faults, events, errors)
