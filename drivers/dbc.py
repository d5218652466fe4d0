"""The network description: loads the DBC and answers questions about it."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

#: Names of the E2E signals every safety-relevant frame carries.
CRC_SIGNAL = "crc"
COUNTER_SIGNAL = "counter"


def default_dbc_path() -> Path:
    """The DBC shipped with the product (``dbc/crane.dbc``)."""
    return Path(str(resources.files("dbc").joinpath("crane.dbc")))


@cache
def load_database(path: str | None = None) -> Database:
    """Load a DBC strictly (overlapping or out-of-frame signals are errors)."""
    return cantools.database.load_file(str(path or default_dbc_path()), strict=True)


def attribute(database: Database, message: Message, name: str) -> int:
    """A message attribute, or the DBC's default for it."""
    if message.dbc is not None and name in message.dbc.attributes:
        return int(message.dbc.attributes[name].value)
    definition = database.dbc.attribute_definitions.get(name) if database.dbc else None
    if definition is None or definition.default_value is None:
        raise KeyError(f"{message.name}: DBC attribute {name} missing and has no default")
    return int(definition.default_value)


def safety_relevant(database: Database, message: Message) -> bool:
    """True when the frame must carry an alive counter and a CRC."""
    return bool(attribute(database, message, "SafetyRelevant"))


@dataclass(frozen=True, slots=True)
class Schedule:
    """When a frame goes: on every ``divider``-th SYNC, at cycle ``phase``."""

    divider: int
    phase: int

    def due(self, cycle: int) -> bool:
        return cycle % self.divider == self.phase


def sync_period_s(database: Database) -> float:
    """The period of the synchronous cycle: SYNC's cycle time. Every other cycle
    time in the DBC is a whole number of these."""
    return database.get_message_by_name("SYNC").cycle_time / 1000


def schedule(database: Database, message: Message) -> Schedule:
    cycle_ms = message.cycle_time or 0
    divider = max(1, round(cycle_ms / 1000 / sync_period_s(database)))
    return Schedule(divider, attribute(database, message, "SyncPhase") % divider)


#: The period of the synchronous cycle (500 Hz, as the paper's QNX controller ran):
#: the firmware's loop, the simulator's lockstep and every replay use this one.
PERIOD_S = sync_period_s(load_database())
