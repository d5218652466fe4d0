"""The CANopen network plan (issue 16): node IDs, COB-IDs, the drives' PDOs as CiA 402
objects, heartbeat and timing constants, and the drives' unit scaling.

Every identifier follows the CiA 301 predefined connection set (function code + node
ID), so a standard drive needs no COB-ID changed, only its PDO mapping and timing; our
own sensor nodes get node IDs whose TPDO1 (0x180 + node) is the identifier their frame
keeps in ``dbc/crane.dbc`` (see README, "The CANopen network plan").
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .dbc import load_database


def canopen_dbc_path() -> Path:
    """The CANopen plan's DBC (``dbc/crane.dbc``)."""
    return Path(str(resources.files("dbc").joinpath("crane.dbc")))


def _sync_frame():
    return load_database(str(canopen_dbc_path())).get_message_by_name("SYNC")


# --- the CiA 301 predefined connection set: function codes -------------------------------
NMT_COB_ID = 0
#: SYNC's identifier and period are the DBC's, as everywhere in the product
SYNC_COB_ID = _sync_frame().frame_id
SYNC_PERIOD_MS = _sync_frame().cycle_time
EMCY_BASE = 0x80  # EMCY is 0x80 + node (the function code SYNC shares, with node 0)
TPDO1_BASE, RPDO1_BASE = 0x180, 0x200
TPDO2_BASE, RPDO2_BASE = 0x280, 0x300
SDO_TX_BASE, SDO_RX_BASE = 0x580, 0x600  # server to client, client to server
HEARTBEAT_BASE = 0x700

# --- node IDs --------------------------------------------------------------------------
DRIVE_NODES: dict[str, int] = {"X": 1, "Y": 2, "Z": 3}
#: the NMT command specifier of "start remote node" (CiA 301)
NMT_START = 0x01
SENSOR_NODES: dict[str, int] = {
    "CABLE_ANGLE": 0x10,     # TPDO1 0x190
    "WINCH_SENSOR": 0x11,    # TPDO1 0x191
    "LOAD_CELL": 0x12,       # TPDO1 0x192
    "ACCELEROMETER": 0x13,   # TPDO1 0x193
    "PENDANT": 0x20,         # TPDO1 0x1A0
}
#: the firmware: NMT master, SYNC producer, heartbeat producer; FW_STATUS is its TPDO1
#: (0x1F0), FW_LOOP_STATS its TPDO2 (0x2F0), its heartbeat 0x770
FIRMWARE_NODE = 0x70


def emcy_id(node: int) -> int:
    return EMCY_BASE + node


def tpdo1_id(node: int) -> int:
    return TPDO1_BASE + node


def tpdo2_id(node: int) -> int:
    return TPDO2_BASE + node


def rpdo1_id(node: int) -> int:
    return RPDO1_BASE + node


def heartbeat_id(node: int) -> int:
    return HEARTBEAT_BASE + node


def sdo_ids(node: int) -> tuple[int, int]:
    """(client to server, server to client) of a node's SDO server."""
    return SDO_RX_BASE + node, SDO_TX_BASE + node


def node_of_heartbeat(can_id: int) -> int | None:
    return can_id - HEARTBEAT_BASE if HEARTBEAT_BASE < can_id <= HEARTBEAT_BASE + 0x7F else None


# --- CiA 402 objects the drives' PDOs carry --------------------------------------------
CONTROL_WORD = 0x6040       # u16
STATUS_WORD = 0x6041        # u16
MODES_OF_OPERATION = 0x6060  # i8
MODES_DISPLAY = 0x6061      # i8
QUICK_STOP_OPTION = 0x605A  # i16
ABORT_CONNECTION_OPTION = 0x6007  # i16
POSITION_ACTUAL = 0x6064    # i32, counts
VELOCITY_ACTUAL = 0x606C    # i32, counts/s
TARGET_VELOCITY = 0x60FF    # i32, counts/s
PROFILE_ACCELERATION = 0x6083  # u32, counts/s^2
PROFILE_DECELERATION = 0x6084  # u32, counts/s^2
QUICK_STOP_DECELERATION = 0x6085  # u32, counts/s^2
POSITION_ENCODER_RESOLUTION = 0x608F  # sub 1 increments, sub 2 motor revolutions

MODE_PROFILE_VELOCITY = 3
MODE_CYCLIC_SYNC_VELOCITY = 9

#: a PDO mapping entry: (index, subindex, bits)
MapEntry = tuple[int, int, int]

RPDO1_MAP: tuple[MapEntry, ...] = ((CONTROL_WORD, 0, 16), (TARGET_VELOCITY, 0, 32))
TPDO1_MAP: tuple[MapEntry, ...] = ((STATUS_WORD, 0, 16), (POSITION_ACTUAL, 0, 32))
TPDO2_MAP: tuple[MapEntry, ...] = ((VELOCITY_ACTUAL, 0, 32),)
#: transmission type 1: synchronous, every SYNC (a TPDO answers it, an RPDO takes effect at the next)
TRANSMISSION_SYNC = 1
#: TPDO2 is left disabled: it would take the bus to 77 % (budget 65 %); the firmware
#: differentiates the position, as today's drives already report a differenced velocity
TPDO2_ENABLED = False

# --- timing ----------------------------------------------------------------------------
#: every node but the firmware produces its heartbeat at this period...
NODE_HEARTBEAT_MS = 100
#: ...the drives faster, since their loss stops an axis
DRIVE_HEARTBEAT_MS = 50
#: the firmware's own heartbeat, which the drives consume
FIRMWARE_HEARTBEAT_MS = 10
#: a drive's consumer time of the firmware's heartbeat (three periods; then 0x6007)
DRIVE_CONSUMER_MS = 30
#: the firmware's consumer time of a drive's heartbeat (2.5 periods)
FIRMWARE_CONSUMER_MS = 125

#: 0x6007 abort connection option codes (CiA 402)
ABORT_NO_ACTION, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3
#: the drives' reaction to the firmware's heartbeat lost: a quick stop (a fault would
#: also drop the brake's ramp on some drives; a quick stop always decelerates)
DRIVE_ABORT_OPTION = ABORT_QUICK_STOP
#: 0x605A: 2 = decelerate on the quick stop ramp, then switch on disabled (as today's drives)
DRIVE_QUICK_STOP_OPTION = 2

# --- units -----------------------------------------------------------------------------
#: counts per metre of axis travel: a site value (the drive's encoder and gearing); the
#: drives of today report 10 um counts
DEFAULT_COUNTS_PER_M = 100_000


@dataclass(frozen=True, slots=True)
class Scaling:
    """Metres and metres per second to a drive's counts and counts per second."""

    counts_per_m: float = DEFAULT_COUNTS_PER_M

    def to_counts(self, metres: float) -> int:
        return round(metres * self.counts_per_m)

    def to_metres(self, counts: int) -> float:
        return counts / self.counts_per_m


def drive_eds_path() -> Path:
    """The generic CiA 402 drive EDS shipped with the product."""
    return Path(str(resources.files("dbc").joinpath("cia402_drive.eds")))

