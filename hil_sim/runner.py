"""The simulator process's bus loop, in lockstep or in real time, and its truth file.

With the lockstep clock the simulator advances one period per SYNC received
(deterministic, as fast as the bus allows); with the real-time clock it
advances on its own clock and answers every SYNC with the state of the moment.
The truth (every state, the operator's force, the mass) goes to a CSV file,
never onto the bus.
"""
from __future__ import annotations

import csv
import gc
import os
import signal
import time

from drivers.dbc import PERIOD_S
from drivers.tracelog import TraceWriter

from .sim import SCRIPT_LATE, Simulator

__all__ = ["FIRST_SYNC", "SCRIPT_LATE", "TruthWriter", "run"]

#: what the simulator prints when the bus master's first SYNC came: its t = 0
FIRST_SYNC = "hil_sim: first SYNC"


class TruthWriter:
    """The true state of every period as CSV (nothing when no path)."""

    def __init__(self, path: str | None):
        self._fh = open(path, "w", newline="") if path else None
        self._writer = None

    def write(self, row: dict) -> None:
        if self._fh is None:
            return
        if self._writer is None:
            self._writer = csv.DictWriter(self._fh, fieldnames=list(row))
            self._writer.writeheader()
        self._writer.writerow(row)

    def close(self) -> None:
        if self._fh:
            self._fh.close()


def run(sim: Simulator, port, clock: str, duration_s: float, truth: TruthWriter,
        frames: TraceWriter | None, idle_timeout_s: float, stop) -> str:
    """The bus loop; returns why it ended."""
    # what exists now (the plant, the drives' object dictionaries from the EDS, the codec)
    # lives for the whole run: frozen, the collector never walks it again, so a full
    # collection cannot stall a period (the drives' dictionaries made one long enough to
    # time every source out in the real-time float case)
    gc.collect()
    gc.freeze()
    sync_id = sim.codec.specs["SYNC"].frame_id
    crash_at = min((f.start_s for f in sim.sc.faults if f.kind == "sim_crash"), default=None)
    if crash_at is not None:
        inner_stop = stop

        def stop():
            if sim.script_t_s >= crash_at:
                truth.close()  # what happened until now is on disk, then a hard death
                if frames is not None:
                    frames.close()
                os.kill(os.getpid(), signal.SIGKILL)
            return inner_stop()
    def send(msgs):
        for msg in msgs:
            port.send(msg)
            if frames is not None:
                frames.write(msg, time.time())

    def received(msg):
        answers = sim.on_frame(msg)  # SDO responses and boot-ups go out at once
        if frames is not None:  # the firmware's commands and status, for the record
            frames.write(msg, time.time())
        if answers:
            send(answers)

    def say():
        while sim.said:  # (rare: the script's own words, never a period's worth)
            print(sim.said.popleft(), flush=True)

    def synced(msg):
        if frames is not None:  # the whole bus is on the record: SYNC too
            frames.write(msg, time.time())
        # (real time: the drives sample on the SYNCs' grid, which the counter gives)
        counter = msg.data[0] if clock != "lockstep" and len(msg.data) == 1 and 1 <= msg.data[0] <= 240 else None
        send(sim.answer_sync(counter))
        say()

    if clock == "lockstep":
        last = time.monotonic()
        started = False  # the bus master may take a while to come up: wait longer for it
        while not stop():
            msg = port.recv(0.2)
            if msg is None:
                if time.monotonic() - last > (idle_timeout_s if started else max(idle_timeout_s, 60.0)):
                    return f"no SYNC for {idle_timeout_s:g} s" if started else "no bus master (no SYNC)"
                continue
            last = time.monotonic()
            started = True
            if msg.arbitration_id == sync_id and not msg.is_extended_id:
                if sim.syncs == 0:
                    print(FIRST_SYNC, flush=True)  # the scenario's time starts now (benches watch for it)
                if frames is not None:
                    frames.write(msg, time.time())
                send(sim.period())
                say()
                truth.write(sim.truth())
                if sim.t_s >= duration_s:
                    return "duration reached"
            else:
                received(msg)
        return "stopped"
    # real time: the clock starts with the bus master's first SYNC, so the scenario's
    # timeline is the firmware's; every node samples on SYNC and answers at once
    while not stop():
        msg = port.recv(0.2)
        if msg is None:
            continue
        if msg.arbitration_id == sync_id and not msg.is_extended_id:
            synced(msg)
            print(FIRST_SYNC, flush=True)  # the scenario's time starts now (benches watch for it)
            break
        received(msg)
    else:
        return "stopped"
    deadline = time.monotonic() + PERIOD_S
    while not stop():
        now = time.monotonic()
        if now >= deadline:
            sim.advance()
            truth.write(sim.truth())
            deadline += PERIOD_S
            if now - deadline > 0.1:  # far behind (suspended): do not try to catch up
                deadline = now + PERIOD_S
            if sim.t_s >= duration_s:
                return "duration reached"
            continue
        msg = port.recv(deadline - now)
        if msg is None:
            continue
        if msg.arbitration_id == sync_id and not msg.is_extended_id:
            synced(msg)
            deadline = _locked_to_sync(deadline, time.monotonic())
        else:
            received(msg)
    return "stopped"


def _locked_to_sync(deadline: float, answered: float) -> float:
    """The physics' next period, moved to just after this SYNC's answers.

    The drives take their commands at SYNC (an RPDO takes effect at the next SYNC), so
    the period the plant runs next uses what the answer just latched, wherever in the
    period it runs. Run at a phase of its own, it would sooner or later meet a SYNC
    (the firmware late by a fraction of a period is enough) and hold that SYNC's
    answers for a whole physics step, which made the firmware later still. Moved by at
    most half a period, to the grid of this answer: no period is lost or run twice
    (the plant keeps real time; without SYNCs it runs on its own clock)."""
    return answered + round((deadline - answered) / PERIOD_S) * PERIOD_S
