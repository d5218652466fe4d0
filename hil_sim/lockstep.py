"""Firmware and simulator in lockstep in one process, frames through the codec.

Exactly what crosses the bus crosses here: the firmware's SYNC and commands
are packed and go through the simulator's receive checks; the simulator's
frames are packed and go through the firmware's receiver. Only the transport
is missing, so runs are fast and bit-for-bit repeatable. Used by the tests and
the experiments; the two-process bench puts the same exchange on a real bus.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from drivers.codec import Codec, Packer
from drivers.dbc import PERIOD_S
from drivers.frames import DRIVE_COMMANDS, FirmwareStatus, Heartbeat
from firmware.config import Config
from firmware.cycle import initial_state, step
from firmware.inputs import inputs_from_receiver
from firmware.inputs import receiver as make_receiver
from firmware.outputs import CycleOutputs, drive_pdos
from firmware.supervision import NMT_OPERATIONAL

from .invariants import InvariantChecker, intent_inputs
from .scenario import Scenario
from .sim import Simulator


class _ToSimulator:
    """The master's frames straight to the simulator, its answers straight back."""

    def __init__(self, lockstep: Lockstep):
        self.lockstep = lockstep

    def send(self, msg, timeout=None) -> None:
        for answer in self.lockstep.sim.on_frame(msg):
            self.lockstep.recovery.notify(answer)


@dataclass
class Run:
    """What a lockstep run recorded, one row every ``every`` periods: the simulator's
    truth, the firmware's signals and status, the commands it sent (X, Y, Z, m/s),
    and every event with its period."""

    truth: list[dict] = field(default_factory=list)
    signals: list[dict] = field(default_factory=list)
    status: list[FirmwareStatus] = field(default_factory=list)
    events: list[tuple[int, str]] = field(default_factory=list)
    commands: list[tuple[float, float, float]] = field(default_factory=list)


class Lockstep:
    """The firmware's ``step`` and the simulator, one period at a time: ``run(seconds)``."""

    def __init__(self, scenario: Scenario, config: Config | None = None, codec: Codec | None = None):
        self.codec = codec or Codec()
        self.sim = Simulator(scenario, self.codec)
        self.config = config or Config()
        self.state = initial_state(self.config)
        self.receiver = make_receiver(self.codec, self.config)
        self.packer = Packer(self.codec)
        self.cycle = 0
        self._heartbeat_spec = self.codec.specs["HB_FIRMWARE"]
        self._status_spec = self.codec.specs["FW_STATUS"]
        self._heartbeat = self.packer.pack("HB_FIRMWARE", Heartbeat(NMT_OPERATIONAL))
        self.outputs: CycleOutputs | None = None
        #: the safety invariants, checked on every period (SPEC 14)
        self.invariants = InvariantChecker(self.config)
        #: configures a drive again when the cycle asks (built when first needed)
        self.recovery = None
        self._configured = (frozenset(), frozenset())

    def _recover(self, axes) -> list[str]:
        """The cycle asks for drives to be configured again (the operator's reset after a
        drive reset): the service's worker, at once here (the simulator answers each SDO
        request in the call; built on first use, the EDS's parse is not cheap)."""
        if self.recovery is None:
            from firmware.drive_startup import DriveRecovery
            self.recovery = DriveRecovery(_ToSimulator(self), self.config, threaded=False)
        self.recovery.request(axes)
        texts, done, failed = self.recovery.poll()
        self._configured = (done, failed)
        return texts

    def step(self) -> CycleOutputs:
        for msg in self.sim.period():            # the nodes answer the SYNC
            self.receiver.feed(msg)
        inputs = inputs_from_receiver(self.receiver, self.cycle, configured=self._configured)
        self._configured = (frozenset(), frozenset())
        self.receiver.tick()
        self.state, out = step(self.state, inputs, self.config)
        est = out.snapshot[0]
        self.invariants.observe(self.cycle, self.state, out, (*est.cart_position_m, est.cable_length_m
                                                             if est.length_ok else float("nan")),
                                *intent_inputs(self.sim.plant.s, self.sim.operator_force))
        for name, pdo in zip(DRIVE_COMMANDS, drive_pdos(out.commands, self.config.drives)):
            self.sim.on_frame(self.packer.pack(name, pdo))
        if self._heartbeat_spec.schedule.due(self.cycle):  # as the service sends it
            self.sim.on_frame(self._heartbeat)
        if self._status_spec.schedule.due(self.cycle):  # (the pendant's lamps: ``when_ready``)
            self.sim.on_frame(self.packer.pack("FW_STATUS", out.status))
        if out.reconfigure:  # (what the service's worker reports, as its events)
            out = dataclasses.replace(out, events=(*out.events, *self._recover(out.reconfigure)))
        self.cycle += 1
        self.outputs = out
        return out

    @property
    def violations(self) -> list[tuple[int, str]]:
        """The invariants broken so far, with their periods (empty: none)."""
        return self.invariants.violations

    def run(self, seconds: float, record: Run | None = None, every: int = 1) -> Run:
        """Run on for ``seconds`` (whole periods); rows go to ``record`` (a new Run if None)."""
        record = record if record is not None else Run()
        for k in range(round(seconds / PERIOD_S)):
            out = self.step()
            for e in out.events:
                record.events.append((self.cycle, e))
            if k % every == 0:
                record.truth.append(self.sim.truth())
                record.signals.append(out.signals)
                record.status.append(out.status)
                record.commands.append(tuple(c.target_velocity_mps for c in out.commands))
        return record
