"""The mode machine (SPEC 7): start-up, idle, cooperation, autonomous, float alone,
controlled stop, fault; and what the pendant asks of it.

Mode requests come only from the pendant's frame, need its dead-man and act
on the press, never while a button is held: after a stop or a reset the crane
never resumes by itself. Every transition is an event for the log.
"""
from __future__ import annotations

from typing import NamedTuple

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode, ModeRequest, Pendant

from .config import Config
from .estimation import Estimates
from .inputs import SOURCES, CycleInputs
from .safety import ACTIVE_MODES, INHIBIT_LIFT, STOPPING
from .supervision import drives_operational


class PendantRequest(NamedTuple):
    """What the operator asks this period."""

    deadman: bool
    mode: int        # a ModeRequest, on its press and with the dead-man only
    float_on: bool   # held, with the dead-man
    reset: bool      # the fault-reset button's press
    stop: bool


NOTHING = PendantRequest(False, ModeRequest.NONE, False, False, False)


def read_pendant(s, pendant: Pendant | None, shutdown: bool) -> PendantRequest:
    """The request of the pendant frame (edges against the last one); a shutdown asks for a stop."""
    if pendant is None:
        s.previous_request = ModeRequest.NONE
        req = NOTHING
    else:
        reset = bool(pendant.fault_reset) and not s.previous_reset
        s.previous_reset = bool(pendant.fault_reset)
        deadman = bool(pendant.deadman)
        press = pendant.mode_request if pendant.mode_request != s.previous_request else ModeRequest.NONE
        s.previous_request = pendant.mode_request
        req = PendantRequest(deadman, press if deadman else ModeRequest.NONE,
                             bool(pendant.float_request) and deadman, reset, bool(pendant.stop_request))
    if shutdown:
        req = PendantRequest(req.deadman, ModeRequest.NONE, False, req.reset, True)
    return req


def homed(s) -> bool:
    """Both angle encoders and the cable length are homed: nothing moves before."""
    return all(ax.homed for ax in s.axes)


def stopping(s) -> bool:
    """A latched fault that stops the crane."""
    return bool(s.faults & STOPPING)


def lift_inhibited(s, est: Estimates) -> bool:
    """No lifting: overload, or no valid mass to float with."""
    return bool(s.faults & INHIBIT_LIFT) or not est.mass_valid


#: a cooperation request is judged on the force estimate averaged over this (every period)
START_FORCE_TIME_S = 0.05


def _start_force(s, est: Estimates) -> None:
    """The force estimate on the payload per axis, averaged over START_FORCE_TIME_S (every
    period, so that a request as soon as the crane is idle has it; it reads 0 until homed)."""
    a = PERIOD_S / START_FORCE_TIME_S
    (mx, my), (fx, fy) = s.start_force_N, est.operator_force_xy_N
    s.start_force_N = (mx + a * (fx - mx), my + a * (fy - my))


def _next_mode(s, inp: CycleInputs, est: Estimates, req: PendantRequest, config: Config) -> FirmwareMode:
    mode, stop, saf = s.mode, stopping(s), config.safety
    _start_force(s, est)
    if mode == FirmwareMode.STARTUP:
        if stop:
            return FirmwareMode.FAULT
        # (a drive being configured again: not before it is)
        ready = homed(s) and drives_operational(s) and not s.reconfiguring \
            and all(getattr(inp, src.field) is not None for src in SOURCES)
        return FirmwareMode.IDLE if ready else mode
    if mode == FirmwareMode.FAULT:
        # a reset homes the angle and the cable length again before anything can move
        return FirmwareMode.STARTUP if not stop and req.reset else mode
    if mode == FirmwareMode.IDLE:
        if stop:
            return FirmwareMode.FAULT
        if inp.shutdown or not homed(s):
            return mode
        # no active mode while the stop is held or the dead-man released: the active
        # modes would stop again at once (a mode, a stop, idle, every period)
        if req.stop or not req.deadman:
            s.coop_wait = 0
            return mode
        c = config.cooperation
        if req.mode == ModeRequest.COOPERATION or (s.coop_wait and req.mode == ModeRequest.NONE):
            push = max(abs(f) for f in s.start_force_N)
            if c.law != "intent" or push <= c.start_force_N:
                s.coop_wait = 0
                return FirmwareMode.COOPERATION
            # the law would follow it: a hand on the load, the force observer still
            # settling after homing, or (uncommissioned) a Hall offset that reads as one.
            # The request waits for the force to fall below the threshold, then is refused
            s.coop_wait += 1
            if s.coop_wait > round(c.start_wait_s / PERIOD_S):
                s.coop_wait = 0
                s.refusal = (f"cooperation refused: {push:.1f} N on the payload for {c.start_wait_s:g} s after "
                             f"it was asked for (a hand on it, or the angle zero off: commission with "
                             f"crane-calibrate)")
            return mode
        s.coop_wait = 0
        if req.mode == ModeRequest.AUTONOMOUS:
            return FirmwareMode.AUTONOMOUS
        return FirmwareMode.FLOAT_ONLY if req.float_on and not lift_inhibited(s, est) else mode
    if mode in ACTIVE_MODES:
        if stop or not req.deadman or req.stop or req.mode == ModeRequest.IDLE:
            s.stop_target = FirmwareMode.FAULT if stop else FirmwareMode.IDLE
            return FirmwareMode.CONTROLLED_STOP
        if req.mode == ModeRequest.COOPERATION:
            return FirmwareMode.COOPERATION
        if req.mode == ModeRequest.AUTONOMOUS:
            return FirmwareMode.AUTONOMOUS
        return mode
    # controlled stop: to rest, or out of time
    if stop:
        s.stop_target = FirmwareMode.FAULT
    dz = inp.drive_z
    at_rest = all(ax.commanded == 0.0 for ax in s.axes) and all(
        abs(v) < saf.standstill_mps for v in (*est.cart_velocity_mps, dz.velocity_mps if dz else 0.0))
    return s.stop_target if at_rest or s.cycles_in_mode > round(saf.stop_timeout_s / PERIOD_S) else mode


def update_mode(s, inp: CycleInputs, est: Estimates, req: PendantRequest, config: Config) -> list[str]:
    """The mode phase: one transition at most; entering an active mode takes over the
    carts' controllers from where the carts are (bumpless)."""
    mode = s.mode
    s.refusal = None
    new = _next_mode(s, inp, est, req, config)
    if new == mode:
        s.cycles_in_mode += 1
        return [s.refusal] if s.refusal else []
    if new in ACTIVE_MODES and mode not in ACTIVE_MODES:
        for ax, x, v in zip(s.carts, est.cart_position_m, est.cart_velocity_mps):
            ax.controller.reset(x, v)
    if new == FirmwareMode.STARTUP:
        for ax in s.axes:
            ax.rehome()
        s.plausibility.reset()
    s.mode, s.cycles_in_mode, s.coop_wait = new, 0, 0
    return [f"mode: {mode.name} -> {new.name}"]
