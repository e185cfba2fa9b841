"""``forkfleet cancel``: see ``tools.ops.requests``."""

from __future__ import annotations

from tools.ops.requests import cancel_parser as build_parser
from tools.ops.requests import run_cancel as run

__all__ = ["build_parser", "run"]
