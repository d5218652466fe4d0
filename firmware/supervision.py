"""Fault detection: the cycle's supervision phase (SPEC 7).

``supervise`` turns one period's inputs and estimates into the faults active
now (bits of ``safety.Fault``), then latches them: a fault stays until a reset
from the pendant, and a reset clears only what is gone. What each fault does
to the crane is the mode machine's business (``modes``).
"""
from __future__ import annotations

from drivers.canopen_master import emcy_text, nmt_state_text
from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode, StatusWord

from .config import Config
from .estimation import Estimates
from .inputs import SOURCES, CycleInputs
from .safety import ACTIVE_MODES, F, describe, drives_enabled, latch
from .units import DEG, G, finite

#: after power-up, sources that have never been heard get this long before their
#: silence is a fault (the nodes boot at their own pace)
STARTUP_GRACE_S = 2.0
#: start-up fails when homing has not succeeded within this many homing times, plus the grace
HOMING_ATTEMPTS = 4

_DRIVE_FAULT_BIT = int(StatusWord.FAULT)
_NAMED_BY_PLAUSIBILITY = F.IMPLAUSIBLE_PHYSICS | F.DRIVE_NOT_FOLLOWING | F.WINCH_DISAGREEMENT
_OPERATION_ENABLED_BIT = int(StatusWord.OPERATION_ENABLED)



def estimator_faults(s, est: Estimates, inp: CycleInputs, config: Config) -> int:
    """What the estimates say: disagreeing sensors, limits, implausible physics."""
    g, m, saf = config.geometry, config.mass, config.safety
    active = 0
    if est.winch_disagreement:
        active |= F.WINCH_DISAGREEMENT
    if est.length_ok and not g.cable_length_min_m <= est.cable_length_m <= g.cable_length_max_m:
        active |= F.IMPLAUSIBLE_VALUE
    if est.angle_disagreement:
        active |= F.ENCODER_HALL_DISAGREEMENT
    th = est.theta_rad
    if est.angle_ready and max(abs(th[0]), abs(th[1])) > config.angle_sensor.angle_limit_deg * DEG:
        active |= F.CABLE_ANGLE_LIMIT
    lc = inp.load_cell
    # (armed from the first mass estimate: a load is on the hook before the estimate has settled)
    if s.mass.updates and est.mass_kg > m.unloaded_kg and lc is not None and est.tension_N < saf.slack_tension_N:
        active |= F.SLACK_CABLE
    limit_kg = m.rating_kg * (1 + m.overload_margin)
    if est.mass_valid and est.mass_kg > limit_kg:
        active |= F.OVERLOAD
    # always on: the cell's overrange bit, a tension no lift within the limits can
    # give, and outside float what hangs now (float has its payload-change watch). On the
    # elastic rope a step of the winch's acceleration (its limit, from one period to the
    # next) overshoots: the spring's tension swings to twice the step, m (g + 2 a_max)
    a_max = config.limits.winch_acceleration_max_mps2
    if lc is not None and (lc.overrange or lc.tension_N > limit_kg * (G + 2.0 * a_max)):
        active |= F.OVERLOAD
    # What hangs now, with or without a learned mass (the mass is learned only while the
    # load is quiet, which a crane moving autonomously may not give it). In float, or
    # without a learned mass to compare with (just after a payload change in float), a
    # hand may be on the load: pushing down it adds to the tension what a heavier payload
    # would, so beyond the limit by more than the force a person is allowed before it is
    # called a payload change it is the payload, whatever he does
    hand = s.float_active or not est.loaded
    if s.mode != FirmwareMode.STARTUP \
            and s.mass_watch.judged_kg > limit_kg + (m.payload_change_N / G if hand else 0.0):
        active |= F.OVERLOAD
    if not finite(*th, *est.theta_dot_radps, est.payload_accel_mps2, *est.cart_accel_mps2,
                   est.winch_accel_mps2) or (lc is not None and not finite(est.operator_force_N)):
        active |= F.IMPLAUSIBLE_VALUE
    return active


