"""Seeing what the robot does: MCAP recording, the black box, the Foxglove live view, replay.

Application layer (it wraps the runtime's stack and drivers; nothing below imports it):
:mod:`~robotnav.telemetry.taps` (what passes through the drivers and the stack),
:mod:`~robotnav.telemetry.channels` (schemas and encoding), :mod:`~robotnav.telemetry.recorder`
(the control thread's side), :mod:`~robotnav.telemetry.writer` (the writer process),
:mod:`~robotnav.telemetry.sinks` (MCAP files, live view, black box),
:mod:`~robotnav.telemetry.session` (wiring and CLI options),
:mod:`~robotnav.telemetry.replay`, :mod:`~robotnav.telemetry.trace` (an MCAP as a RunTrace).
"""
