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
    fingerprint), or (None, None) when there is no readable meta beside it."""
    try:
        meta = json.loads(meta_path(trace).read_text())
        recorded = cfgmod.upgrade(meta.get("config", {}))
        if not isinstance(recorded, dict):
            return None, None
    except (OSError, ValueError, AttributeError, TypeError, RecursionError):
        return None, None  # unreadable, not JSON, or not a configuration: as if absent
    try:
        return recorded, cfgmod.fingerprint(cfgmod.from_dict(recorded))
    except (cfgmod.ConfigError, TypeError, RecursionError):
        return recorded, str(meta.get("config_fingerprint", "invalid"))
