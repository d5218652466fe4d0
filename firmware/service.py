"""The firmware on the bus: the 500 Hz loop around ``cycle.step``.

Read, update, write on absolute deadlines of the monotonic clock: at each
deadline drain what is still queued (late: counted per source, never used),
send SYNC, collect the frames the nodes answer with inside the window, run
``step``, send the three drive commands (and, when due, FW_STATUS and
FW_LOOP_STATS). Deadlines advance by whole periods (``next += period``) so
there is no drift; a wake-up later than a whole period skips the missed
periods, counts them, advances the SYNC counter by them and tells ``step``.
Nothing here does I/O but the bus: the hooks hand printing and files to
``outbox`` threads. In lockstep (tests, benches) there is no sleeping: the
next SYNC goes as soon as the commands are out, and collecting waits for
every node's answer.
"""
from __future__ import annotations

import collections
import gc
import time
from dataclasses import asdict, dataclass, field

import can

from drivers.bus import CanPort
from drivers.codec import Codec, Packer
from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION, DRIVE_COMMANDS, FirmwareMode, Heartbeat, Sync

from .config import Config
from .cycle import initial_state, step
from .inputs import SOURCES, CycleInputs, inputs_from_receiver
from .inputs import receiver as make_receiver
from .loopstats import LoopStatistics
from .outputs import CycleOutputs, drive_pdos
from .realtime import SystemdNotifier
from .safety import describe
from .supervision import NMT_OPERATIONAL
from .units import DEG

_NONE_CONFIGURED = (frozenset(), frozenset())
#: events a run keeps for its result (the log has them all)
MAX_EVENTS_KEPT = 10_000


def status_line(cycle: int, out: CycleOutputs) -> str:
    """A live one-line status (mode, angles, commands, mass, operator force, faults)."""
    s, sig = out.status, out.signals
    return (f"\r t {cycle * PERIOD_S:6.2f} s  {FirmwareMode(s.mode).name:<15} "
            f"angle {sig['theta1_rad'] / DEG:+5.2f} {sig['theta2_rad'] / DEG:+5.2f} deg  "
            f"v {out.commands[0].target_velocity_mps:+5.2f} {out.commands[1].target_velocity_mps:+5.2f} "
            f"{out.commands[2].target_velocity_mps:+5.2f} m/s  mass {s.mass_est_kg:5.1f} kg  "
            f"f_H {sig['operator_force_N']:+6.1f} N  faults {describe(s.fault_bits)[:30]:<30}")


class SignalsCsv:
    """The cycle's internal signals, every ``every``-th cycle, as CSV (for plots)."""

    def __init__(self, path, every: int = 5):
        self.path = path
        self._fh = None  # opened by the first write: on the thread that writes, never the loop's
        self.every = every
        self._columns: list[str] = []

    def write(self, cycle: int, out: CycleOutputs) -> None:
        if cycle % self.every:
            return
        if self._fh is None:
            self._fh = open(self.path, "w")
        if not self._columns:
            self._columns = list(out.signals)
            self._fh.write(",".join(["t_s", *self._columns]) + "\n")
        sig = out.signals
        self._fh.write(f"{cycle * PERIOD_S:.3f}," + ",".join(f"{sig[c]:.6g}" for c in self._columns) + "\n")

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


