"""Subcommands of the ``robotnav`` command, one module each."""
