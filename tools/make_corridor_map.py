#!/usr/bin/env python3
"""Write config/maps/corridor.yaml and corridor_1m.yaml (+ .pgm), the maps of the
corridor_crossing and corridor_oncoming scenarios.

Both are 12 m x 4 m at 0.05 m with outer walls and a corridor 6 m long (x = 3..9 m) between open
halls at both ends. ``corridor``: the walls leave 1.4 m free (y = 1.3..2.7 m); a robot of 0.18 m
radius and a person of 0.22 m radius can just pass each other in it. ``corridor_1m``: 1.0 m free
(y = 1.5..2.5 m); a robot of 0.18 m radius and a person of 0.2 m radius who keeps to one wall
pass with 0.1 m between them only if the robot keeps to the other wall too.

Usage: .venv/bin/python tools/make_corridor_map.py [--out DIR]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from robotnav.maps.generate import Canvas
from robotnav.maps.grid import OccupancyGrid
from robotnav.maps.io import save_map

MAPS_DIR = pathlib.Path(__file__).resolve().parents[1] / "config" / "maps"


def build_corridor() -> OccupancyGrid:
    c = Canvas(12.0, 4.0, 0.05).border(0.1)
    c.rect(3.0, 0.0, 9.0, 1.3)   # south side of the corridor, solid to the outer wall
    c.rect(3.0, 2.7, 9.0, 4.0)   # north side
    return c.grid(name="corridor")


def build_corridor_1m() -> OccupancyGrid:
    c = Canvas(12.0, 4.0, 0.05).border(0.1)
    c.rect(3.0, 0.0, 9.0, 1.5)   # south side of the corridor, solid to the outer wall
    c.rect(3.0, 2.5, 9.0, 4.0)   # north side
    return c.grid(name="corridor_1m")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=MAPS_DIR, help=f"folder (default {MAPS_DIR})")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, build in (("corridor", build_corridor), ("corridor_1m", build_corridor_1m)):
        path = args.out / f"{name}.yaml"
        save_map(build(), path)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
