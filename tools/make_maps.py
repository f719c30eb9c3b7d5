#!/usr/bin/env python3
"""Write the bundled maps to config/maps/ (map_server YAML + PGM): lab, paper_grid, maze.

Usage: .venv/bin/python tools/make_maps.py [--out DIR]
The maps are built by robotnav.maps.bundled; tests/test_maps_bundled.py checks that the committed
files equal what this script writes.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from robotnav.maps.bundled import BUILDERS, MAPS_DIR
from robotnav.maps.io import save_map


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=MAPS_DIR, help=f"folder (default {MAPS_DIR})")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, build in BUILDERS.items():
        grid = build()
        path = args.out / f"{name}.yaml"
        save_map(grid, path)
        ny, nx = grid.shape
        print(f"{path}: {nx} x {ny} cells at {grid.resolution:g} m, origin "
              f"({grid.origin.x:g}, {grid.origin.y:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
