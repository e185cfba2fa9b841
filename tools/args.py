"""Argument types shared by the CLI commands: poses, angles, and clear errors for bad values."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from services.common.numeric import wrap_angle


def parse_angle(text: str) -> float:
    """An angle in radians; a ``deg`` suffix means degrees (``90deg``)."""
    raw = text.strip().lower()
    try:
        if raw.endswith("deg"):
            value = math.radians(float(raw[:-3]))
        elif raw.endswith("rad"):
            value = float(raw[:-3])
        else:
            value = float(raw)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an angle (examples: 1.57, 90deg)") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"angle {text!r} is not finite")
    return value


def parse_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


def parse_tolerance(text: str) -> tuple[float, float]:
    """``M,RAD`` (``deg`` suffix allowed on RAD), both > 0."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"tolerance {text!r} must be M,RAD (example: 0.02,1deg)")
    position, heading = parse_float(parts[0]), parse_angle(parts[1])
    if position <= 0 or heading <= 0:
        raise argparse.ArgumentTypeError("tolerances must be > 0")
    return position, heading


def positive_float(text: str) -> float:
    value = parse_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def non_negative_float(text: str) -> float:
    value = parse_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def parse_pose(text: str) -> tuple[float, float, float]:
    """``X,Y,THETA`` in metres and radians (``deg`` suffix allowed on THETA); θ wrapped to (−π, π]."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"pose {text!r} must be X,Y,THETA (example: -5.47,2.19,-81deg)")
    x, y = parse_float(parts[0]), parse_float(parts[1])
    theta = parse_angle(parts[2])
    return x, y, float(wrap_angle(theta))


def report_missing_files(command: str, paths: list[Path]) -> bool:
    """Say which of ``paths`` do not exist (on stderr, as ``forkfleet COMMAND: no such file: …``); True if any."""
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        print(f"forkfleet {command}: no such file: {', '.join(missing)}", file=sys.stderr)
    return bool(missing)
