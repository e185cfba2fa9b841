"""``forkfleet mission``: see ``tools.ops.requests``."""

from __future__ import annotations

from tools.ops.requests import mission_parser as build_parser
from tools.ops.requests import run_mission as run

__all__ = ["build_parser", "run"]
