"""A small plant for closed-loop tests of the cycle: the simplified model.

Per horizontal axis the linearised pendulum theta_dd = -(g theta + x_dd) / L
(paper eq. 8) on a cart whose drive follows its velocity command with a
first-order lag; a fixed cable length; sensors quantised and noisy like the
real ones (4000-count encoders with an arbitrary zero, noisy Hall sensors).
It makes the frames the drivers would deliver, so the cycle is exercised
exactly as on the bus. The full 3-D simulator is hil_sim's job.
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from drivers.dbc import PERIOD_S
from drivers.frames import (
    Accelerometer,
    CableAngle,
    DriveStatus,
    LoadCell,
    ModeRequest,
    Pendant,
    StatusWord,
    WinchSensor,
)
from firmware.inputs import SOURCE_NAMES, CycleInputs
from firmware.units import G

COUNT = 2 * math.pi / 4000
ENABLED = int(StatusWord.READY_TO_SWITCH_ON | StatusWord.SWITCHED_ON | StatusWord.OPERATION_ENABLED
              | StatusWord.VOLTAGE_ENABLED | StatusWord.QUICK_STOP_N)


@dataclass
class SimplePlant:
    length_m: float = 1.25
    mass_kg: float = 45.0
    theta: list = field(default_factory=lambda: [0.0, 0.0])
    theta_dot: list = field(default_factory=lambda: [0.0, 0.0])
    x: list = field(default_factory=lambda: [1.65, 1.075])
    v: list = field(default_factory=lambda: [0.0, 0.0])
    drive_tau_s: float = 0.02
    hall_noise_rad: float = 0.3 * math.pi / 180
    seed: int = 1
    enc_zero_counts: tuple = (137, -52)
    deadman: bool = True
    mode_request: int = ModeRequest.NONE
    float_request: bool = False
    fault_reset: bool = False
    stop_request: bool = False
    target: tuple = (1.65, 1.075)
    #: the operator's horizontal force on the payload, N per axis
    force_N: list = field(default_factory=lambda: [0.0, 0.0])
    cycle: int = 0

    def __post_init__(self):
        self.rng = random.Random(self.seed)
        self._enc0 = [self.theta[i] for i in range(2)]
        self._length0 = self.length_m
        self.winch_v = 0.0  # cable paid out, m/s (the winch drive follows its command with the same lag)
        self.winch_a = 0.0

    def push(self, amplitude_rad: tuple[float, float]) -> None:
        """A hit on the payload: a step of its swing rate that makes a swing of
        ``amplitude_rad`` per axis (an impulse; the angle itself cannot jump)."""
        w = math.sqrt(G / self.length_m)
        for i in range(2):
            self.theta_dot[i] += w * amplitude_rad[i]

    def step(self, v_cmd: tuple[float, float, float], dt: float = PERIOD_S, substeps: int = 4) -> None:
        h = dt / substeps
        for _ in range(substeps):
            for i in range(2):
                acc = (v_cmd[i] - self.v[i]) / self.drive_tau_s
                self.v[i] += acc * h
                self.x[i] += self.v[i] * h
                th_dd = -(G * self.theta[i] + acc) / self.length_m + self.force_N[i] / (self.mass_kg * self.length_m)
                self.theta_dot[i] += th_dd * h
                self.theta[i] += self.theta_dot[i] * h
            self.winch_a = (v_cmd[2] - self.winch_v) / self.drive_tau_s  # + pays out: the payload drops
            self.winch_v += self.winch_a * h
            self.length_m += self.winch_v * h
        self.cycle += 1

    def inputs(self) -> CycleInputs:
        rng = self.rng
        enc = [round((self.theta[i] - self._enc0[i]) / COUNT) + self.enc_zero_counts[i] for i in range(2)]
        # the encoder starts counting at power-up: its zero is wherever the cable was
        ca = CableAngle(enc[0] * COUNT, enc[1] * COUNT,
                        self.theta[0] + rng.gauss(0, self.hall_noise_rad),
                        self.theta[1] + rng.gauss(0, self.hall_noise_rad))
        # every analogue sensor has its noise (a frozen one is a fault)
        winch = WinchSensor(round((self.length_m - self._length0) / 5e-5) * 5e-5,
                            round(self.length_m - 0.1 + rng.gauss(0, 0.003), 3))
        tension = self.mass_kg * (G - self.winch_a)  # the winch accelerating the payload down pulls less
        return CycleInputs(
            cycle=self.cycle, cable_angle=ca, winch=winch,
            load_cell=LoadCell(tension + rng.gauss(0, 0.3), 0),
            accelerometer=Accelerometer(rng.gauss(0, 0.05), rng.gauss(0, 0.05),
                                        -G + self.winch_a + rng.gauss(0, 0.05)),
            drive_x=DriveStatus(ENABLED, self.x[0], self.v[0]),
            drive_y=DriveStatus(ENABLED, self.x[1], self.v[1]),
            drive_z=DriveStatus(ENABLED, self.length_m - 0.1, self.winch_v),
            pendant=Pendant(int(self.deadman), int(self.mode_request), int(self.float_request),
                            int(self.fault_reset), int(self.stop_request), *self.target),
            fresh=frozenset(SOURCE_NAMES))


class Harness:
    """The cycle closed around a SimplePlant, with hooks to tamper with the inputs."""

    def __init__(self, config=None, **plant):
        from firmware import config as cfgmod
        from firmware.cycle import initial_state

        self.config = config or cfgmod.load()
        self.state = initial_state(self.config)
        self.plant = SimplePlant(**plant)
        self.tamper = None  # callable(CycleInputs) -> CycleInputs
        self.history: list = []
        self.outputs = None

    def run(self, cycles: int, until=None):
        from firmware.cycle import step

        for _ in range(cycles):
            inputs = self.plant.inputs()
            if self.tamper is not None:
                inputs = self.tamper(inputs)
            self.state, self.outputs = step(self.state, inputs, self.config)
            cmd = tuple(c.target_velocity_mps for c in self.outputs.commands)
            self.history.append((self.state.mode, self.state.faults, cmd, self.outputs.signals))
            self.plant.step(cmd, PERIOD_S)
            if until is not None and until(self):
                return True
        return until is None

    def displace(self, angles_rad: tuple[float, float], seconds: float = 0.4) -> None:
        """A hand takes the payload out to ``angles_rad`` (a smooth move over
        ``seconds``) and lets go: the angle never jumps, so the filters see a
        physical motion."""
        p = self.plant
        start = list(p.theta)
        n = max(1, round(seconds / PERIOD_S))
        for k in range(1, n + 1):
            u = k / n
            blend, rate = u * u * (3 - 2 * u), 6 * u * (1 - u) / seconds
            for i in range(2):
                p.theta[i] = start[i] + (angles_rad[i] - start[i]) * blend
                p.theta_dot[i] = (angles_rad[i] - start[i]) * rate
            self.run(1)

    @property
    def mode(self):
        return self.state.mode

    def start(self, mode_request=ModeRequest.COOPERATION, max_cycles=2000):
        """Through start-up to the requested mode."""
        from drivers.frames import FirmwareMode

        if self.mode != FirmwareMode.IDLE:
            assert self.run(max_cycles, until=lambda h: h.mode == FirmwareMode.IDLE), \
                (self.mode, self.state.faults)
        self.plant.mode_request = mode_request  # pressed now that the crane is ready
        want = {ModeRequest.COOPERATION: FirmwareMode.COOPERATION,
                ModeRequest.AUTONOMOUS: FirmwareMode.AUTONOMOUS}[mode_request]
        assert self.run(max_cycles, until=lambda h: h.mode == want), (self.mode, self.state.faults)
