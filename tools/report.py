"""``forkfleet report``: per goal of a recording — final error, time to goal, overshoot, mode switches,
steering activity at rest, faults — as Markdown and JSON, with PNG plots; for a run on a site, its traffic too
(collisions, field stops, traffic control's events, time waiting for grants, the layout with every path).

Examples::

    forkfleet report recordings/*.mcap --out report
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from services.common.numeric import wrap_angle
from tools.analysis import GoalRun, Recording, load
from tools.args import report_missing_files
from tools.report_figure import plot_goal
from tools.report_traffic import plot_traffic, traffic_markdown, traffic_summary

REST_WINDOW = 10.0
"""Seconds after success over which steering activity at rest is summed."""


def goal_metrics(rec: Recording, run: GoalRun) -> dict[str, Any]:
    end = run.end if run.end is not None else math.inf
    truth = rec.vehicle(run.vehicle, "truth") or rec.vehicle(run.vehicle, "pose")
    state = rec.vehicle(run.vehicle, "state")
    cmd = rec.vehicle(run.vehicle, "cmd")
    out: dict[str, Any] = {
        "vehicle": run.vehicle,
        "goal_id": run.goal_id,
        "goal": list(run.goal),
        "tolerance": list(run.tolerance),
        "state": run.state,
        "reason": run.reason,
        "time_to_goal": None if run.end is None else run.end - run.start,
        "reported_error": {"position": run.error_position, "heading": run.error_heading},
    }
    gx, gy, gt = run.goal
    if truth is not None and len(truth.t):
        mask = truth.window(run.start, end)
        if mask.any():
            x, y = truth.values["x"][mask], truth.values["y"][mask]
            at_end = min(end, float(truth.t[-1]))
            out["final_error"] = {
                "position": math.hypot(truth.at("x", at_end) - gx, truth.at("y", at_end) - gy),
                "heading": float(wrap_angle(truth.at("theta", at_end) - gt)),
                "source": "truth" if rec.vehicle(run.vehicle, "truth") is truth else "pose",
            }
            along = (x - gx) * math.cos(gt) + (y - gy) * math.sin(gt)
            approach = np.sign(-along[0]) if along[0] != 0 else 1.0
            out["overshoot"] = float(max(0.0, float(np.max(along * approach))))
    if state is not None and len(state.t):
        mask = state.window(run.start, end)
        modes = [m for m, keep in zip(state.text["mode"], mask, strict=True) if keep]
        out["mode_switches"] = sum(1 for a, b in itertools.pairwise(modes) if a != b and {a, b} <= {"global", "local"})
    if cmd is not None and run.end is not None and run.state == "succeeded":
        rest = cmd.window(run.end, run.end + REST_WINDOW)
        delta = cmd.values["delta"][rest]
        out["steering_activity_at_rest"] = float(np.abs(np.diff(delta)).sum()) if len(delta) > 1 else 0.0
        out["speed_at_rest_max"] = float(np.abs(cmd.values["v"][rest]).max()) if rest.any() else 0.0
    faults = [(t, f) for t, f in rec.faults.get(run.vehicle, []) if run.start <= t <= end]
    out["faults"] = sorted({f for _, f in faults})
    return out


def markdown(rows: list[dict[str, Any]], rec: Recording) -> str:
    lines = [
        "# Goal report",
        "",
        rec.report.describe(),
        *(f"- {line}" for line in rec.report.merge_lines),
        "",
        "| vehicle | goal | state | tolerance (m, °) | final error (m, °; measured on) | time to goal (s) | "
        "overshoot (m) | switches | steering at rest (rad) | faults |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        err = r.get("final_error")
        error = "—" if err is None else f"{err['position']:.3f}, {math.degrees(err['heading']):+.2f} ({err['source']})"
        ttg = "—" if r["time_to_goal"] is None else f"{r['time_to_goal']:.1f}"
        rest = r.get("steering_activity_at_rest")
        tolerance = f"{r['tolerance'][0]:g}, {math.degrees(r['tolerance'][1]):.2f}"
        lines.append(
            f"| {r['vehicle']} | {r['goal_id']} | {r['state']} {r['reason']} | {tolerance} | {error} | {ttg} | "
            f"{r.get('overshoot', 0.0):.3f} | {r.get('mode_switches', '—')} | "
            f"{'—' if rest is None else f'{rest:.3f}'} | {', '.join(r['faults']) or '—'} |"
        )
    return "\n".join(lines) + "\n"


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap")
    parser.add_argument("--out", type=Path, default=Path("report"), help="output folder (default report)")
    return parser


def run(args: argparse.Namespace) -> int:
    if report_missing_files("report", args.files):
        return 2
    rec = load(args.files)
    for line in rec.report.damage_lines():
        print(f"forkfleet report: damaged: {line}", file=sys.stderr)
    if not rec.goals:
        print(f"forkfleet report: no goals in the recording ({rec.report.describe()})", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for run_ in rec.goals:
        row = goal_metrics(rec, run_)
        name = f"{run_.vehicle}-{run_.goal_id}.png".replace("/", "_")
        plot_goal(rec, run_, args.out / name)
        row["plot"] = name
        rows.append(row)
    traffic = traffic_summary(rec)
    summary = {"goals": rows, "recording": rec.report.describe(), "merged": rec.report.merge_lines, "traffic": traffic}
    text = markdown(rows, rec)
    if traffic is not None:
        plot_traffic(rec, args.out / "traffic.png")
        text += traffic_markdown(traffic) + "\n![the layout and the trucks' paths](traffic.png)\n"
    (args.out / "report.json").write_text(json.dumps(summary, indent=2))
    (args.out / "report.md").write_text(text)
    print(text)
    print(f"written: {args.out / 'report.md'}, {args.out / 'report.json'} and {len(rows)} plot(s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
