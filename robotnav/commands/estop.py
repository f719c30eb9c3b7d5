"""``robotnav estop``: latch an e-stop: motors stopped, goals refused until robotnav resume (a request to ``robotnav serve``)."""

from __future__ import annotations

from robotnav.commands._client import simple

add_parser, run = simple("estop", "latch an e-stop: motors stopped, goals refused until robotnav resume")