def source_faults(s, inp: CycleInputs) -> int:
    """Silent sources: any, once the start-up grace is over. During it (start-up, drives
    disabled, nothing can move) a node may still be booting, or stall for a moment as a
    process starting up on a loaded machine does: start-up waits for every source to be
    valid at once (modes), and a source that never settles within the grace is a fault."""
    grace = s.mode == FirmwareMode.STARTUP and s.cycles_in_mode < round(STARTUP_GRACE_S / PERIOD_S)
    active = 0
    for src in SOURCES:
        if not grace and getattr(inp, src.field) is None:
            active |= src.fault
    # (both buckets see every period: the slow one trips on persistent low rates)
    if s.e2e_bucket.step(inp.e2e_errors) | s.e2e_slow_bucket.step(inp.e2e_errors):
        active |= F.E2E_ERRORS
    if inp.foreign_frames:
        active |= F.FOREIGN_SENDER
    return active


#: the timeout fault of each CycleInputs field's source (a drive's TPDO1 among them)
_TIMEOUT_OF = {src.field: src.fault for src in SOURCES}


def drive_faults(s, inp: CycleInputs, config: Config) -> int:
    """A drive in fault, or one that left operation enabled by itself (its watchdog, a
    quick stop) while the firmware believes it is moving the crane."""
    enabled_wanted = s.mode in ACTIVE_MODES or s.mode == FirmwareMode.CONTROLLED_STOP
    active = 0
    for ax in s.axes:
        d = getattr(inp, ax.drive_field)
        if d is None:
            # a drive gone silent (its timeout latched): its fault, latched too, is not known to be
            # gone (a press with its status missing said "reset: drive_fault" with the drive still
            # in FAULT, and the fault came again when its status was back; helper-26)
            if s.faults & _TIMEOUT_OF[ax.drive_field] and s.faults & F.DRIVE_FAULT:
                active |= F.DRIVE_FAULT
            continue
        if d.status_word & _DRIVE_FAULT_BIT:
            active |= F.DRIVE_FAULT
        off = enabled_wanted and not d.status_word & _OPERATION_ENABLED_BIT
        ax.drive_off_cycles = ax.drive_off_cycles + 1 if off else 0
        if ax.drive_off_cycles > config.safety.drive_enable_cycles:
            active |= F.DRIVE_FAULT
    return active


#: CiA 301 NMT states in a heartbeat
NMT_BOOT_UP, NMT_OPERATIONAL = 0, 5
#: our mark for a drive whose heartbeat was heard and then lost
HEARTBEAT_LOST = -1


def canopen_faults(s, inp: CycleInputs) -> tuple[int, list[str]]:
    """The drives as CANopen nodes: each one's heartbeat (monitored from the first one
    heard, as a CiA 301 consumer does: lost, a boot-up of a drive that reset, any NMT
    state but operational) and its EMCYs (an error code other than 0, the error reset,
    is a drive fault; both said in words). During the start-up grace (drives disabled,
    nothing can move) a drive may still be booting, or its heartbeat stall for a moment as
    the sensors' frames may (source_faults): its EMCYs count, its heartbeat not yet, and
    start-up waits for every drive heard to be operational (``drives_operational``)."""
    grace = s.mode == FirmwareMode.STARTUP and s.cycles_in_mode < round(STARTUP_GRACE_S / PERIOD_S)
    active, events = 0, []
    for k, (axis, hb, emcy) in enumerate(zip("XYZ", inp.drive_heartbeats, inp.drive_emcys)):
        seen = s.nmt_states[k]
        if hb is not None:
            if hb.nmt_state != seen:
                if seen == HEARTBEAT_LOST:
                    events.append(f"drive {axis}: heartbeat back, NMT state {nmt_state_text(hb.nmt_state)}")
                elif seen is not None or hb.nmt_state != NMT_OPERATIONAL:
                    what = ("booted (it reset): it needs its configuration again (the fault reset gives it); its "
                            "position continues from the last one known"
                            if hb.nmt_state == NMT_BOOT_UP
                            else f"is in NMT state {nmt_state_text(hb.nmt_state)}")
                    events.append(f"drive {axis} {what}")
                s.nmt_states[k] = hb.nmt_state
        elif seen is not None and seen != HEARTBEAT_LOST:
            events.append(f"drive {axis}: heartbeat lost")
            s.nmt_states[k] = HEARTBEAT_LOST
        if not grace and s.nmt_states[k] not in (None, NMT_OPERATIONAL):
            active |= F.DRIVE_FAULT
        if emcy is not None:
            if emcy.error_code:
                active |= F.DRIVE_FAULT
                events.append(f"drive {axis} {emcy_text(emcy.error_code, emcy.error_register)}")
            else:
                events.append(f"drive {axis} EMCY error reset (its errors cleared)")
    return active, events