@dataclass
class LoopHooks:
    """What the caller may watch; all optional."""

    on_cycle: object = None   # callable(cycle, outputs) after each cycle
    on_event: object = None   # callable(time_s since start, text) for mode transitions and faults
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
    """The firmware on a bus: ``run`` is read, update, write on absolute deadlines."""

    def __init__(self, port: CanPort, config: Config, lockstep: bool = False,
                 codec: Codec | None = None, hooks: LoopHooks | None = None, recovery=None):
        self.port = port
        #: configures a drive again when the cycle asks (``drive_startup.DriveRecovery``,
        #: its own thread); None: nobody can (a drive that reset stays in fault)
        self.recovery = recovery
        #: what the recovery reported since the last period: (configured, failed) axes
        self._configured = _NONE_CONFIGURED
        self.config = config
        self.lockstep = lockstep
        self.codec = codec or Codec()
        self.packer = Packer(self.codec)
        self.receiver = make_receiver(self.codec, config)
        self.state = initial_state(config)
        self.stats = LoopStatistics()
        self.hooks = hooks or LoopHooks()
        #: (monitor, identifier, schedule divider) of every source
        self._listened = [(self.receiver.monitors[s.frame], self.codec.specs[s.frame].frame_id,
                           self.codec.specs[s.frame].schedule.divider) for s in SOURCES]
        # the nodes that answer every SYNC (the pendant has its own, slower schedule): data age
        self._answering_monitors = [m for m, _, every in self._listened if every == 1]
        self._t_last_answer: float | None = None
        self._data_age_us = float("nan")
        self._status_spec = self.codec.specs["FW_STATUS"]
        self._stats_spec = self.codec.specs["FW_LOOP_STATS"]
        # the firmware's own heartbeat, which the drives consume (0x1016): 0x6007 when lost
        self._heartbeat_spec = self.codec.specs["HB_FIRMWARE"]
        self._heartbeat = self.packer.pack("HB_FIRMWARE", Heartbeat(NMT_OPERATIONAL))
        # the CiA 301 SYNC counter runs 1..240 and skips the periods that were missed
        self._syncs = [self.packer.pack("SYNC", Sync(c)) for c in range(1, 241)]
        self._sync_index = 239  # the first SYNC carries 1
        self._notifier = SystemdNotifier()
        svc = config.service
        self._spin_s = svc.spin_us * 1e-6
        self._collect_s = svc.lockstep_timeout_s if lockstep else svc.collect_timeout_us * 1e-6
        self._watchdog_every = max(1, round(svc.watchdog_interval_s / PERIOD_S))
        self._stop_timeout_cycles = round((config.safety.stop_timeout_s + 0.5) / PERIOD_S)

    def run(self, duration_s: float | None = None) -> LoopResult:
        """Cycle until the duration is over or ``should_stop``, then a controlled stop."""
        self._begin(duration_s)
        try:
            while not self._finished:
                jitter_us, periods = self._wait_for_deadline()
                inputs = self._read(periods)
                out = self._update(inputs)
                self._write(out, jitter_us)
                self._housekeeping(out)
                self._shutdown(out)
        finally:
            gc.enable()
            gc.unfreeze()
        return self._result()

    # -- the steps of one period ------------------------------------------------------------
    def _begin(self, duration_s: float | None) -> None:
        self._max_cycles = None if duration_s is None else round(duration_s / PERIOD_S)
        self._cycle = 0
        self._shutdown_cycles: int | None = None
        self._finished = False
        self._reason = "duration reached"
        # the last events for the result (bounded: an EMCY storm must not grow the loop's memory)
        self._events: collections.deque[tuple[int, str]] = collections.deque(maxlen=MAX_EVENTS_KEPT)
        self._out: CycleOutputs | None = None
        self._warm_up()
        self._notifier.notify("READY=1")
        gc.collect()
        gc.freeze()  # what exists now is never scanned again
        gc.disable()  # collections run in the slack after a cycle, never inside one
        self._t_start = time.monotonic()
        self._deadline = self._t_start + PERIOD_S

    WARM_UP_PERIODS = 300

    def _warm_up(self) -> None:
        """Run the cycle on a throwaway state before the first SYNC: the first periods of
        a cold process (first calls, caches, pages) take several times a period's work,
        and five of them in a row are a loop fault."""
        scratch = initial_state(self.config)
        for k in range(self.WARM_UP_PERIODS):
            step(scratch, CycleInputs(k), self.config)

    def _wait_for_deadline(self) -> tuple[float, int]:
        """Sleep to just before the deadline, then spin the last stretch (a plain sleep
        oversleeps by a scheduler tick's worth of jitter). Returns (wake-up jitter us,
        periods elapsed since the last one). A wake-up later than a whole period skips
        the missed periods and counts them."""
        if self.lockstep:
            return 0.0, 1
        deadline = self._deadline
        now = time.monotonic()
        if deadline - self._spin_s > now:
            time.sleep(deadline - self._spin_s - now)
        while time.monotonic() < deadline:
            pass
        wake = time.monotonic()
        late = wake - deadline
        missed = 0
        if late >= PERIOD_S:
            missed = int(late // PERIOD_S)
            self.stats.missed_cycles += missed
            self._deadline = deadline = deadline + missed * PERIOD_S
        return max(0.0, (wake - deadline) * 1e6), 1 + missed

    def _read(self, periods: int) -> CycleInputs:
        """What is still queued drained (late), SYNC out, the answers of this window in;
        this period's inputs."""
        # (the receiver counts the periods the loop listened in: a node cannot answer a
        # SYNC that was never sent, so a pause of the loop is not the nodes' silence)
        self._drain()
        self._sync_index = (self._sync_index + periods) % 240
        self._t_sync = time.monotonic()
        self._send(self._syncs[self._sync_index])
        self._collect(self._t_sync)
        inputs = inputs_from_receiver(self.receiver, self._cycle, self.stats.overruns_in_row,
                                      self._shutdown_cycles is not None, periods, self._configured)
        self._configured = _NONE_CONFIGURED
        self.receiver.tick()
        return inputs

    def _update(self, inputs: CycleInputs) -> CycleOutputs:
        t0 = time.monotonic()
        # the age of the data this step uses: its oldest frame of a node that answers every SYNC
        arrivals = [m.arrival_s for m in self._answering_monitors if m.valid and m.arrival_s is not None]
        self._data_age_us = (t0 - min(arrivals)) * 1e6 if arrivals else float("nan")
        self.state, out = step(self.state, inputs, self.config)
        self._compute_us = (time.monotonic() - t0) * 1e6
        return out

    def _write(self, out: CycleOutputs, jitter_us: float) -> None:
        """The three commands, then FW_STATUS and FW_LOOP_STATS when due; the period's statistics."""
        for name, pdo in zip(DRIVE_COMMANDS, drive_pdos(out.commands, self.config.drives)):
            self._send(self.packer.pack(name, pdo))
        t_cmd = time.monotonic()
        cycle = self._cycle
        if self._status_spec.schedule.due(cycle) or self._shutdown_cycles is not None:
            self._send(self.packer.pack("FW_STATUS", out.status))
        if self._stats_spec.schedule.due(cycle):
            self._send(self.packer.pack("FW_LOOP_STATS", self.stats.frame()))
        if self._heartbeat_spec.schedule.due(cycle):
            self._send(self._heartbeat)
        overrun = not self.lockstep and time.monotonic() > self._deadline + PERIOD_S
        reaction_us = (t_cmd - self._t_last_answer) * 1e6 if self._t_last_answer else float("nan")
        self.stats.record(jitter_us, self._compute_us, (t_cmd - self._t_sync) * 1e6, overrun,
                          reaction_us, self._data_age_us)

    def _housekeeping(self, out: CycleOutputs) -> None:
        """Events and hooks, the next deadline, the systemd watchdog, the garbage collector."""
        events = out.events
        if self.recovery is not None:
            if out.reconfigure:
                self.recovery.request(out.reconfigure)
            reports, done, failed = self.recovery.poll()
            if reports:
                events = (*events, *reports)
                self._configured = (done, failed)  # the next period's inputs
        elif out.reconfigure:
            events = (*events, f"drive {', '.join(out.reconfigure)}: nobody to configure it again "
                      "(the service started without its NMT master, [drives] startup = false)")
        for e in events:
            self._events.append((self._cycle, e))
            if self.hooks.on_event:
                # real time since start; in lockstep, the time the periods stand for
                t = self._cycle * PERIOD_S if self.lockstep else time.monotonic() - self._t_start
                self.hooks.on_event(t, e)
        if self.hooks.on_cycle:
            self.hooks.on_cycle(self._cycle, out)
        self._out = out
        self._cycle += 1
        self._deadline += PERIOD_S
        if self._cycle % self._watchdog_every == 0:
            self._notifier.notify("WATCHDOG=1")
        if gc.get_count()[0] > 700 and (self.lockstep or self._deadline - time.monotonic() > 0.0008):
            gc.collect(0)

    def _shutdown(self, out: CycleOutputs) -> None:
        """Shutting down: a controlled stop (the cycle ramps every axis down), then one
        more period with the drives disabled, then out."""
        if self._shutdown_cycles is None:
            if self.hooks.should_stop and self.hooks.should_stop():
                self._shutdown_cycles, self._reason = 0, "stopped"
            elif self._max_cycles is not None and self._cycle + self.stats.missed_cycles >= self._max_cycles:
                # the duration is over (in periods elapsed, the missed ones included: the
                # time since start, whatever the machine's stalls): stop as on SIGTERM
                self._shutdown_cycles = 0
            if self._shutdown_cycles is not None:
                self._notifier.notify("STOPPING=1")
            return
        self._shutdown_cycles += 1
        at_rest = all(c.target_velocity_mps == 0.0 for c in out.commands)
        disabled = out.commands[0].control_word != int(CW_ENABLE_OPERATION)
        self._finished = (at_rest and disabled) or self._shutdown_cycles > self._stop_timeout_cycles

    def _result(self) -> LoopResult:
        errors = {n: {k: v for k, v in asdict(m.health).items() if v and k != "frames_ok"}
                  for n, m in self.receiver.monitors.items() if m.health.errors()}
        return LoopResult(self._cycle, self.stats, self._out, self._reason, self.state.faults,
                          list(self._events), errors)

    # -- the bus ------------------------------------------------------------------------------
    def _send(self, msg: can.Message) -> None:
        self.port.send(msg)
        if self.hooks.recorder is not None:
            self.hooks.recorder(msg, True)

    def _collect(self, t_sync: float) -> None:
        """The frames of this period: until every node answered, or the window closes.

        A node has answered when any frame of it came, good or bad. A node on a
        slower schedule (the pendant, every n-th SYNC) is waited for until its first
        frame, then when the next is due, n periods after the last that came (in
        its window or late); one that has sent nothing at all for
        longer than its timeout is not waited for (a dead node would cost the whole
        window every period, for nothing).
        """
        waiting = {fid for m, fid, every in self._listened
                   if m.silent_cycles <= m.timeout_cycles
                   and (every == 1 or m.silent_cycles >= every - 1 or not m.health.frames_seen())}
        end = t_sync + self._collect_s
        self._t_last_answer = None
        while waiting:
            remaining = end - time.monotonic()
            if remaining <= 0:
                return
            msg = self.port.recv(remaining)
            if msg is None:
                return
            self._t_last_answer = now = time.monotonic()
            if self.hooks.recorder is not None:
                self.hooks.recorder(msg, False)
            self.receiver.feed(msg, now)
            if self.recovery is not None:
                self.recovery.notify(msg)
            waiting.discard(msg.arbitration_id)

    def _drain(self) -> None:
        """Everything still queued before SYNC goes out answered an earlier SYNC: late.
        Checked (the alive counters stay in step), counted per source, never used."""
        drained = False
        while (msg := self.port.recv(0.0)) is not None:
            if self.hooks.recorder is not None:
                self.hooks.recorder(msg, False)
            self.receiver.feed(msg, late=True)
            if self.recovery is not None:
                self.recovery.notify(msg)
            drained = True
        if drained:  # the good late frames of the sources (a bad one is counted as what it is)
            self.stats.late_frames = sum(m.health.late_frames for m in self.receiver.monitors.values())
