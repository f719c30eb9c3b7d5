"""``robotnav resume``: clear a latched e-stop (a request to ``robotnav serve``)."""

from __future__ import annotations

from robotnav.commands._client import simple

add_parser, run = simple("resume", "clear a latched e-stop")
