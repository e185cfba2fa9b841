"""``forkfleet bench fleet``: the most trucks at 10 Hz; see ``tools.bench.latency`` (which registers its flags)."""

from __future__ import annotations

import argparse

from tools.bench.latency import run_fleet as run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The fleet flags (``--fleet-sizes``, ``--fleet-seconds``) are registered by the latency benchmark."""


__all__ = ["add_arguments", "run"]
