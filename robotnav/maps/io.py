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

from robotnav.core.configschema import (
    FileRefused,
    open_limited,
    parse_yaml,
    read_limited,
    yaml_problem,
)
from robotnav.core.errors import MapError
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid

_HEADER = re.compile(rb"^(P[25])\s+(?:#[^\n]*\n\s*)*(\d+)\s+(?:#[^\n]*\n\s*)*(\d+)\s+(?:#[^\n]*\n\s*)*(\d+)\s")

# What a map may cost. 4 Mi cells (2048 x 2048: 102 m square at 5 cm): `robotnav plan` across
# such a map measured ~75 bytes a cell above the process's baseline (distance field, inflation,
# planner arrays): ~320 MB, within the 1 GB of a Raspberry Pi 3B+; the bundled maps have
# 32 000-48 000 cells.
MAX_MAP_CELLS = 1 << 22
MAX_MAP_YAML_BYTES = 64 << 10
# P5 at 16 bits is 2 bytes a pixel; P2 (ASCII) up to 6 ("65535 "); comments and spaces aside.
MAX_PGM_BYTES = 6 * MAX_MAP_CELLS + (64 << 10)
MAX_PGM_HEADER_BYTES = 4096  # magic, comments, width, height, maxval
MIN_RESOLUTION_M, MAX_RESOLUTION_M = 0.005, 1.0  # 5 mm .. 1 m cells
MAX_ORIGIN_M = 1e6


def _cost_text(cells: int) -> str:
    return f"{cells} cells, about {cells * 75 / 1e6:.0f} MB to plan on"


def read_pgm(path: str | pathlib.Path) -> np.ndarray:
    """A PGM image as an array of shape (rows, cols), first row = top of the image.

    Refused before any pixel is read: anything but a regular file of at most ``MAX_PGM_BYTES``,
    a header beyond ``MAX_PGM_HEADER_BYTES``, more than ``MAX_MAP_CELLS`` pixels, and a header
    that promises more pixels than the file can hold. Pixels above maxval are refused too.
    """
    p = pathlib.Path(path)
    try:
        with open_limited(p, MAX_PGM_BYTES, "image file") as (f, size):
            return _read_pgm(f, size, str(p))
    except FileRefused as e:
        raise MapError(str(p), f"image: {e}") from None
    except (OSError, ValueError) as e:
        raise MapError(str(p), f"cannot read image ({getattr(e, 'strerror', None) or type(e).__name__})") from None


def _read_pgm(f, size: int, src: str) -> np.ndarray:
    head = f.read(MAX_PGM_HEADER_BYTES)
    m = _HEADER.match(head)
    if not m:
        raise MapError(src, "not a PGM image (expected a P5 or P2 header: magic, width, height, "
                            f"maxval within the first {MAX_PGM_HEADER_BYTES} bytes)")
    kind = m.group(1)
    if max(len(m.group(i)) for i in (2, 3, 4)) > 9:
        raise MapError(src, "bad PGM header: a field of more than 9 digits")
    w, h, maxval = int(m.group(2)), int(m.group(3)), int(m.group(4))
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise MapError(src, f"bad PGM header: {w}x{h}, maxval {maxval}")
    if w * h > MAX_MAP_CELLS:
        raise MapError(src, f"image of {w}x{h} = {_cost_text(w * h)}: at most {MAX_MAP_CELLS} "
                            "cells (2048 x 2048) are allowed")
    body_bytes = size - m.end()
    if kind == b"P5":
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        need = w * h * dtype.itemsize
        if body_bytes < need:
            raise MapError(src, f"truncated PGM: {body_bytes} of {need} pixel bytes")
        body = head[m.end():] + f.read(max(0, need - (len(head) - m.end())))
        if len(body) < need:
            raise MapError(src, f"truncated PGM: {len(body)} of {need} pixel bytes")
        img = np.frombuffer(body[:need], dtype=dtype).reshape(h, w)
    else:
        if body_bytes < 2 * w * h - 1:  # each pixel is at least one digit and a separator
            raise MapError(src, f"truncated PGM: {body_bytes} bytes cannot hold {w * h} ASCII pixels")
        img = _ascii_pixels(head[m.end():] + f.read(), w * h, src).reshape(h, w)
    top = int(img.max())
    if top > maxval:
        raise MapError(src, f"pixel value {top} above the header's maxval {maxval}")
    out: np.ndarray = img.astype(np.float64)
    return out * (255.0 / maxval) if maxval != 255 else out


