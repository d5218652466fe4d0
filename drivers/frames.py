"""Typed frame contents in SI units.

Field names are the DBC signal names (the E2E signals ``crc`` and ``counter``
are the packer's business and never appear here), so the DBC stays the single
source of truth: a test checks that every frame's fields match its signals.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag


class ControlWord(IntFlag):
    """The CiA 402 control word 0x6040 bits a velocity-mode drive gets."""

    SWITCH_ON = 0x01
    ENABLE_VOLTAGE = 0x02
    QUICK_STOP_N = 0x04  # active low: 0 requests a quick stop
    ENABLE_OPERATION = 0x08
    FAULT_RESET = 0x80  # on its rising edge


#: Control words of the CiA 402 device state machine.
CW_DISABLE_VOLTAGE = ControlWord(0)
CW_QUICK_STOP = ControlWord.ENABLE_VOLTAGE
CW_SHUTDOWN = ControlWord.ENABLE_VOLTAGE | ControlWord.QUICK_STOP_N
CW_SWITCH_ON = CW_SHUTDOWN | ControlWord.SWITCH_ON
CW_ENABLE_OPERATION = CW_SWITCH_ON | ControlWord.ENABLE_OPERATION
CW_FAULT_RESET = ControlWord.FAULT_RESET


class StatusWord(IntFlag):
    """CiA 402 status word 0x6041 (the low byte's device state, and two bits above)."""

    READY_TO_SWITCH_ON = 0x01
    SWITCHED_ON = 0x02
    OPERATION_ENABLED = 0x04
    FAULT = 0x08
    VOLTAGE_ENABLED = 0x10
    QUICK_STOP_N = 0x20  # 0 while a quick stop is active
    SWITCH_ON_DISABLED = 0x40
    WARNING = 0x80
    REMOTE = 0x200
    TARGET_REACHED = 0x400


class ModeRequest(IntEnum):
    NONE = 0
    IDLE = 1
    COOPERATION = 2
    AUTONOMOUS = 3


class FirmwareMode(IntEnum):
    STARTUP = 0
    IDLE = 1
    COOPERATION = 2
    AUTONOMOUS = 3
    CONTROLLED_STOP = 4
    FAULT = 5
    FLOAT_ONLY = 6


@dataclass(frozen=True, slots=True)
class Sync:
    """CANopen SYNC with its counter (1..240, advancing by the periods elapsed)."""

    sync_counter: int = 1


@dataclass(frozen=True, slots=True)
class Nmt:
    """CiA 301 NMT node control (the firmware is the NMT master)."""

    command: int
    node_id: int


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """What the cycle commands a drive, in SI (``DrivePdoCommand`` is its RPDO1)."""

    control_word: int
    target_velocity_mps: float


@dataclass(frozen=True, slots=True)
class DrivePdoCommand:
    """A drive's RPDO1: control word 0x6040 and target velocity 0x60FF (counts/s)."""

    control_word: int
    target_velocity: int


@dataclass(frozen=True, slots=True)
class DrivePdoStatus:
    """A drive's TPDO1: status word 0x6041 and position actual value 0x6064 (counts)."""

    status_word: int
    position_actual: int


@dataclass(frozen=True, slots=True)
class DrivePdoVelocity:
    """A drive's TPDO2 (disabled in the plan): velocity actual value 0x606C (counts/s)."""

    velocity_actual: int


@dataclass(frozen=True, slots=True)
class Emcy:
    """CiA 301 emergency object: error code, error register 0x1001, vendor bytes."""

    error_code: int
    error_register: int
    vendor_data: int


@dataclass(frozen=True, slots=True)
class Sdo:
    """An SDO request or response in its expedited layout (segments: bytes 1..7 data)."""

    command: int
    index: int
    subindex: int
    data: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """CiA 301 heartbeat (and boot-up, state 0): the producer's NMT state (bit 7 is
    node guarding's toggle, 0 in a heartbeat)."""

    nmt_state: int
    toggle: int = 0


@dataclass(frozen=True, slots=True)
class CableAngle:
    theta1_enc_rad: float
    theta2_enc_rad: float
    theta1_hall_rad: float
    theta2_hall_rad: float


@dataclass(frozen=True, slots=True)
class WinchSensor:
    cable_enc_m: float
    cable_hall_m: float


@dataclass(frozen=True, slots=True)
class LoadCell:
    tension_N: float
    overrange: int


@dataclass(frozen=True, slots=True)
class Accelerometer:
    accel_x_mps2: float
    accel_y_mps2: float
    accel_z_mps2: float


@dataclass(frozen=True, slots=True)
class DriveStatus:
    """A drive's feedback as the cycle uses it, in SI: its TPDO1's status word and
    position, and the velocity the firmware differences from consecutive positions."""

    status_word: int
    position_m: float
    velocity_mps: float


@dataclass(frozen=True, slots=True)
class Pendant:
    deadman: int
    mode_request: int
    float_request: int
    fault_reset: int
    stop_request: int
    target_x_m: float
    target_y_m: float
    target_length_m: float = 0.0  # 0: no vertical target


@dataclass(frozen=True, slots=True)
class FirmwareStatus:
    mode: int
    float_active: int
    unloaded: int
    lift_inhibited: int
    deadman_active: int
    fault_bits: int
    mass_est_kg: float
    cable_length_m: float


@dataclass(frozen=True, slots=True)
class LoopStats:
    jitter_max_us: int
    compute_max_us: int
    latency_max_us: int
    overruns: int
    missed_cycles: int


AXES = ("X", "Y", "Z")
#: the CANopen nodes that send a heartbeat, by their DBC node name
HEARTBEAT_NODES = ("FIRMWARE", "DRIVE_X", "DRIVE_Y", "DRIVE_Z", "ANGLE_SENSOR", "WINCH_SENSOR", "LOAD_CELL",
                   "ACCELEROMETER", "PENDANT")

#: The dataclass of every frame of the DBC, by frame name.
FRAME_TYPES: dict[str, type] = {
    "SYNC": Sync,
    "NMT": Nmt,
    **{f"DRIVE_{a}_CMD": DrivePdoCommand for a in AXES},
    **{f"DRIVE_{a}_STATUS": DrivePdoStatus for a in AXES},
    **{f"DRIVE_{a}_TPDO2": DrivePdoVelocity for a in AXES},
    **{f"DRIVE_{a}_EMCY": Emcy for a in AXES},
    **{f"DRIVE_{a}_SDO_{d}": Sdo for a in AXES for d in ("RX", "TX")},
    "CABLE_ANGLE": CableAngle,
    "WINCH_SENSOR": WinchSensor,
    "LOAD_CELL": LoadCell,
    "ACCELEROMETER": Accelerometer,
    "PENDANT": Pendant,
    "FW_STATUS": FirmwareStatus,
    "FW_LOOP_STATS": LoopStats,
    **{f"HB_{n}": Heartbeat for n in HEARTBEAT_NODES},
}

DRIVE_COMMANDS = tuple(f"DRIVE_{a}_CMD" for a in AXES)
DRIVE_STATUSES = tuple(f"DRIVE_{a}_STATUS" for a in AXES)


def field_names(frame_type: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(frame_type))
