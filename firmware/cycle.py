"""The firmware's 500 Hz cycle as pure code: ``step(state, inputs, config)``.

No I/O: inputs are the decoded, checked frames of one SYNC period; outputs are
the drive commands actually sent (after every limit), the status frame's
content and the internal signals worth plotting. The live loop, the lockstep
bench and the replay tool all call this same function. ``step`` advances the
state it is given in place (the filters are stateful objects) and returns it;
nothing else is kept anywhere, so a cycle is a deterministic function of the
state, the inputs and the configuration (the one ``initial_state`` was built
from: the per-axis objects keep their parameters).

One period is a list of phases, each in the module named for it:

    feedback   drive_feedback.py  the drives' TPDO1 (counts) in SI, their velocity differenced
    sanitise   inputs.py          frames with a non-finite number dropped; the Hall length calibrated
    estimate   estimation/        length, accelerations, angles, payload acceleration, mass, force
    pendant    modes.py           what the operator asks (edges, dead-man)
    supervise  supervision.py     faults detected and latched
    mode       modes.py           one transition of the mode machine at most
    control    control/           each cart's law or stop ramp, the winch's float mode
    limit      control/limits.py  nothing non-finite or beyond a speed limit leaves
    outputs    outputs.py         commands with the mode's control word, status, signals
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode

from .axes import CartAxis, WinchAxis
from .config import Config
from .control import control
from .control.limits import limit_commands
from .drive_feedback import DriveFeedback, drive_feedback
from .estimation import estimate
from .estimation.vertical import MassEstimator, MassWatch, VerticalSignals
from .inputs import CycleInputs, hall_length_calibrated, sanitise
from .modes import read_pendant, update_mode
from .outputs import CycleOutputs, outputs
from .plausibility import Plausibility
from .safety import NO_FAULT, F, LeakyBucket, drives_enabled
from .supervision import drive_recovery, drive_restarts, supervise


@dataclass
class FirmwareState:
    """Everything the cycle remembers from one period to the next."""

    carts: tuple[CartAxis, CartAxis]  # X (bridge, theta1), Y (trolley, theta2)
    winch: WinchAxis                  # Z
    mass: MassEstimator
    mass_watch: MassWatch
    #: the tension aligned with the accelerometer, the accelerometer's drift
    vertical_signals: VerticalSignals
    e2e_bucket: LeakyBucket
    #: persistent low-rate errors, which the fast bucket forgets
    e2e_slow_bucket: LeakyBucket
    plausibility: Plausibility
    #: the configuration the per-axis objects were built from: ``step`` takes no other
    built_from: Config = field(default=None, repr=False, compare=False)
    mode: FirmwareMode = FirmwareMode.STARTUP
    stop_target: FirmwareMode = FirmwareMode.IDLE
    faults: int = NO_FAULT  # latched, bits of safety.Fault
    cycles_in_mode: int = 0
    float_active: bool = False
    #: why the mode phase refused a request this period (an event), or None
    refusal: str | None = None
    #: periods a cooperation request has waited for the force estimate to fall below
    #: [cooperation] start_force_N (0: none waiting)
    coop_wait: int = 0
    #: the force estimate on the payload per axis (N), averaged over modes.START_FORCE_TIME_S:
    #: what a cooperation request is judged on (the estimate's noise on a light payload
    #: on a long cable, +-3 N, passed below start_force_N for a moment, and an uncommissioned
    #: Hall offset reading 2 N was let in)
    start_force_N: tuple[float, float] = (0.0, 0.0)
    previous_reset: bool = False
    previous_request: int = 0
    #: the controller gains and the length they were computed for
    gains_length_m: float = float("nan")
    gains: tuple = ()
    #: X, Y, Z: the order of the drive commands (the carts, then the winch)
    axes: tuple[CartAxis, CartAxis, WinchAxis] = ()
    #: X, Y, Z: each drive's NMT state from its heartbeat (None: none heard yet; -1: lost)
    nmt_states: list = field(default_factory=lambda: [None, None, None])
    #: the drives (axis letters) to configure again, asked this period (the service's
    #: background worker, or the lockstep, does it: SDO never runs in the period)
    reconfigure: tuple = ()
    #: the drives being configured again, and the periods left for the reset to apply
    reconfiguring: tuple = ()
    reconfigure_wait: int = 0
    #: of those, the ones the worker reported configured
    reconfigure_done: set = field(default_factory=set)
    #: the drives in FAULT told to reset it (control word bit 7, ``fault_reset_pulse``, from
    #: the period of the press until they have left it), and the periods left for them to leave it
    fault_resetting: tuple = ()
    fault_reset_wait: int = 0
    fault_reset_pulse: bool = False
    #: X, Y, Z: the drive may have reset since it was last configured (it needs it again)
    drive_restarted: list = field(default_factory=lambda: [False, False, False])
    #: periods the cycle has run (a pause's missed periods among them): the drives'
    #: velocities are differenced over these
    periods_run: int = 0
    #: X, Y, Z: each drive's TPDO1 in SI (its last position, for the velocity)
    feedback: tuple[DriveFeedback, DriveFeedback, DriveFeedback] = ()

    def __post_init__(self):
        self.axes = (*self.carts, self.winch)


def initial_state(config: Config) -> FirmwareState:
    """The state at power-up, every estimator and controller built from ``config``."""
    g, a = config.geometry, config.angle_sensor
    return FirmwareState(
        carts=(CartAxis("X", "theta1", config, a.x, g.workspace_x_m),
               CartAxis("Y", "theta2", config, a.y, g.workspace_y_m)),
        winch=WinchAxis(config),
        mass=MassEstimator(config.mass.forgetting_factor, config.mass.initial_variance_kg2),
        mass_watch=MassWatch(round(config.mass.relearn_time_s / PERIOD_S), config.mass.quiet_force_N, PERIOD_S,
                             config.mass.payload_change_N, round(config.mass.payload_change_time_s / PERIOD_S),
                             round(config.mass.payload_change_wall_time_s / PERIOD_S)),
        vertical_signals=VerticalSignals(PERIOD_S, config.vertical.tension_align_hz,
                                         config.vertical.accel_bias_time_s),
        e2e_bucket=LeakyBucket(config.safety.e2e_error_limit, config.safety.e2e_leak_cycles),
        e2e_slow_bucket=LeakyBucket(config.safety.e2e_slow_error_limit, config.safety.e2e_slow_leak_cycles,
                                    cap=config.safety.e2e_slow_error_limit),
        plausibility=Plausibility(config),
        feedback=tuple(DriveFeedback(config.drives.counts_per_m(a)) for a in "XYZ"),
        built_from=config)


def step(s: FirmwareState, inp: CycleInputs, config: Config) -> tuple[FirmwareState, CycleOutputs]:
    """One period: the phases of the module docstring, in order. After a late wake-up
    (``inp.periods`` > 1) the periods that passed without a step run first, on the
    same frames with nothing fresh, so every filter, integrator and timeout advances
    by the time that really elapsed; their commands are never sent."""
    if config is not s.built_from:
        raise ValueError("step: the state was built from another configuration (its filters and "
                         "limits keep theirs): build the state with initial_state(config)")
    if inp.periods != 1:
        if inp.periods < 1:
            raise ValueError(f"step: periods = {inp.periods}: at least one period passes between two steps")
        return _after_a_pause(s, inp, config)
    return s, _period(s, inp, config)


def _period(s: FirmwareState, inp: CycleInputs, config: Config) -> CycleOutputs:
    # each call is one period: after a pause the missed ones ran first as quiet periods, so
    # what counts time counts these calls (``inp.periods`` is the late wake-up's to judge;
    # ``inp.cycle`` counts the loop's steps, not the periods that passed)
    s.periods_run += 1
    drive_restarts(s, inp)  # (before the feedback: a TPDO1 may come with the boot-up)
    inp = drive_feedback(s.feedback, inp, s.periods_run)
    inp, insane = sanitise(inp)
    inp = hall_length_calibrated(inp, config.winch.hall_offset_m)
    est = estimate(s, inp, config)
    req = read_pendant(s, inp.pendant, inp.shutdown)
    reset, events = drive_recovery(s, inp, req.reset, config)
    req = req._replace(reset=reset)
    events += supervise(s, inp, est, insane, req.reset, config)
    events += update_mode(s, inp, est, req, config)
    ctl = control(s, inp, est, req, config)
    if limit_commands(s.axes, ctl.commands, PERIOD_S, drives_enabled(s.mode)):
        s.faults |= F.IMPLAUSIBLE_VALUE
    return outputs(s, inp, est, ctl, req, events)


def _after_a_pause(s: FirmwareState, inp: CycleInputs, config: Config) -> tuple[FirmwareState, CycleOutputs]:
    # at most as many periods as the late wake-up limit: a longer pause is a fault anyway
    missed = min(inp.periods, math.ceil(config.safety.late_wakeup_limit_s / PERIOD_S) + 1) - 1
    quiet = dataclasses.replace(inp, fresh=frozenset(), e2e_errors=0, periods=1)
    sent = [ax.commanded for ax in s.axes]  # what the drives have really had all along
    events: list[str] = []
    for _ in range(missed):
        events.extend(_period(s, quiet, config).events)
    # the commands of the missed periods were never sent: this period's command is limited
    # from the last one that was (its acceleration, its stop ramp), not from theirs
    for ax, v in zip(s.axes, sent):
        ax.resume_from(v)
    out = _period(s, inp, config)  # this period's, which knows how many passed (supervision)
    return s, dataclasses.replace(out, events=(*events, *out.events))
