"""``forkfleet tune``: Ω_l thresholds ε_p and ε_θe from noise bounds, by the paper's inequalities.

Examples::

    forkfleet tune --noise-position 0.008 --noise-heading 0.1deg --noise-speed 0.01 --noise-steer 0.01 \\
        --gains paper-experiment
    forkfleet tune --noise-position 0.01 --noise-heading 0.01 --noise-speed 0.01 --noise-steer 0.01 \\
        --gains paper-sim --json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from services.controller.params import GAIN_SETS, NoiseBounds, gain_set, thresholds_from_noise
from tools.args import non_negative_float, parse_angle, positive_float


def _angle_bound(text: str) -> float:
    value = parse_angle(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet tune", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--noise-position",
        type=non_negative_float,
        required=True,
        metavar="M",
        help="bound of the position noise on each axis, m",
    )
    parser.add_argument(
        "--noise-heading",
        type=_angle_bound,
        required=True,
        metavar="RAD",
        help="bound of the heading noise, rad (or deg)",
    )
    parser.add_argument(
        "--noise-speed",
        type=non_negative_float,
        required=True,
        metavar="M/S",
        help="bound of the drive speed disturbance, m/s",
    )
    parser.add_argument(
        "--noise-steer",
        type=_angle_bound,
        required=True,
        metavar="RAD",
        help="bound of the steering disturbance, rad (or deg)",
    )
    parser.add_argument("--gains", required=True, choices=sorted(GAIN_SETS), help="gain set (k_v, k_φ)")
    parser.add_argument(
        "--bearing-distance",
        type=positive_float,
        default=1.0,
        metavar="M",
        help="distance at which the bearing error ε_φ is taken (default 1 m)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args: argparse.Namespace) -> int:
    gains = gain_set(args.gains)
    bounds = NoiseBounds(
        args.noise_position, args.noise_heading, args.noise_speed, args.noise_steer, args.bearing_distance
    )
    try:
        derived = thresholds_from_noise(bounds, gains)
    except ValueError as error:
        print(f"forkfleet tune: {error}", file=sys.stderr)
        return 2
    out = {
        "gains": args.gains,
        "noise": asdict(bounds),
        "derived": asdict(derived),
        "gain_set": {"eps_p": gains.eps_p, "eps_theta": gains.eps_theta},
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(
        f"noise bounds: position {bounds.position} m, heading {bounds.heading:.5g} rad, "
        f"speed {bounds.speed} m/s, steer {bounds.steer:.5g} rad"
    )
    print(f"  |ε_ρ| ≤ √2·{bounds.position} = {derived.eps_rho:.5g} m")
    print(f"  |ε_φ| ≤ asin(|ε_ρ| / {bounds.bearing_distance} m) = {derived.eps_phi:.5g} rad")
    print(f"  |ε_α| ≤ |ε_φ| + |ε_θ| = {derived.eps_alpha:.5g} rad")
    print(f"eps_p  ≥ |ε_ρ| + |ε_v|/k_v = {derived.eps_p:.5g} m   (gain set {args.gains}: {gains.eps_p})")
    print(
        f"eps_θe ≥ ((k_φ+1)|ε_α| + ε_p|ε_δ|)/k_φ = {derived.eps_theta:.5g} rad   "
        f"(gain set {args.gains}: {gains.eps_theta})"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
