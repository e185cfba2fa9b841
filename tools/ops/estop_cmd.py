"""``forkfleet estop``: see ``tools.ops.requests``."""

from __future__ import annotations

from tools.ops.requests import estop_parser as build_parser
from tools.ops.requests import run_estop as run

__all__ = ["build_parser", "run"]