def drive_restarts(s, inp: CycleInputs) -> None:
    """Before the drives' feedback is read: a drive whose heartbeat says it may have reset
    (a boot-up; or it left operational, the boot-up perhaps hidden by the state after it
    in the same period; or it comes back in any state but operational after its heartbeat
    was lost) has its position re-referenced at its next TPDO1 (``DriveFeedback``), and
    needs its configuration again (the operator's fault reset gives it)."""
    for k, hb in enumerate(inp.drive_heartbeats):
        if hb is None:
            continue
        seen, state = s.nmt_states[k], hb.nmt_state
        if state == seen or state == NMT_OPERATIONAL:
            continue
        if state == NMT_BOOT_UP or seen in (NMT_OPERATIONAL, HEARTBEAT_LOST):
            s.feedback[k].rereference()
            s.drive_restarted[k] = True


def _reconfiguring(s, inp: CycleInputs, reset: bool, config: Config) -> tuple[bool, list[str]]:
    """drive_recovery while drives are being configured again (see there)."""
    events = []
    s.reconfigure_done |= inp.drives_configured & set(s.reconfiguring)
    names = ", ".join(s.reconfiguring)
    failed = inp.drives_not_configured & set(s.reconfiguring)
    if failed:
        s.reconfiguring, s.reconfigure_wait, s.reconfigure_done = (), 0, set()
        events.append(f"drive {', '.join(sorted(failed))} could not be configured again: the fault reset "
                      "lapsed (the drive fault stays; press it again to retry)")
        return reset, events
    back = all(a in s.reconfigure_done and s.nmt_states["XYZ".index(a)] == NMT_OPERATIONAL
               and _status(inp, a) is not None for a in s.reconfiguring)
    s.reconfigure_wait -= 1
    if back:
        for a in s.reconfiguring:
            s.drive_restarted["XYZ".index(a)] = False
        faulted = tuple(a for a in "XYZ" if _in_fault(inp, a))
        s.reconfiguring, s.reconfigure_wait, s.reconfigure_done = (), 0, set()
        if faulted and not drives_enabled(s.mode):
            # in FAULT too: its fault reset as for any drive in FAULT, then the press applies
            _start_fault_reset(s, faulted, config)
            events.append(f"drive {names} operational again after its configuration; drive "
                          f"{', '.join(faulted)} told to reset its fault (control word bit 7); the reset "
                          "applies once it has left it")
            return False, events
        events.append(f"drive {names} operational again after its configuration: the fault reset applies")
        return True, events
    if s.reconfigure_wait <= 0:
        s.reconfiguring, s.reconfigure_done = (), set()
        events.append(f"drive {names} not operational {config.drives.reconfigure_timeout_s:g} s after its "
                      "configuration was asked: the fault reset lapsed (the drive fault stays)")
    return reset, events


