#!/usr/bin/env python3
"""Write config/maps/corridor.yaml (+ .pgm), the map of the corridor_crossing scenario.

12 m x 4 m at 0.05 m with outer walls; a corridor 6 m long (x = 3..9 m) whose walls leave
1.4 m free (y = 1.3..2.7 m); open halls at both ends. A robot of 0.18 m radius and a person
of 0.22 m radius can just pass each other in it.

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=MAPS_DIR, help=f"folder (default {MAPS_DIR})")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "corridor.yaml"
    save_map(build_corridor(), path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
