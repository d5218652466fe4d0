"""What one SYNC period brings: the sources the firmware listens to and their
checked frames (the first phase of the cycle, ``sanitise``).

``SOURCES`` is the one table of them: the DBC frame, the field of
``CycleInputs`` it lands in, its receive timeout and the fault its silence
raises. The receiver, the supervision, the replay tool and the simulator's
fault injectors all take the list from here.
"""
from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass

from drivers.codec import Codec
from drivers.dbc import PERIOD_S
from drivers.frames import Accelerometer, CableAngle, DriveStatus, Emcy, Heartbeat, LoadCell, Pendant, WinchSensor
from drivers.receiver import Receiver

from .config import Config
from .safety import F


@dataclass(frozen=True, slots=True)
class Source:
    """One frame the firmware listens to."""

    frame: str        # its DBC name
    field: str        # the CycleInputs field it arrives in
    timeout_key: str  # the [safety] key with its receive timeout, in cycles
    fault: int        # the fault its silence raises (safety.Fault)


SOURCES = (
    Source("CABLE_ANGLE", "cable_angle", "sensor_timeout_cycles", F.ANGLE_SENSOR_TIMEOUT),
    Source("WINCH_SENSOR", "winch", "sensor_timeout_cycles", F.WINCH_SENSOR_TIMEOUT),
    Source("LOAD_CELL", "load_cell", "sensor_timeout_cycles", F.LOAD_CELL_TIMEOUT),
    Source("ACCELEROMETER", "accelerometer", "sensor_timeout_cycles", F.ACCELEROMETER_TIMEOUT),
    Source("DRIVE_X_STATUS", "drive_x", "sensor_timeout_cycles", F.DRIVE_X_TIMEOUT),
    Source("DRIVE_Y_STATUS", "drive_y", "sensor_timeout_cycles", F.DRIVE_Y_TIMEOUT),
    Source("DRIVE_Z_STATUS", "drive_z", "sensor_timeout_cycles", F.DRIVE_Z_TIMEOUT),
    Source("PENDANT", "pendant", "pendant_timeout_cycles", F.PENDANT_TIMEOUT),
)
SOURCE_NAMES = tuple(s.frame for s in SOURCES)


#: the drives' CANopen consumer side, X, Y, Z: their heartbeats (NMT state) and EMCYs
DRIVE_HEARTBEATS = ("HB_DRIVE_X", "HB_DRIVE_Y", "HB_DRIVE_Z")
DRIVE_EMCYS = ("DRIVE_X_EMCY", "DRIVE_Y_EMCY", "DRIVE_Z_EMCY")
DRIVE_STATUSES = ("DRIVE_X_STATUS", "DRIVE_Y_STATUS", "DRIVE_Z_STATUS")

#: the frames the firmware sends itself: received, they come from another node
OWN_FRAMES = ("SYNC", "NMT", "DRIVE_X_CMD", "DRIVE_Y_CMD", "DRIVE_Z_CMD", "FW_STATUS", "FW_LOOP_STATS",
              "HB_FIRMWARE")


def source_timeouts(config: Config) -> dict[str, int]:
    """Receive timeout of every source, in cycles (for drivers.receiver.Receiver): the
    SOURCES, the drives' heartbeats (their consumer time) and EMCYs (events: only a
    fresh one is used)."""
    heartbeat = max(1, round(config.drives.heartbeat_timeout_s / PERIOD_S))
    return {**{s.frame: getattr(config.safety, s.timeout_key) for s in SOURCES},
            **{name: heartbeat for name in DRIVE_HEARTBEATS}, **{name: 1 for name in DRIVE_EMCYS}}


def receiver(codec: Codec, config: Config) -> Receiver:
    """The firmware's receiver: its sources with their timeouts, the E2E counter
    rules of the configuration, and its own identifiers watched for. The drives'
    heartbeats and EMCYs come on their own timers: one drained before SYNC is used,
    not late (half of a 50 ms heartbeat's frames come outside the SYNC window). So is
    the pendant's, late or not: the operator's latest word, a period old at most (its
    fault reset or mode press, its dead-man's release, must not be lost because the
    pendant answered after the window: on a loaded bench a quarter of its frames did,
    and a fault reset held for 100 ms, two frames, went unseen). The
    drives' TPDO1s carry no alive counter: a second one in a period (a replay, a
    duplicate) is rejected and counted as an E2E error, as a repeated counter is."""
    saf = config.safety
    return Receiver(codec, source_timeouts(config), saf.max_counter_step, saf.resync_frames,
                    frozenset(codec.specs[name].frame_id for name in OWN_FRAMES),
                    asynchronous=frozenset((*DRIVE_HEARTBEATS, *DRIVE_EMCYS, "PENDANT")),
                    once_per_cycle=frozenset(s.frame for s in SOURCES if not codec.specs[s.frame].protected))


