"""Reading a vehicle profile (``schemas.vehicle.VehicleProfile``) from a file, with errors that name the field,
and the values each process derives from it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pydantic import ValidationError

from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.limits import DriveLimits

BUILT_IN: dict[str, VehicleProfile] = {PAPER_TRUCK.name: PAPER_TRUCK}
"""Profiles known by name; anything else is a path to a JSON file."""


class ProfileError(ValueError):
    """A profile that cannot be used; the message says which file and field, and what is wrong."""


def load_profile(source: str | Path | None) -> VehicleProfile:
    """The profile named ``source`` (a built-in name or a JSON file); ``None``: the paper's truck."""
    if source is None:
        return PAPER_TRUCK
    if str(source) in BUILT_IN:
        return BUILT_IN[str(source)]
    path = Path(source)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        known = ", ".join(BUILT_IN)
        raise ProfileError(f"{path}: no such profile file (built-in profiles: {known})") from None
    except OSError as error:
        raise ProfileError(f"{path}: {error.strerror or error}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ProfileError(f"{path}: not JSON: {error}") from None
    return parse_profile(data, str(path))


def parse_profile(data: object, where: str = "profile") -> VehicleProfile:
    try:
        return VehicleProfile.model_validate(data)
    except ValidationError as error:
        problems = "; ".join(
            f"{'.'.join(str(part) for part in item['loc']) or '(top level)'}: {item['msg']}" for item in error.errors()
        )
        raise ProfileError(f"{where}: {problems}") from None


def drive_limits(profile: VehicleProfile) -> DriveLimits:
    """The clamp every command passes (controller and plc)."""
    return DriveLimits(v_max=profile.drive.v_max, delta_max=profile.steering.delta_max)


def add_profile_argument(parser: argparse.ArgumentParser) -> None:
    """``--profile NAME|FILE``, the same on every process that needs to know the truck."""
    parser.add_argument(
        "--profile",
        default=PAPER_TRUCK.name,
        metavar="NAME|FILE",
        help=f"vehicle profile: a built-in name ({', '.join(BUILT_IN)}) or a JSON file (default {PAPER_TRUCK.name})",
    )
