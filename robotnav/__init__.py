"""robotnav: improved A* + improved DWA navigation for a small mecanum robot."""

__version__ = "0.1.0"
