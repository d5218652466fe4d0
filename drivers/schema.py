"""Typed, validated configuration files: the schema helpers every program shares.

A configuration is a tree of frozen dataclasses whose fields are declared with
``num``, ``choice``, ``flag`` and ``text`` (default, allowed values, a short doc)
or are themselves such a dataclass (a TOML sub-table). ``build`` makes an
instance from a mapping and reports every bad field at once, one line each:
the field, the value given and what is allowed. Unknown keys are errors, so a
typo never silently leaves a default in force. The firmware's configuration
and the simulator's scenarios are both written this way.
"""
from __future__ import annotations

import dataclasses
import math
import reprlib
import tomllib
from dataclasses import MISSING, field, fields
from pathlib import Path
from typing import Any

from .cli import positive_number  # noqa: F401 (it lived here: the command line's types are in drivers.cli)


class ConfigError(ValueError):
    """A file or mapping that must not be used; ``problems`` lists one line per field."""

    def __init__(self, problems: list[str], source: str = "configuration"):
        self.problems = problems
        self.source = source
        super().__init__(f"{source}: " + "; ".join(problems))

    def __reduce__(self):  # (raised in a worker process: its problems, not its message's letters)
        return type(self), (self.problems, self.source)


def num(default: float, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
        hi_open: bool = False, doc: str = ""):
    """A number in [lo, hi] (either end open if asked); an int field takes integers only."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open,
                                             "hi_open": hi_open, "doc": doc})


def choice(default: str, options: tuple[str, ...], doc: str = ""):
    return field(default=default, metadata={"options": options, "doc": doc})


def flag(default: bool, doc: str = ""):
    return field(default=default, metadata={"doc": doc})


def text(default: str, doc: str = ""):
    return field(default=default, metadata={"text": True, "doc": doc})


def table(cls, doc: str = ""):
    """A sub-table: a field whose value is another schema dataclass."""
    return field(default_factory=cls, metadata={"table": cls, "doc": doc})


def _table_of(f) -> type | None:
    """The dataclass a field holds, if it is a table (declared with ``table``, or a
    plain ``field(default_factory=SomeDataclass)``)."""
    cls = f.metadata.get("table") or (f.default_factory if f.default_factory is not MISSING else None)
    return cls if cls is not None and dataclasses.is_dataclass(cls) else None


def _allowed(meta) -> str:
    left = "(" if meta["lo_open"] else "["
    right = ")" if meta["hi_open"] else "]"
    return f"{left}{meta['lo']:g}, {meta['hi']:g}{right}"


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxlong = _REPR.maxother = 60
_REPR.maxlevel = 3


def shown(value: Any) -> str:
    """A value as a message shows it: repr, cut short (a table nested thousands deep,
    a string of megabytes or an integer of hundreds of digits stay one short line)."""
    return _REPR.repr(value)


def check_value(name: str, f, value: Any) -> tuple[Any, str | None]:
    """(the value as the field's type, None) or (None, the problem in one line)."""
    meta = f.metadata
    if meta.get("text"):
        if not isinstance(value, str):
            return None, f"{name} = {shown(value)}: must be a string"
        return value, None
    if "options" in meta:
        if not isinstance(value, str) or value not in meta["options"]:
            return None, f"{name} = {shown(value)}: must be one of {', '.join(meta['options'])}"
        return value, None
    if f.type in ("bool", bool):
        if not isinstance(value, bool):
            return None, f"{name} = {shown(value)}: must be true or false"
        return value, None
    is_int = f.type in ("int", int)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (is_int and not isinstance(value, int)):
        return None, f"{name} = {shown(value)}: must be {'an integer' if is_int else 'a number'}"
    lo, hi = meta["lo"], meta["hi"]
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        finite = False
    if not finite or value < lo or value > hi or (meta["lo_open"] and value == lo) \
            or (meta["hi_open"] and value == hi):
        return None, f"{name} = {shown(value)}: must be in {_allowed(meta)}"
    return (int(value) if is_int else float(value)), None


def build(cls, given: dict[str, Any], prefix: str, problems: list[str]):
    """An instance of the dataclass ``cls`` from ``given``, every field checked.

    Sub-tables are built the same way under ``prefix.name``. Problems (unknown
    keys, wrong types, values out of range) are appended to ``problems``, one
    line each; the result is None when there was any.
    """
    known = {f.name: f for f in fields(cls)}
    kwargs = {}
    bad = False
    for key, value in given.items():
        f = known.get(key)
        if f is None:
            problems.append(f"{prefix}.{key}: unknown key (known: {', '.join(known)})")
            bad = True
            continue
        sub = _table_of(f)
        if sub is not None:
            if not isinstance(value, dict):
                problems.append(f"{prefix}.{key} = {shown(value)}: must be a table [{prefix}.{key}]")
                bad = True
                continue
            built = build(sub, value, f"{prefix}.{key}", problems)
            bad |= built is None
            kwargs[key] = built
            continue
        checked, problem = check_value(f"{prefix}.{key}", f, value)
        if problem:
            problems.append(problem)
            bad = True
        else:
            kwargs[key] = checked
    missing = [n for n, f in known.items() if n not in kwargs and f.default is MISSING
               and f.default_factory is MISSING]
    for name in missing:
        problems.append(f"{prefix}.{name}: missing (no default)")
    return None if bad or missing else cls(**kwargs)


def build_sections(root, data: dict[str, Any], problems: list[str]) -> dict[str, Any]:
    """Each ``[section]`` of ``data`` built into the dataclass of ``root``'s field of that name."""
    sections = {f.name: f for f in fields(root)}
    built: dict[str, Any] = {}
    for key, value in data.items():
        if key not in sections:
            problems.append(f"[{key}]: unknown section (known: {', '.join(sections)})")
        elif not isinstance(value, dict):
            problems.append(f"{key} = {shown(value)}: must be a table [{key}]")
    for name, sf in sections.items():
        given = data.get(name, {})
        if isinstance(given, dict):
            built[name] = build(_table_of(sf), given, name, problems)
    return built


def as_dict(obj) -> dict[str, Any]:
    """A schema dataclass as nested plain dictionaries (sub-tables as dictionaries)."""
    return {f.name: as_dict(getattr(obj, f.name)) if _table_of(f) else getattr(obj, f.name)
            for f in fields(obj)}


#: a configuration or a scenario is a few kilobytes: anything this big is not one
MAX_TOML_BYTES = 1_000_000


def _read_bytes(path: Path) -> bytes:
    """The file's bytes: a regular file of at most MAX_TOML_BYTES (a FIFO or a device
    would block or never end); raises ConfigError."""
    try:
        if not path.is_file():
            raise ConfigError(["cannot read: no such file" if not path.exists() else
                               "cannot read: not a regular file"], str(path))
        with open(path, "rb") as fh:
            data = fh.read(MAX_TOML_BYTES + 1)
    except OSError as exc:
        raise ConfigError([f"cannot read: {exc.strerror or exc}"], str(path)) from None
    if len(data) > MAX_TOML_BYTES:
        raise ConfigError([f"not a configuration: larger than {MAX_TOML_BYTES} bytes"], str(path))
    return data


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a mapping; anything wrong with it is a one-line ConfigError."""
    path = Path(path)
    data = _read_bytes(path)
    try:
        return tomllib.loads(data.decode("utf-8-sig"))  # a byte-order mark (Windows editors) is no error
    except UnicodeDecodeError:
        what = "UTF-16 text" if data[:2] in (b"\xff\xfe", b"\xfe\xff") else "binary or another encoding"
        raise ConfigError([f"not valid TOML: not UTF-8 text ({what})"], str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"not valid TOML: {exc}"], str(path)) from None
    except RecursionError:
        raise ConfigError(["not valid TOML: nested too deeply"], str(path)) from None
    except ValueError as exc:  # a number tomllib cannot convert (an integer of thousands of digits)
        raise ConfigError([f"not valid TOML: {str(exc).split(';')[0]}"], str(path)) from None


def _toml_value(f, value) -> tuple[str, str]:
    """(what is allowed, the value as TOML) of one field."""
    meta = f.metadata
    if "options" in meta:
        return "one of " + ", ".join(meta["options"]), f'"{value}"'
    if isinstance(value, bool):
        return "true or false", "true" if value else "false"
    if meta.get("text"):
        return "a string", f'"{value}"'
    return _allowed(meta), f"{value}" if isinstance(value, int) else f"{value!r}"


def toml_lines(obj, name: str) -> list[str]:
    """The table ``[name]`` of a schema dataclass instance as commented TOML, its
    sub-tables after it as ``[name.sub]``."""
    lines = [f"[{name}]"]
    subs = []
    for f in fields(obj):
        value = getattr(obj, f.name)
        if _table_of(f):
            subs.append((f, value))
            continue
        allowed, text_value = _toml_value(f, value)
        doc = f.metadata.get("doc", "")
        lines.append(f"# {doc + '; ' if doc else ''}allowed {allowed}")
        lines.append(f"{f.name} = {text_value}")
    lines.append("")
    for f, value in subs:
        doc = f.metadata.get("doc", "")
        lines.extend([f"# {doc}"] if doc else [])
        lines.extend(toml_lines(value, f"{name}.{f.name}"))
    return lines
