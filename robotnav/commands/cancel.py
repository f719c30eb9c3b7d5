"""``robotnav cancel``: cancel the current goal or mission: the robot stops and waits (a request to ``robotnav serve``)."""

from __future__ import annotations

from robotnav.commands._client import simple

add_parser, run = simple("cancel", "cancel the current goal or mission: the robot stops and waits")