_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\n\r\v\f")] = True


def _ascii_pixels(body: bytes, n: int, src: str) -> np.ndarray:
    """The first ``n`` whole numbers of a P2 body, vectorised over 1 MiB chunks cut at whitespace
    (a list of 4 Mi tokens would hold ~150 MB of Python objects and take a minute to convert)."""
    out = np.empty(n, dtype=np.int64)
    got, pos, chunk = 0, 0, 1 << 20
    while got < n and pos < len(body):
        end = min(len(body), pos + chunk)
        stop = min(len(body), end + 6)  # a pixel has at most 5 digits: the cut is near
        while end < stop and not _WHITESPACE[body[end]]:
            end += 1
        if end == stop and stop < len(body):
            raise MapError(src, "ASCII PGM with a pixel of more than 5 digits")
        values = _whole_numbers(np.frombuffer(body, dtype=np.uint8, count=end - pos, offset=pos), src)
        pos = end
        take = values[: n - got]
        out[got:got + len(take)] = take
        got += len(take)
    if got < n:
        raise MapError(src, f"truncated PGM: {got} of {n} pixels")
    return out


def _whole_numbers(a: np.ndarray, src: str) -> np.ndarray:
    """The whitespace-separated whole numbers (at most 5 digits each) of the bytes ``a``."""
    digit = (a >= 48) & (a <= 57)
    if not np.all(digit | _WHITESPACE[a]):
        raise MapError(src, "ASCII PGM with a pixel that is not a whole number 0..65535")
    edges = np.diff(digit.astype(np.int8), prepend=np.int8(0), append=np.int8(0))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if len(starts) == 0:
        return np.zeros(0, dtype=np.int64)
    length = ends - starts
    if int(length.max()) > 5:
        raise MapError(src, "ASCII PGM with a pixel of more than 5 digits")
    values = np.zeros(len(starts), dtype=np.int64)
    for k in range(int(length.max())):
        more = k < length
        values[more] = values[more] * 10 + (a[starts[more] + k] - 48)
    return values


def write_pgm(path: str | pathlib.Path, img: np.ndarray) -> None:
    """Write a uint8 image (first row = top) as binary P5."""
    img = np.asarray(img, dtype=np.uint8)
    h, w = img.shape
    pathlib.Path(path).write_bytes(b"P5\n%d %d\n255\n" % (w, h) + img.tobytes())


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:60] + "..."


def _num(meta, key, yaml_path, *, positive=False, lo=None, hi=None) -> float:
    v = meta.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MapError(yaml_path, f"{key}: expected a number, got {_short(v)}")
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
        meta = parse_yaml(read_limited(yp, MAX_MAP_YAML_BYTES, "map file").decode("utf-8"))
    except FileRefused as e:
        raise MapError(ys, str(e)) from None
    except FileNotFoundError:
        raise MapError(ys, "no such map file") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise MapError(ys, f"cannot read map file ({type(e).__name__})") from None
    except yaml.YAMLError as e:
        raise MapError(ys, f"malformed YAML: {yaml_problem(e)}") from None
    if not isinstance(meta, dict):
        raise MapError(ys, "expected a YAML mapping with image, resolution and origin")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapError(ys, f"{key}: missing key")
    res = _num(meta, "resolution", ys, lo=MIN_RESOLUTION_M, hi=MAX_RESOLUTION_M)
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) in (2, 3)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    and abs(v) <= MAX_ORIGIN_M for v in origin)):
        raise MapError(ys, f"origin: expected [x, y, yaw], numbers within ±{MAX_ORIGIN_M:g}, "
                           f"got {_short(origin)}")
    occ_t = _num({"occupied_thresh": 0.65, **meta}, "occupied_thresh", ys, lo=0.0, hi=1.0)
    free_t = _num({"free_thresh": 0.196, **meta}, "free_thresh", ys, lo=0.0, hi=1.0)
    if free_t > occ_t:
        raise MapError(ys, f"free_thresh: expected <= occupied_thresh ({occ_t}), got {free_t}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(ys, f"negate: expected 0 or 1, got {_short(negate)}")
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(ys, f"mode: expected trinary, scale or raw, got {_short(mode)}")
    image = meta["image"]
    if not isinstance(image, str) or not image:
        raise MapError(ys, f"image: expected a file name, got {_short(image)}")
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