def drive_recovery(s, inp: CycleInputs, reset: bool, config: Config) -> tuple[bool, list[str]]:
    """A drive that reset mid-run (boot-up, then pre-operational: no PDOs) needs its
    configuration and an NMT start again, which only its master can give: on the
    operator's fault reset the cycle asks for it (``s.reconfigure``, this period only;
    the service's background worker runs the SDO transfers, never the loop), for every
    drive that may have reset since it was configured (``drive_restarts``), or is not
    operational, or silent. The press clears at once what is gone; the drives' faults
    are cleared by the reset applied again when the worker has reported them configured
    (``inp.drives_configured``) and they are operational with their TPDO1 back (one press
    does it all: a drive then in FAULT has its fault reset first, as below); it lapses if the
    worker failed, or after ``[drives] reconfigure_timeout_s``.
    A drive in FAULT (its status word) leaves it only on the rising edge of the control
    word's fault reset (bit 7), which goes out from the press's period and takes effect at
    the next SYNC; while a drive is still in FAULT the bit goes on as a train, set and clear
    for FAULT_RESET_ON_PERIODS each (a synchronous RPDO lost, or overwritten by the next
    before its SYNC, would lose a one-period pulse; a bit held high would give a drive whose
    cause goes meanwhile no new edge), so the press is held until every such drive has left
    FAULT, then applies (one press), or lapses after ``[drives] fault_reset_timeout_s`` with
    the drive still in it (its fault is not gone). A press meanwhile (a train or a
    configuration under way) is the same press: its time starts again, and nothing is reset
    before the drives are back (a second press cleared the other faults with a drive still in
    FAULT). Bit 7 goes out from the train alone (``fault_reset_pulse``), not from the press: in
    a controlled stop a drive in FAULT is not told, and that is said (press again at rest).
    Returns this period's reset and the events."""
    s.reconfigure, events = (), []
    s.fault_reset_pulse = False
    if s.fault_resetting:
        names = ", ".join(s.fault_resetting)
        if reset:  # pressed again meanwhile: still one press, its time from now (not applied to the rest)
            s.fault_reset_wait, reset = _fault_reset_periods(config) + 1, False
        # (a drive whose status word is not here this period has not shown it left FAULT)
        still = [a for a in s.fault_resetting if _in_fault(inp, a) or _status(inp, a) is None]
        s.fault_reset_wait -= 1
        if not still:
            s.fault_resetting, s.fault_reset_wait = (), 0
            events.append(f"drive {names} left its fault: the fault reset applies")
            return True, events
        if s.fault_reset_wait <= 0:
            s.fault_resetting = ()
            events.append(f"drive {', '.join(still)} still in fault {config.drives.fault_reset_timeout_s:g} s after "
                          "the fault reset: the reset lapsed (the drive fault stays)")
        else:  # bit 7 as a train until the drive has left FAULT (see FAULT_RESET_ON_PERIODS)
            since = _fault_reset_periods(config) - s.fault_reset_wait
            s.fault_reset_pulse = not drives_enabled(s.mode) and since % FAULT_RESET_TRAIN < FAULT_RESET_ON_PERIODS
        return reset, events
    if s.reconfiguring:  # (a press meanwhile is the one under way: applied when they are back)
        return _reconfiguring(s, inp, False, config)
    if reset:
        need = tuple(a for a, state, restarted in zip("XYZ", s.nmt_states, s.drive_restarted)
                     if restarted or state not in (None, NMT_OPERATIONAL))
        if need:
            s.reconfigure = s.reconfiguring = need
            s.reconfigure_done = set()
            s.reconfigure_wait = max(1, round(config.drives.reconfigure_timeout_s / PERIOD_S))
            events.append(f"fault reset: drive {', '.join(need)} configured again (identity, SDO configuration, "
                          "NMT start); the reset applies to its faults once it is operational")
            return reset, events
        # (the control word carries bit 7 only while the drives are not enabled: in a
        # controlled stop the press acts as before, on what is gone)
        faulted = tuple(a for a in "XYZ" if _in_fault(inp, a))
        if faulted and drives_enabled(s.mode):
            events.append(f"fault reset during the controlled stop: drive {', '.join(faulted)} is in FAULT, "
                          "which a press resets once the crane is at rest (press again then)")
            return reset, events
        if faulted:
            _start_fault_reset(s, faulted, config)
            events.append(f"fault reset: drive {', '.join(faulted)} told to reset its fault (control word bit 7); "
                          "the reset applies once it has left it")
            return False, events
    return reset, events


#: while a drive is in FAULT after a press, bit 7 is set for this many periods, then clear for as
#: many, and so on: each set phase spans several SYNCs (a lost or overwritten RPDO loses no edge),
#: and a fault whose cause goes while the press is held is reset on the next rising edge (held
#: high, the bit gave the drive no new edge, and a second press was needed)
FAULT_RESET_ON_PERIODS = 5
FAULT_RESET_TRAIN = 2 * FAULT_RESET_ON_PERIODS


def _fault_reset_periods(config: Config) -> int:
    return max(1, round(config.drives.fault_reset_timeout_s / PERIOD_S))


def _start_fault_reset(s, faulted: tuple[str, ...], config: Config) -> None:
    """Bit 7 out from this period, as a train while these drives are in FAULT (drive_recovery)."""
    s.fault_resetting, s.fault_reset_pulse = faulted, True
    s.fault_reset_wait = _fault_reset_periods(config)


def _status(inp: CycleInputs, axis: str):
    """The drive's status (this period's TPDO1), or None if it is not here."""
    return getattr(inp, f"drive_{axis.lower()}")


