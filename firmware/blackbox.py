"""The black box's side files: beside a recording, the configuration it was made
with, so a replay can tell whether it runs the trace as the firmware did."""
from __future__ import annotations

import json
import time
from pathlib import Path

from . import config as cfgmod


def meta_path(trace: str | Path) -> Path:
    """``NAME.meta.json`` beside a trace (the black box's rotated files share one)."""
    p = Path(trace)
    base = p.name.split(".")[0].split("_20")[0]
    return p.with_name(f"{base}.meta.json")


def write_meta(trace: str | Path, config: cfgmod.Config) -> None:
    meta = {"config_fingerprint": cfgmod.fingerprint(config), "config": cfgmod.as_dict(config),
            "dbc": "crane.dbc", "written": time.strftime("%Y-%m-%dT%H:%M:%S")}
    meta_path(trace).write_text(json.dumps(meta, indent=1, default=str))


def recorded_config(trace: str | Path) -> tuple[dict | None, str | None]:
    """(the configuration a trace was recorded with, upgraded to this layout; its
    fingerprint), or (None, None) when there is no meta beside it. A meta that is
    there but is not a black box's (not JSON, not an object, fields of the wrong
    types) raises ConfigError: a replay must not quietly take it as absent."""
    path = meta_path(trace)
    if not path.exists():
        return None, None
    meta = _read_meta(path)
    try:
        recorded = cfgmod.upgrade(meta["config"])
    except RecursionError:
        raise cfgmod.ConfigError(["not a black-box meta file: config nested too deeply"], str(path)) from None
    try:
        return recorded, cfgmod.fingerprint(cfgmod.from_dict(recorded))
    except (cfgmod.ConfigError, TypeError, RecursionError):
        # a layout this one rejects (another cycle rate): the fingerprint it was recorded with
        return recorded, meta.get("config_fingerprint", "invalid")


def _read_meta(path: Path) -> dict:
    """A black box's meta file, its fields' types checked; raises ConfigError."""
    if not path.is_file():  # a directory, or a FIFO that would block the replay
        raise cfgmod.ConfigError(["not a regular file"], str(path))
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))  # as written: UTF-8 (RFC 8259 too)
    except OSError as exc:
        raise cfgmod.ConfigError([f"cannot read: {exc.strerror or exc}"], str(path)) from None
    except RecursionError:
        raise cfgmod.ConfigError(["not a black-box meta file: nested too deeply"], str(path)) from None
    except UnicodeDecodeError:
        raise cfgmod.ConfigError(["not a black-box meta file: not UTF-8 text"], str(path)) from None
    except ValueError as exc:  # not JSON
        raise cfgmod.ConfigError([f"not a black-box meta file: not JSON ({str(exc)[:80]})"], str(path)) from None
    problems = _meta_problems(meta)
    if problems:
        raise cfgmod.ConfigError(["not a black-box meta file: " + "; ".join(problems)], str(path))
    return meta


def _meta_problems(meta) -> list[str]:
    if not isinstance(meta, dict):
        return [f"a JSON {type(meta).__name__}, not an object"]
    problems = []
    config = meta.get("config")
    if not isinstance(config, dict) or not all(isinstance(v, dict) for v in config.values()):
        problems.append("config must be an object of sections (objects)")
    for key in ("config_fingerprint", "dbc", "written"):
        if key in meta and not isinstance(meta[key], str):
            problems.append(f"{key} must be a string")
    return problems
