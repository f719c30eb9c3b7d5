"""motors drivers: real backend, simulated backend, byte-level emulator."""
