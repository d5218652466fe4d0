"""Encode and decode frames by DBC name, with E2E protection.

All bit layouts come from the DBC through cantools (``strict=True``). The one
byte written here by hand is the CRC, which the DBC test pins to byte 0
(bits 0-7, Intel), so writing it after encoding is exactly what encoding the
``crc`` signal would give, without encoding the frame twice.
"""
from __future__ import annotations

from dataclasses import dataclass

import can
from cantools.database.can import Database, Message

from . import dbc as dbcmod
from .e2e import COUNTER_MODULO, frame_crc
from .frames import FRAME_TYPES, field_names


class FrameError(ValueError):
    """A received frame that must not be used; ``kind`` says why."""

    KINDS = ("length", "crc", "decode", "range")

    def __init__(self, kind: str, name: str, detail: str):
        super().__init__(f"{name}: {kind} error: {detail}")
        self.kind = kind
        self.name = name


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """Everything the codec needs about one frame, worked out once at load."""

    name: str
    frame_id: int
    length: int
    message: Message
    frame_type: type
    fields: tuple[str, ...]
    protected: bool
    #: (signal, min, max) for signals whose DBC range is narrower than their bits
    checked_ranges: tuple[tuple[str, float, float], ...]
    schedule: dbcmod.Schedule


def _raw_limits(signal) -> tuple[float, float]:
    if signal.is_signed:
        lo, hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        lo, hi = 0, (1 << signal.length) - 1
    a, b = lo * signal.scale + signal.offset, hi * signal.scale + signal.offset
    return min(a, b), max(a, b)


def _spec(database: Database, message: Message) -> FrameSpec:
    frame_type = FRAME_TYPES[message.name]
    checked = []
    for signal in message.signals:
        if signal.name in (dbcmod.CRC_SIGNAL, dbcmod.COUNTER_SIGNAL):
            continue
        raw_lo, raw_hi = _raw_limits(signal)
        lo = raw_lo if signal.minimum is None else signal.minimum
        hi = raw_hi if signal.maximum is None else signal.maximum
        if lo > raw_lo or hi < raw_hi:
            half_lsb = abs(signal.scale) / 2
            checked.append((signal.name, lo - half_lsb, hi + half_lsb))
    return FrameSpec(
        name=message.name,
        frame_id=message.frame_id,
        length=message.length,
        message=message,
        frame_type=frame_type,
        fields=field_names(frame_type),
        protected=dbcmod.safety_relevant(database, message),
        checked_ranges=tuple(checked),
        schedule=dbcmod.schedule(database, message),
    )


class Codec:
    """Frame specs by name and by identifier, encode and checked decode."""

    def __init__(self, database: Database | None = None):
        self.database = database or dbcmod.load_database()
        self.specs: dict[str, FrameSpec] = {
            m.name: _spec(self.database, m) for m in self.database.messages}
        self.by_id: dict[int, FrameSpec] = {s.frame_id: s for s in self.specs.values()}

    def encode(self, name: str, frame, counter: int = 0) -> bytes:
        """Data bytes of ``frame``; E2E frames get ``counter`` and their CRC."""
        spec = self.specs[name]
        values = {f: getattr(frame, f) for f in spec.fields}
        if not spec.protected:
            return spec.message.encode(values, scaling=True, strict=True)
        values[dbcmod.CRC_SIGNAL] = 0
        values[dbcmod.COUNTER_SIGNAL] = counter
        data = bytearray(spec.message.encode(values, scaling=True, strict=True))
        data[0] = frame_crc(spec.frame_id, data)
        return bytes(data)

    def decode(self, spec: FrameSpec, data: bytes | bytearray) -> tuple[object, int | None]:
        """(frame, counter) of a frame's data; raises FrameError when it must not be used."""
        if len(data) != spec.length:
            raise FrameError("length", spec.name, f"{len(data)} bytes, DBC says {spec.length}")
        if spec.protected and data[0] != frame_crc(spec.frame_id, data):
            raise FrameError("crc", spec.name, f"CRC 0x{data[0]:02X} does not match")
        try:
            values = spec.message.decode(bytes(data), decode_choices=False, scaling=True,
                                         allow_truncated=False, allow_excess=False)
        except Exception as exc:  # cantools raises several types; none may escape
            raise FrameError("decode", spec.name, str(exc)) from None
        for signal, lo, hi in spec.checked_ranges:
            value = values[signal]
            if not lo <= value <= hi:
                raise FrameError("range", spec.name, f"{signal}={value} outside [{lo}, {hi}]")
        frame = spec.frame_type(*[values[f] for f in spec.fields])
        return frame, values.get(dbcmod.COUNTER_SIGNAL)


class Packer:
    """Builds frames ready to send; owns one alive counter per frame name."""

    def __init__(self, codec: Codec):
        self.codec = codec
        self._counters: dict[str, int] = {}

    def pack(self, name: str, frame) -> can.Message:
        counter = self._counters.get(name, 0)
        data = self.codec.encode(name, frame, counter)
        self._counters[name] = (counter + 1) % COUNTER_MODULO
        spec = self.codec.specs[name]
        return can.Message(arbitration_id=spec.frame_id, data=data, is_extended_id=False,
                           is_fd=False, check=False)
