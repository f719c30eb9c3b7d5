#!/usr/bin/env python3
"""Calibrate the lidar: the same as `robotnav calibrate lidar` (see `--help`)."""

import sys

from robotnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["calibrate", "lidar", *sys.argv[1:]]))
