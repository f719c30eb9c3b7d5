"""Hardware in the loop (``robotnav sim SCENARIO --hil``): the simulated world drives the drivers'
byte-level emulators, and the robot's real backends run the whole mission on the real clock.

Application layer: it imports the drivers (their emulators and backends), the simulator and the
runtime; nothing below the application imports it.
"""
