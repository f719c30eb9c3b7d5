"""Driving the robot by hand: the key map, the deadman, the screen, the terminal, and the two ways
of running it (the stack in this process, or a running service over its socket)."""
