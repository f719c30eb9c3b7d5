"""Writing what a calibration found: the YAML file a config loads (one section per tool, the
others kept) and the JSON of the estimates. Both written atomically (a temporary file renamed)."""

from __future__ import annotations

import datetime
import json
import math
import os
import pathlib
import socket
import tempfile
from typing import Any

import yaml

from robotnav.calibration.schema import load_calibration_file
from robotnav.core.configschema import read_yaml
from robotnav.core.errors import ConfigError

HEADER = ("# robotnav calibration: written by `robotnav calibrate`; load it from a robot config with\n"
          "#   calibration: {file: THIS_FILE}\n"
          "# *_std: one standard deviation; null: not observable by that tool\n")


def read_existing(path: str | os.PathLike) -> dict | None:
    """The calibration file at ``path`` as plain data (validated), or None if there is none yet."""
    p = pathlib.Path(path)
    if not p.exists():
        if not p.parent.exists():
            raise ConfigError(str(path), "", f"a file in an existing directory ({p.parent} does not exist)")
        return None
    load_calibration_file(p)  # one-line ConfigError if it is not a calibration file
    data = read_yaml(p)
    return dict(data) if isinstance(data, dict) else {}


def measured(args, cfg, map_path, *, simulated: bool) -> dict:
    return {"tool": args.what,
            "at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "host": socket.gethostname(), "config": str(cfg.source),
            "map": None if map_path is None else str(map_path),
            "initial_pose": [float(v) for v in (args.initial_pose or (0.0, 0.0, 0.0))],
            "radius_m": float(args.radius_m),
            "notes": "simulated robot (sim.truth)" if simulated else None}


def plain(v: Any) -> Any:
    """Numbers rounded to 7 significant digits, NaN/None as None, arrays as lists."""
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "tolist"):
        return plain(v.tolist())
    if isinstance(v, float):
        return None if not math.isfinite(v) else float(f"{v:.7g}")
    return v


def _atomic_write(path: str | os.PathLike, text: str) -> None:
    p = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=str(p.parent or "."))
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        os.unlink(tmp)
        raise


def write_yaml(path: str | os.PathLike, previous: dict | None, section: str, content: dict) -> None:
    data = dict(previous or {})
    data[section] = plain(content)
    text = HEADER + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    _atomic_write(path, text)
    load_calibration_file(pathlib.Path(path))  # what we wrote must load (a programming error otherwise)


def write_json(path: str | os.PathLike, content: dict) -> None:
    _atomic_write(path, json.dumps(plain(content), indent=2) + "\n")
