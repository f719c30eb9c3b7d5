#!/usr/bin/env python3
"""Calibrate the odometry: the same as `robotnav calibrate odometry` (see `--help`)."""

import sys

from robotnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["calibrate", "odometry", *sys.argv[1:]]))
