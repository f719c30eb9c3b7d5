"""The fixed-rate control loop, wiring from config (one place), service integration."""
