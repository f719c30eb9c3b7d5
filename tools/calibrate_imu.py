#!/usr/bin/env python3
"""Calibrate the imu: the same as `robotnav calibrate imu` (see `--help`)."""

import sys

from robotnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["calibrate", "imu", *sys.argv[1:]]))