def _in_fault(inp: CycleInputs, axis: str) -> bool:
    """The drive's status word (this period's TPDO1) says FAULT."""
    d = _status(inp, axis)
    return d is not None and bool(d.status_word & _DRIVE_FAULT_BIT)


def drives_operational(s) -> bool:
    """Every drive whose heartbeat has been heard is operational now (start-up waits for it)."""
    return all(state in (None, NMT_OPERATIONAL) for state in s.nmt_states)


def motion_faults(s, inp: CycleInputs, est: Estimates, config: Config) -> int:
    """Overruns in a row, a cart beyond its workspace, homing that never succeeds."""
    saf = config.safety
    active = 0
    if inp.overruns_in_row >= saf.overrun_limit:
        active |= F.LOOP_OVERRUNS
    for ax in s.carts:
        d = getattr(inp, ax.drive_field)
        if d is not None and not -saf.wall_breach_m <= d.position_m <= ax.workspace_m + saf.wall_breach_m:
            active |= F.WALL_BREACH
    homed = est.angle_ready and s.winch.homed
    limit = round((config.angle_sensor.homing_time_s * HOMING_ATTEMPTS + STARTUP_GRACE_S) / PERIOD_S)
    if s.mode == FirmwareMode.STARTUP and s.cycles_in_mode > limit and not homed:
        active |= F.HOMING_FAILED
    if s.faults & F.HOMING_FAILED and not homed:
        active |= F.HOMING_FAILED  # its cause lasts until homing succeeds
    return active


def payload_faults(s, est: Estimates, config: Config) -> tuple[int, list[str]]:
    """A payload change in float holds lifting until the mass is estimated again."""
    w, events = s.mass_watch, []
    # (a person pushing against an end of the vertical range moves nothing: a change only
    # if it lasts there)
    f = config.float
    at_bottom = est.cable_length_m > 0.5 * (f.min_length_m + f.max_length_m)
    if w.float_change(s.float_active, est.operator_force_N, s.winch.float_ctl.at_wall, at_bottom):
        w.hold = True
        s.mass.reset()
        events.append(f"payload change in float ({est.operator_force_N:+.0f} N): lifting held, "
                      "the mass is estimated again")
    if w.changed_at_start:
        w.changed_at_start = False
        events.append("payload change before float: float refused, lifting held, the mass is estimated again")
    if est.mass_relearned:
        events.append(f"payload changed ({est.mass_instant_kg:.1f} kg hang now): the mass is estimated again")
    return (F.PAYLOAD_CHANGE if w.hold else 0), events


def supervise(s, inp: CycleInputs, est: Estimates, insane: bool, reset: bool, config: Config) -> list[str]:
    """The supervision phase: this period's faults, latched into ``s.faults``; the events."""
    active = F.IMPLAUSIBLE_VALUE if insane else 0
    active |= estimator_faults(s, est, inp, config)
    active |= source_faults(s, inp)
    active |= drive_faults(s, inp, config)
    nmt, nmt_events = canopen_faults(s, inp)
    active |= nmt
    active |= motion_faults(s, inp, est, config)
    active |= s.plausibility.check(s, inp, est, drives_enabled(s.mode))
    payload, events = payload_faults(s, est, config)
    events = nmt_events + events
    active |= payload
    # a late wake-up, judged on the time since the last period in whole periods: any
    # wake-up later than the limit is caught (and one less than a period below it may be)
    gap_s = inp.periods * PERIOD_S
    late = gap_s > config.safety.late_wakeup_limit_s
    if late:
        active |= F.LOOP_OVERRUNS
    before = s.faults
    s.faults = latch(s.faults, active, reset)
    if late:
        events.append(f"late wake-up: {inp.periods - 1} periods missed ({gap_s * 1e3:g} ms since the last; "
                      f"limit {config.safety.late_wakeup_limit_s * 1e3:g} ms)")
    if s.faults & ~before:
        why = s.plausibility.reasons if s.faults & ~before & _NAMED_BY_PLAUSIBILITY else []
        events.append(f"fault: {describe(s.faults & ~before)}" + (f" ({'; '.join(why)})" if why else ""))
    if inp.foreign_frames and s.faults & ~before & F.FOREIGN_SENDER:
        events.append("another node sends frames with the firmware's own identifiers: "
                      "a forger or a second firmware on the bus")
    if before & ~s.faults:
        events.append(f"reset: {describe(before & ~s.faults)}")
    return events
