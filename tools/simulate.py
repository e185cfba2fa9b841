"""``forkfleet sim``: one offline closed-loop run of a named scenario.

Examples::

    forkfleet sim --scenario paper-experiment --json
    forkfleet sim --scenario paper-sim-constant --controller global --plot global.png
    forkfleet sim --scenario paper-sim-none --start=-3,2,45deg --goal=0,0,0 --duration 40 --out run.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import replace
from pathlib import Path

from schemas import ControllerKind
from services.controller.params import ControlParams, Options, gain_set
from sim.closed_loop import TRAJECTORY_COLUMNS, RunResult, Scenario, simulate
from sim.disturbances import (
    NAV200_NOISE,
    PAPER_CONSTANT_DISTURBANCE,
    PAPER_CONSTANT_NOISE,
    PAPER_RANDOM_DISTURBANCE,
    PAPER_RANDOM_NOISE,
    InputDisturbance,
    MeasurementNoise,
)
from sim.scenarios import SCENARIOS, scenario
from tools.args import non_negative_float, parse_pose, parse_tolerance, positive_float

NOISE_PRESETS: dict[str, tuple[MeasurementNoise, InputDisturbance]] = {
    "none": (MeasurementNoise(), InputDisturbance()),
    "random": (PAPER_RANDOM_NOISE, PAPER_RANDOM_DISTURBANCE),
    "constant": (PAPER_CONSTANT_NOISE, PAPER_CONSTANT_DISTURBANCE),
    "nav200": (NAV200_NOISE, InputDisturbance("uniform", 0.01, 0.01)),
}


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """The scenario flags shared by ``sim`` and ``montecarlo``; each overrides the named scenario."""
    parser.add_argument("--scenario", required=True, choices=sorted(SCENARIOS), help="named scenario")
    parser.add_argument(
        "--controller",
        choices=[kind.value for kind in ControllerKind],
        help="hybrid law (28), global (18), or robust (beyond the paper: arrives from any start pose)",
    )
    parser.add_argument("--gains", help="gain set: paper-sim or paper-experiment")
    parser.add_argument(
        "--steering-form",
        choices=("derived", "printed"),
        help="global steering: derived (13) or as printed in (18)",
    )
    parser.add_argument("--start", type=parse_pose, metavar="X,Y,THETA", help="start pose (m, m, rad or deg)")
    parser.add_argument("--goal", type=parse_pose, metavar="X,Y,THETA", help="goal pose")
    parser.add_argument("--duration", type=positive_float, metavar="S", help="simulated time, s")
    parser.add_argument(
        "--tolerance", type=parse_tolerance, metavar="M,RAD", help="at the goal within this on ground truth"
    )
    parser.add_argument("--noise", choices=sorted(NOISE_PRESETS), help="noise and disturbance preset")
    parser.add_argument("--ideal-actuators", action="store_true", help="no motor model")
    parser.add_argument("--hysteresis", type=non_negative_float, help="Ω_l hysteresis (option beyond the paper)")
    parser.add_argument("--settle", action="store_true", help="hold zero speed once settled (beyond the paper)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The named scenario with the command-line overrides applied (``ValueError`` on a bad combination)."""
    s = scenario(args.scenario)
    params = s.params
    if args.gains:
        params = replace(params, gains=gain_set(args.gains))
    if args.steering_form:
        params = replace(params, gains=replace(params.gains, steering_form=args.steering_form))
    if args.controller:
        params = replace(params, controller=args.controller)
    options = params.options
    if args.hysteresis is not None:
        options = replace(options, hysteresis=args.hysteresis)
    if args.settle:
        options = replace(options, settle=True)
    params = ControlParams(params.controller, params.gains, Options(**vars(options)))
    s = replace(s, params=params)
    if args.start:
        s = replace(s, start=args.start, starts=())
    if args.goal:
        s = replace(s, goal=args.goal)
    if args.duration:
        s = replace(s, duration=args.duration)
    if args.tolerance:
        s = replace(s, tolerance=args.tolerance)
    if args.noise:
        measurement, disturbance = NOISE_PRESETS[args.noise]
        s = replace(s, measurement=measurement, disturbance=disturbance)
    if args.ideal_actuators:
        s = replace(s, motors=None)
    return s


def write_csv(result: RunResult, path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(TRAJECTORY_COLUMNS)
        columns = [result.trajectory[name] for name in TRAJECTORY_COLUMNS]
        for row in zip(*columns, strict=True):
            writer.writerow(f"{value:.6g}" for value in row)


def format_summary(summary: dict[str, object]) -> str:
    err = summary["error"]
    final = summary["final"]
    assert isinstance(err, dict) and isinstance(final, dict)
    return (
        f"{summary['scenario']} ({summary['controller']}, seed {summary['seed']}): "
        f"final ({final['x']:.4f}, {final['y']:.4f}, {final['theta']:.4f}), "
        f"error {err['position']:.4f} m / {err['orientation']:.4f} rad, "
        f"converged {summary['converged']}, time to goal {summary['time_to_goal']}, "
        f"local {summary['local_fraction']:.2f}, switches {summary['switches']}, "
        f"steering variation (last 10 s) {summary['steering_variation_tail']:.4f} rad"
    )


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet sim", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_scenario_arguments(parser)
    parser.add_argument("--seed", type=int, default=0, help="noise seed")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, metavar="FILE.csv", help="write the trajectory as CSV")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="plot path, pose and inputs")
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        s = scenario_from_args(args)
    except ValueError as error:
        print(f"forkfleet sim: {error}", file=sys.stderr)
        return 2
    result = simulate(s, seed=args.seed)
    summary = result.summary()
    if args.out:
        write_csv(result, args.out)
    if args.plot:
        from tools.plots import plot_run

        plot_run([result], args.plot, title=s.name)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
