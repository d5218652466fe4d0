"""Encode and decode frames by DBC name, with E2E protection.

All bit layouts come from the DBC, loaded by cantools (``strict=True``). When
it loads, every frame's layout is compiled into shifts and masks over one
integer (all our signals are Intel byte order, which the DBC test pins): the
fast path, with cantools' own value conversions and its strict range check.
``Codec(compiled=False)`` encodes and decodes through cantools instead: the
reference, which a test holds the compiled path to byte for byte. The one
byte written by hand is the CRC, in byte 0 (bits 0-7, Intel), so writing it
after encoding is exactly what encoding the ``crc`` signal would give.
"""
from __future__ import annotations

from dataclasses import dataclass

import can
from cantools.database import EncodeError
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
    #: the compiled layout of ``fields``: (name, start bit, mask, sign bit or 0, the kind
    #: of conversion, its scale and offset, cantools' conversion, lowest and highest
    #: value strict encoding accepts)
    layout: tuple = ()
    #: (shift, mask) of the alive counter, for protected frames
    counter_bits: tuple[int, int] = (0, 0)
    #: checked_ranges with each signal's index in ``fields``
    checked_index: tuple = ()


def _layout(message: Message, fields: tuple[str, ...]) -> tuple:
    out = []
    for name in fields:
        sig = message.get_signal_by_name(name)
        if sig.byte_order != "little_endian" or sig.is_multiplexer or sig.multiplexer_ids:
            raise ValueError(f"{message.name}.{name}: only plain Intel signals are compiled")
        slack = abs(sig.conversion.scale) * 1e-6  # as cantools' strict check
        lo = -float("inf") if sig.minimum is None else sig.minimum - slack
        hi = float("inf") if sig.maximum is None else sig.maximum + slack
        conv = sig.conversion
        # the conversions written out as cantools computes them (identity, linear), else its own call
        kind = {"IdentityConversion": _IDENTITY, "LinearConversion": _LINEAR}.get(type(conv).__name__, _OTHER)
        if getattr(conv, "is_float", False) or conv.choices:
            kind = _OTHER
        out.append((name, sig.start, (1 << sig.length) - 1, 1 << (sig.length - 1) if sig.is_signed else 0,
                    kind, getattr(conv, "scale", 1), getattr(conv, "offset", 0), conv, lo, hi))
    return tuple(out)


_IDENTITY, _LINEAR, _OTHER = 0, 1, 2


def _raw_limits(signal) -> tuple[float, float]:
    if signal.is_signed:
        lo, hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        lo, hi = 0, (1 << signal.length) - 1
    a, b = lo * signal.scale + signal.offset, hi * signal.scale + signal.offset
    return min(a, b), max(a, b)


def signal_range(signal) -> tuple[float, float]:
    """The values a signal can carry: its DBC range, within what its bits hold."""
    raw_lo, raw_hi = _raw_limits(signal)
    return (raw_lo if signal.minimum is None else max(signal.minimum, raw_lo),
            raw_hi if signal.maximum is None else min(signal.maximum, raw_hi))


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
        layout=_layout(message, field_names(frame_type)),
        checked_index=tuple((field_names(frame_type).index(n), n, lo, hi) for n, lo, hi in checked),
        counter_bits=((lambda c: (c.start, (1 << c.length) - 1))(message.get_signal_by_name(dbcmod.COUNTER_SIGNAL))
                      if dbcmod.safety_relevant(database, message) else (0, 0)),
    )


class Codec:
    """Frame specs by name and by identifier, encode and checked decode."""

    def __init__(self, database: Database | None = None, compiled: bool = True):
        self.database = database or dbcmod.load_database()
        self.compiled = compiled
        self.specs: dict[str, FrameSpec] = {
            m.name: _spec(self.database, m) for m in self.database.messages}
        self.by_id: dict[int, FrameSpec] = {s.frame_id: s for s in self.specs.values()}
        compiled_pairs = {name: _compile(spec) for name, spec in self.specs.items()}
        self._encoders = {name: pair[0] for name, pair in compiled_pairs.items()}
        self._decoders = {name: pair[1] for name, pair in compiled_pairs.items()}

    def encode(self, name: str, frame, counter: int = 0) -> bytes:
        """Data bytes of ``frame``; E2E frames get ``counter`` and their CRC. A value
        out of its DBC range raises cantools' EncodeError."""
        if self.compiled:
            return self._encoders[name](frame, counter)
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
        if self.compiled:
            return self._decoders[spec.name](data)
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



