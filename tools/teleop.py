#!/usr/bin/env python3
"""Keyboard teleop: the same as ``robotnav teleop`` (see ``--help``)."""

import sys

from robotnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["teleop", *sys.argv[1:]]))
