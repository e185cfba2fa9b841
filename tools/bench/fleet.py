"""``forkfleet bench fleet``: see ``tools.bench.latency``."""

from __future__ import annotations

from tools.bench.latency import add_arguments as _latency_arguments
from tools.bench.latency import run_fleet as run


def add_arguments(parser: object) -> None:
    """The fleet flags are registered with the latency benchmark's."""
    del parser


__all__ = ["_latency_arguments", "add_arguments", "run"]
