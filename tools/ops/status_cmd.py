"""``forkfleet status``: see ``tools.ops.requests``."""

from __future__ import annotations

from tools.ops.requests import run_status as run
from tools.ops.requests import status_parser as build_parser

__all__ = ["build_parser", "run"]
