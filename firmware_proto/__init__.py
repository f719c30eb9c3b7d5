"""The protocol to the motor MCU: message catalogue (robotnav.dbc), serial framing, the host link,
the C99 codec for the firmware and the shared test vectors. See firmware_proto/README.md."""
