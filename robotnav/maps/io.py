"""ROS map_server maps: a YAML file and a PGM image (binary P5 or ASCII P2).

The YAML holds ``image``, ``resolution``, ``origin`` [x, y, yaw], ``occupied_thresh``,
``free_thresh``, ``negate`` and optionally ``mode`` (trinary, the default, or scale). As in
map_server, a pixel's occupancy probability is ``(255 - v) / 255`` (or ``v / 255`` when negated);
above ``occupied_thresh`` is occupied, below ``free_thresh`` free, in between unknown.
The image's first row is the top of the map, so rows are flipped to put iy = 0 at the bottom.
"""

from __future__ import annotations

import math
import pathlib
import re

import numpy as np
import yaml

from robotnav.core.errors import MapError
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid

_HEADER = re.compile(rb"^(P[25])\s+(?:#[^\n]*\n\s*)*(\d+)\s+(?:#[^\n]*\n\s*)*(\d+)\s+(?:#[^\n]*\n\s*)*(\d+)\s")


def read_pgm(path: str | pathlib.Path) -> np.ndarray:
    """A PGM image as an array of shape (rows, cols), first row = top of the image."""
    p = pathlib.Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise MapError(str(p), f"cannot read image ({e.strerror or type(e).__name__})") from None
    # strip comments that precede the header fields
    m = _HEADER.match(raw)
    if not m:
        raise MapError(str(p), "not a PGM image (expected a P5 or P2 header)")
    kind, w, h, maxval = m.group(1), int(m.group(2)), int(m.group(3)), int(m.group(4))
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise MapError(str(p), f"bad PGM header: {w}x{h}, maxval {maxval}")
    body = raw[m.end():]
    if kind == b"P5":
        dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
        need = w * h * np.dtype(dtype).itemsize
        if len(body) < need:
            raise MapError(str(p), f"truncated PGM: {len(body)} of {need} pixel bytes")
        img = np.frombuffer(body[:need], dtype=dtype).reshape(h, w).astype(np.float64)
    else:
        try:
            vals = np.array(body.split(), dtype=np.int64)
        except ValueError:
            raise MapError(str(p), "ASCII PGM with a non-numeric pixel") from None
        if vals.size < w * h:
            raise MapError(str(p), f"truncated PGM: {vals.size} of {w * h} pixels")
        img = vals[: w * h].reshape(h, w).astype(np.float64)
    return img * (255.0 / maxval) if maxval != 255 else img


def write_pgm(path: str | pathlib.Path, img: np.ndarray) -> None:
    """Write a uint8 image (first row = top) as binary P5."""
    img = np.asarray(img, dtype=np.uint8)
    h, w = img.shape
    pathlib.Path(path).write_bytes(b"P5\n%d %d\n255\n" % (w, h) + img.tobytes())


def _num(meta, key, yaml_path, *, positive=False, lo=None, hi=None) -> float:
    v = meta.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MapError(yaml_path, f"{key}: expected a number, got {v!r}")
    if positive and v <= 0:
        raise MapError(yaml_path, f"{key}: expected a number > 0, got {v}")
    if lo is not None and not lo <= v <= hi:
        raise MapError(yaml_path, f"{key}: expected a number in [{lo}, {hi}], got {v}")
    return float(v)


def load_map(path: str | pathlib.Path, *, unknown_is_occupied: bool = True) -> OccupancyGrid:
    """Load a map_server YAML + PGM. Any problem is a one-line MapError naming the file."""
    yp = pathlib.Path(path)
    ys = str(path)
    try:
        meta = yaml.safe_load(yp.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MapError(ys, "no such map file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise MapError(ys, f"cannot read map file ({type(e).__name__})") from None
    except yaml.YAMLError:
        raise MapError(ys, "malformed YAML") from None
    if not isinstance(meta, dict):
        raise MapError(ys, "expected a YAML mapping with image, resolution and origin")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapError(ys, f"{key}: missing key")
    res = _num(meta, "resolution", ys, positive=True)
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) in (2, 3)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin)):
        raise MapError(ys, f"origin: expected [x, y, yaw], got {origin!r}")
    occ_t = _num({"occupied_thresh": 0.65, **meta}, "occupied_thresh", ys, lo=0.0, hi=1.0)
    free_t = _num({"free_thresh": 0.196, **meta}, "free_thresh", ys, lo=0.0, hi=1.0)
    if free_t > occ_t:
        raise MapError(ys, f"free_thresh: expected <= occupied_thresh ({occ_t}), got {free_t}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(ys, f"negate: expected 0 or 1, got {negate!r}")
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(ys, f"mode: expected trinary, scale or raw, got {mode!r}")
    image = meta["image"]
    if not isinstance(image, str) or not image:
        raise MapError(ys, f"image: expected a file name, got {image!r}")
    img_path = pathlib.Path(image) if pathlib.Path(image).is_absolute() else yp.parent / image
    img = read_pgm(img_path)
    if mode == "raw":
        p_occ = img / 100.0  # raw: values are occupancy percentages, 255 unknown
        unknown = img > 100
    else:
        p_occ = img / 255.0 if negate else (255.0 - img) / 255.0
        unknown = (p_occ <= occ_t) & (p_occ >= free_t)
    occupied = p_occ > occ_t
    if mode == "raw":
        occupied &= ~unknown
    grid_occ = np.flipud(occupied)
    grid_unk = np.flipud(unknown)
    yaw = float(origin[2]) if len(origin) == 3 else 0.0
    return OccupancyGrid(grid_occ, res, Pose2D(origin[0], origin[1], yaw), unknown=grid_unk,
                         unknown_is_occupied=unknown_is_occupied, name=yp.stem)


def save_map(grid: OccupancyGrid, yaml_path: str | pathlib.Path) -> None:
    """Write ``grid`` as map_server YAML + P5 PGM beside it (occupied 0, free 254, unknown 205)."""
    yp = pathlib.Path(yaml_path)
    img = np.full(grid.shape, 254, dtype=np.uint8)
    img[grid.unknown] = 205
    img[grid.occupied] = 0
    pgm = yp.with_suffix(".pgm")
    write_pgm(pgm, np.flipud(img))
    meta = {"image": pgm.name, "mode": "trinary", "resolution": float(grid.resolution),
            "origin": [float(grid.origin.x), float(grid.origin.y), float(grid.origin.yaw)],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    yp.write_text(yaml.safe_dump(meta, sort_keys=False))