def _num(x) -> str:
    """A number as Python source that reads back as exactly the same number."""
    if isinstance(x, float):
        return f"float({str(x)!r})" if x != x or x in (float("inf"), float("-inf")) else repr(x)
    return repr(x)


def _compile(spec: FrameSpec) -> tuple:
    """(encode(frame, counter) -> bytes, decode(data) -> (frame, counter)) of one frame,
    written out as Python source from its layout: shifts, masks and cantools' own
    arithmetic for its conversions, every constant inlined."""
    env = {"EncodeError": EncodeError, "FrameError": FrameError, "frame_crc": frame_crc,
           "Frame": spec.frame_type, "name": spec.name}
    enc = ["def encode(frame, counter):", "    raw = 0"]
    dec = ["def decode(data):", "    raw = int.from_bytes(data, 'little')"]
    values = []
    for k, (field, start, mask, sign, kind, scale, offset, conversion, lo, hi) in enumerate(spec.layout):
        env[f"conv{k}"] = conversion
        enc.append(f"    v = frame.{field}")
        checks = [c for c, bound in ((f"v < {_num(lo)}", lo), (f"v > {_num(hi)}", hi)) if abs(bound) != float("inf")]
        enc.append(f"    if {' or '.join(checks) or 'v != v'}:")
        enc.append(f"        raise EncodeError(f'Expected signal \"{field}\" value within "
                   f"[{lo}, {hi}] in message \"{{name}}\", but got {{v}}.')")
        if kind == _LINEAR:
            enc.append(f"    r = round((v - {_num(offset)}) / {_num(scale)})")
        elif kind == _IDENTITY:
            enc.append("    r = round(v)")
        else:
            enc.append(f"    r = conv{k}.numeric_scaled_to_raw(v)")
        low, high = (-sign, mask - sign) if sign else (0, mask)
        enc.append(f"    if r < {low} or r > {high}:")
        enc.append(f"        raise EncodeError(f'\"{field}\" = {{v}}: raw {{r}} does not fit its bits in \"{{name}}\"')")
        enc.append(f"    raw |= (r & {mask}) << {start}")
        dec.append(f"    r = (raw >> {start}) & {mask}")
        if sign:
            dec.append(f"    if r & {sign}:")
            dec.append(f"        r -= {mask + 1}")
        if kind == _LINEAR:
            dec.append(f"    v{k} = r * {_num(scale)} + {_num(offset)}")
        elif kind == _IDENTITY:
            dec.append(f"    v{k} = r")
        else:
            dec.append(f"    v{k} = conv{k}.raw_to_scaled(r, False)")
        values.append(f"v{k}")
    for i, signal, lo, hi in spec.checked_index:
        dec.append(f"    if not {_num(lo)} <= v{i} <= {_num(hi)}:")
        dec.append(f"        raise FrameError('range', name, f'{signal}={{v{i}}} outside [{lo}, {hi}]')")
    frame = f"Frame({', '.join(values)})"
    if spec.protected:
        shift, mask = spec.counter_bits
        enc += [f"    if counter.__class__ is not int or not 0 <= counter <= {mask}:",
                f"        raise EncodeError(f'\"counter\" = {{counter!r}}: an alive counter 0..{mask} in \"{{name}}\"')",
                f"    raw |= counter << {shift}",
                f"    data = bytearray(raw.to_bytes({spec.length}, 'little'))",
                f"    data[0] = frame_crc({spec.frame_id}, data)", "    return bytes(data)"]
        dec.append(f"    return {frame}, (raw >> {shift}) & {mask}")
    else:
        enc.append(f"    return raw.to_bytes({spec.length}, 'little')")
        dec.append(f"    return {frame}, None")
    exec("\n".join(enc) + "\n\n" + "\n".join(dec), env)  # noqa: S102 - our own source, from the DBC
    return env["encode"], env["decode"]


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