@dataclass(frozen=True, slots=True)
class CycleInputs:
    """What one SYNC period brought. A frame is None when its source is not valid."""

    cycle: int
    cable_angle: CableAngle | None = None
    winch: WinchSensor | None = None
    load_cell: LoadCell | None = None
    accelerometer: Accelerometer | None = None
    drive_x: DriveStatus | None = None
    drive_y: DriveStatus | None = None
    drive_z: DriveStatus | None = None
    pendant: Pendant | None = None
    #: X, Y, Z: each drive's latest heartbeat within its consumer time (None: none, or lost)
    drive_heartbeats: tuple[Heartbeat | None, Heartbeat | None, Heartbeat | None] = (None, None, None)
    #: X, Y, Z: an EMCY a drive sent this period (None: none)
    drive_emcys: tuple[Emcy | None, Emcy | None, Emcy | None] = (None, None, None)
    #: the drives (axis letters) the service's background master finished configuring
    #: since the last period (``DriveRecovery``), and those it failed to
    drives_configured: frozenset[str] = frozenset()
    drives_not_configured: frozenset[str] = frozenset()
    #: X, Y, Z: each drive's TPDO1s received so far, in their windows or late (None: not
    #: counted); which SYNC a late drive's answer was to (``drive_feedback``)
    drive_answers: tuple[int | None, int | None, int | None] = (None, None, None)
    #: names of the sources that sent a new good frame this period
    fresh: frozenset[str] = frozenset()
    #: sources with a counter or CRC error this period
    e2e_errors: int = 0
    #: frames with the firmware's own identifiers received this period (another sender)
    foreign_frames: int = 0
    #: consecutive loop overruns up to this cycle (from the scheduler)
    overruns_in_row: int = 0
    #: the service is shutting down (SIGTERM): controlled stop, then drives disabled
    shutdown: bool = False
    #: periods elapsed since the last step (more than 1 after a late wake-up): the
    #: cycle advances its filters, integrators and timeouts by that much time
    periods: int = 1


def _emcy(monitor):
    """This period's EMCY of a drive: the last one, unless an error came before its reset
    in the same period (then the error: the drive reported a fault, however brief)."""
    if not monitor.fresh:
        return None
    first, last = monitor.first_this_cycle, monitor.latest
    return first if last.error_code == 0 and first is not None and first.error_code else last


def _answers(monitor) -> int:
    h = monitor.health
    return h.frames_ok + h.late_frames


def inputs_from_receiver(receiver, cycle: int, overruns_in_row: int = 0, shutdown: bool = False,
                         periods: int = 1, configured: tuple = (frozenset(), frozenset())) -> CycleInputs:
    """Collect one period's inputs from a drivers.receiver.Receiver (no I/O)."""
    monitors = receiver.monitors
    return CycleInputs(
        cycle, *(receiver.latest(s.frame) for s in SOURCES),
        drive_heartbeats=tuple(receiver.latest(n) if n in monitors else None for n in DRIVE_HEARTBEATS),
        drive_emcys=tuple(_emcy(monitors[n]) if n in monitors else None for n in DRIVE_EMCYS),
        drives_configured=configured[0], drives_not_configured=configured[1],
        drive_answers=tuple(_answers(monitors[n]) for n in DRIVE_STATUSES),
        fresh=frozenset(s.frame for s in SOURCES if monitors[s.frame].fresh),
        e2e_errors=sum(1 for s in SOURCES if monitors[s.frame].error_this_cycle),
        foreign_frames=receiver.foreign_this_cycle, overruns_in_row=overruns_in_row, shutdown=shutdown, periods=periods)


_GETTERS: dict[type, operator.attrgetter] = {}


def _sane(frame) -> bool:
    """Every number of a frame is finite (one sum: finite unless something is not)."""
    getter = _GETTERS.get(type(frame))
    if getter is None:
        names = [f.name for f in dataclasses.fields(frame)]
        assert len(names) >= 2  # attrgetter returns a tuple only for several names
        getter = _GETTERS[type(frame)] = operator.attrgetter(*names)
    return math.isfinite(sum(getter(frame)))


def hall_length_calibrated(inp: CycleInputs, offset_m: float) -> CycleInputs:
    """The winch frame with the site's Hall length offset ([winch] hall_offset_m)
    taken off, so every user of the Hall length (the length's reference and its
    tracking, the drum/Hall monitor, the plausibility residual) sees the calibrated one."""
    w = inp.winch
    if w is None or offset_m == 0.0:
        return inp
    return dataclasses.replace(inp, winch=WinchSensor(w.cable_enc_m, w.cable_hall_m - offset_m))


def sanitise(inp: CycleInputs) -> tuple[CycleInputs, bool]:
    """Drop any frame carrying a non-finite number; True if one was dropped.

    The drivers never deliver one (their ranges are finite), but the cycle does
    not rely on its callers for that: a NaN must never reach a filter or a command.
    """
    bad = [s for s in SOURCES if (frame := getattr(inp, s.field)) is not None and not _sane(frame)]
    if not bad:
        return inp, False
    return dataclasses.replace(inp, **{s.field: None for s in bad},
                               fresh=inp.fresh - {s.frame for s in bad}), True
