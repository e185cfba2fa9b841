"""``forkfleet what-if``: re-simulate each goal of a recording in closed loop with a changed controller.

Examples::

    forkfleet what-if run.mcap --vehicle forklift-2 --mode robust --save whatif.rrd
    forkfleet what-if run.mcap --vehicle forklift-1 --gains gains.json --save whatif.rrd

For each goal: the truck starts from the recorded start pose; its measurements carry the recorded residuals
(pose − truth, when the log has truth) and its wheel the recorded input-disturbance estimate (the truth's speed
and yaw rate against the PLC's measured speed and steering); the controller is the one you name. Open-loop replay
feeds old inputs to new code; this closes the loop. Recorded and re-simulated runs go side by side into Rerun,
with a table of the differences.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from schemas import ControllerKind
from schemas.keys import check_vehicle
from services.common.numeric import wrap_angle
from services.controller.config import ControllerConfig
from services.controller.params import ControlParams
from sim.closed_loop import RunResult, simulate_with_noise
from sim.disturbances import NoiseDraw
from sim.scenarios import scenario as named_scenario
from tools.analysis import GoalRun, Recording, Series, load
from tools.args import report_missing_files

PERIOD = 0.1
SUCCESS_DWELL = 1.0
RESIM_MARGIN = 30.0
"""Seconds a re-simulated goal may run beyond the recorded one."""
MAX_RESIM = 3600.0
"""Seconds of a goal re-simulated at most (a goal recorded as longer is skipped with a line)."""
SMOOTHING = 10
"""Control steps averaged in the input-disturbance estimate."""


def residuals(rec: Recording, run: GoalRun, steps: int) -> NoiseDraw:
    """Per control step: measurement residuals and input-disturbance estimates from the recording."""
    pose, truth = rec.vehicle(run.vehicle, "pose"), rec.vehicle(run.vehicle, "truth")
    feedback = rec.vehicle(run.vehicle, "feedback")
    measurement = np.zeros((steps, 3))
    inputs = np.zeros((steps, 3))
    if pose is None or truth is None:
        return NoiseDraw(measurement, inputs)
    times = run.start + PERIOD * np.arange(steps)
    last = min(pose.t[-1], truth.t[-1])
    lag = measurement_lag(pose, truth, run.start, min(last, run.end or last))
    for k, t in enumerate(times):
        if t > last:
            measurement[k] = measurement[k - 1] if k else 0.0
            continue
        tp = float(pose.t[max(0, int(np.searchsorted(pose.t, t, side="right")) - 1)])
        for i, name in enumerate(("x", "y", "theta")):
            diff = pose.at(name, tp) - _interp(truth, name, tp - lag)
            measurement[k, i] = float(wrap_angle(diff)) if name == "theta" else diff
    if feedback is not None:
        inputs[:, :2] = _disturbance(truth, feedback, times, rec.wheelbase)
    return NoiseDraw(measurement, inputs)


def measurement_lag(pose: Series, truth: Series, start: float, end: float) -> float:
    """How old a pose is against the truth (the sensor's scan age and the poll), 0–0.3 s, by least squares.

    The residual that carries over to a re-simulated run is the sensor's noise, not the recorded motion times
    this age: a re-simulated truck moves differently, so the motion part would be a bias it never had.
    """
    mask = pose.window(start, end)
    if mask.sum() < 10:
        return 0.0
    t = pose.t[mask]
    x, y = pose.values["x"][mask], pose.values["y"][mask]
    best, best_error = 0.0, float("inf")
    for lag in np.arange(0.0, 0.301, 0.01):
        error = float(
            np.mean(
                (x - np.interp(t - lag, truth.t, truth.values["x"])) ** 2
                + (y - np.interp(t - lag, truth.t, truth.values["y"])) ** 2
            )
        )
        if error < best_error:
            best, best_error = float(lag), error
    return best


def _interp(series: Series, name: str, t: float) -> float:
    values = series.values[name]
    if name == "theta":
        return float(np.arctan2(np.interp(t, series.t, np.sin(values)), np.interp(t, series.t, np.cos(values))))
    return float(np.interp(t, series.t, values))


def _disturbance(truth: Series, feedback: Series, times: np.ndarray, wheelbase: float) -> np.ndarray:
    """ε_v, ε_δ from the truth's motion against the measured wheel: speed along the path and yaw rate."""
    out = np.zeros((len(times), 2))
    for k, t in enumerate(times[:-1]):
        t2 = t + PERIOD
        if t2 > truth.t[-1] or t < truth.t[0]:
            continue
        dx = _interp(truth, "x", t2) - _interp(truth, "x", t)
        dy = _interp(truth, "y", t2) - _interp(truth, "y", t)
        heading = _interp(truth, "theta", t)
        dtheta = float(wrap_angle(_interp(truth, "theta", t2) - heading))
        v_wheel, delta_wheel = feedback.at("v", t), feedback.at("delta", t)
        if abs(v_wheel) < 0.05:
            continue
        forward = (dx * math.cos(heading) + dy * math.sin(heading)) / PERIOD
        v_true = forward / max(0.05, math.cos(delta_wheel))
        sin_delta = max(-1.0, min(1.0, -dtheta / PERIOD * wheelbase / v_true)) if abs(v_true) > 0.05 else 0.0
        out[k] = (v_true - v_wheel, float(np.clip(math.asin(sin_delta) - delta_wheel, -0.05, 0.05)))
    # Differentiating 10 Hz poses is noisy: keep the slow part (1 s moving average) and drop what is below the
    # resolution of the estimate, so re-simulation gets the recorded bias, not the differentiation noise.
    kernel = np.ones(SMOOTHING) / SMOOTHING
    for column, floor in ((0, 0.01), (1, 0.005)):
        smooth = np.convolve(out[:, column], kernel, mode="same")
        out[:, column] = np.where(np.abs(smooth) < floor, 0.0, np.clip(smooth, -0.05, 0.05))
    return out


def success_time(result: RunResult, tolerance: tuple[float, float], goal: tuple[float, float, float]) -> float | None:
    """When the measured pose has been within tolerance for the success dwell (as the controller declares it)."""
    tr = result.trajectory
    inside = (np.hypot(tr["x_meas"] - goal[0], tr["y_meas"] - goal[1]) <= tolerance[0]) & (
        np.abs(wrap_angle(tr["theta_meas"] - goal[2])) <= tolerance[1]
    )
    need = round(SUCCESS_DWELL / PERIOD)
    run = 0
    for k, ok in enumerate(inside):
        run = run + 1 if ok else 0
        if run > need:
            return float(tr["t"][k])
    return None


def compare(rec: Recording, run: GoalRun, result: RunResult) -> dict[str, Any]:
    truth = rec.vehicle(run.vehicle, "truth") or rec.vehicle(run.vehicle, "pose")
    cmd = rec.vehicle(run.vehicle, "cmd")
    end = run.end or (truth.t[-1] if truth is not None else run.start)
    recorded: dict[str, Any] = {"state": run.state, "time_to_goal": None if run.end is None else run.end - run.start}
    if truth is not None:
        recorded["final_error"] = math.hypot(truth.at("x", end) - run.goal[0], truth.at("y", end) - run.goal[1])
        recorded["final_heading"] = float(wrap_angle(truth.at("theta", end) - run.goal[2]))
    if cmd is not None:
        delta = cmd.values["delta"][cmd.window(run.start, end)]
        recorded["steering_activity"] = float(np.abs(np.diff(delta)).sum()) if len(delta) > 1 else 0.0
    tr = result.trajectory
    ttg = success_time(result, run.tolerance, run.goal)
    horizon = len(tr["t"]) if ttg is None else round(ttg / PERIOD) + 1
    k_end = min(horizon, len(tr["t"])) - 1
    resim = {
        "state": "succeeded" if ttg is not None else "not reached",
        "time_to_goal": ttg,
        "final_error": float(math.hypot(tr["x"][k_end] - run.goal[0], tr["y"][k_end] - run.goal[1])),
        "final_heading": float(wrap_angle(tr["theta"][k_end] - run.goal[2])),
        "steering_activity": float(np.abs(np.diff(tr["delta_cmd"][: k_end + 1])).sum()),
    }
    return {"vehicle": run.vehicle, "goal_id": run.goal_id, "recorded": recorded, "resimulated": resim}


def to_rerun(rec: Recording, items: list[tuple[GoalRun, RunResult, dict[str, Any]]], path: Path, table: str) -> None:
    import rerun as rr

    recording = rr.RecordingStream("forkfleet-what-if")
    recording.save(path)
    for run, result, _ in items:
        base = f"/whatif/{run.vehicle}/{run.goal_id}"
        truth = rec.vehicle(run.vehicle, "truth") or rec.vehicle(run.vehicle, "pose")
        end = run.end or math.inf
        if truth is not None:
            mask = truth.window(run.start, end)
            xy = np.stack([truth.values["x"][mask], truth.values["y"][mask]], axis=1)
            rr.log(
                f"{base}/recorded/path",
                rr.LineStrips2D([xy], colors=[[60, 140, 255]]),
                static=True,
                recording=recording,
            )
            times = truth.t[mask] - run.start
            rr.send_columns(
                f"{base}/recorded/pose",
                indexes=[rr.TimeColumn("t", duration=times)],
                columns=rr.Points2D.columns(positions=xy),
                recording=recording,
            )
        tr = result.trajectory
        xy_sim = np.stack([tr["x"], tr["y"]], axis=1)
        rr.log(
            f"{base}/resimulated/path",
            rr.LineStrips2D([xy_sim], colors=[[255, 150, 40]]),
            static=True,
            recording=recording,
        )
        rr.send_columns(
            f"{base}/resimulated/pose",
            indexes=[rr.TimeColumn("t", duration=tr["t"])],
            columns=rr.Points2D.columns(positions=xy_sim),
            recording=recording,
        )
        rr.send_columns(
            f"{base}/resimulated/delta",
            indexes=[rr.TimeColumn("t", duration=tr["t"])],
            columns=rr.Scalars.columns(scalars=tr["delta_cmd"]),
            recording=recording,
        )
        cmd = rec.vehicle(run.vehicle, "cmd")
        if cmd is not None:
            mask = cmd.window(run.start, end)
            rr.send_columns(
                f"{base}/recorded/delta",
                indexes=[rr.TimeColumn("t", duration=cmd.t[mask] - run.start)],
                columns=rr.Scalars.columns(scalars=cmd.values["delta"][mask]),
                recording=recording,
            )
        rr.log(
            f"{base}/goal",
            rr.Points2D([run.goal[:2]], radii=[run.tolerance[0]], colors=[[255, 80, 80]]),
            static=True,
            recording=recording,
        )
    rr.log("/whatif/differences", rr.TextDocument(table, media_type="text/markdown"), static=True, recording=recording)
    recording.flush()
    recording.disconnect()


def table(rows: list[dict[str, Any]]) -> str:
    def fmt(value: Any, digits: int = 3) -> str:
        return "—" if value is None else (f"{value:.{digits}f}" if isinstance(value, float) else str(value))

    lines = [
        "| vehicle | goal | run | state | final error (m) | heading (rad) | time to goal (s) | "
        "steering activity (rad) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        for label in ("recorded", "resimulated"):
            r = row[label]
            lines.append(
                f"| {row['vehicle']} | {row['goal_id']} | {label} | {r['state']} | "
                f"{fmt(r.get('final_error'))} | {fmt(r.get('final_heading'), 4)} | "
                f"{fmt(r.get('time_to_goal'), 1)} | {fmt(r.get('steering_activity'), 2)} |"
            )
    return "\n".join(lines) + "\n"


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet what-if", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap")
    parser.add_argument("--vehicle", required=True)
    parser.add_argument(
        "--mode", choices=[kind.value for kind in ControllerKind], help="controller to try (default hybrid)"
    )
    parser.add_argument(
        "--gains", type=Path, help="controller settings JSON (as for `forkfleet controller --settings`)"
    )
    parser.add_argument("--save", type=Path, required=True, metavar="OUT.rrd")
    parser.add_argument("--json", action="store_true", help="print the differences as JSON")
    return parser


def run(args: argparse.Namespace) -> int:
    if report_missing_files("what-if", args.files):
        return 2
    try:
        check_vehicle(args.vehicle)
        config = ControllerConfig.from_file(args.gains, args.vehicle) if args.gains else ControllerConfig(args.vehicle)
    except (OSError, ValueError, TypeError) as error:
        print(f"forkfleet what-if: {error}", file=sys.stderr)
        return 2
    params = ControlParams(args.mode or config.controller, config.gains, config.options)
    rec = load(args.files)
    for line in rec.report.damage_lines():
        print(f"forkfleet what-if: damaged: {line}", file=sys.stderr)
    goals = [g for g in rec.goals if g.vehicle == args.vehicle]
    if not goals:
        print(f"forkfleet what-if: no goals of {args.vehicle} in the recording", file=sys.stderr)
        return 1
    base = named_scenario("paper-experiment")
    items = []
    for goal in goals:
        truth = rec.vehicle(goal.vehicle, "truth") or rec.vehicle(goal.vehicle, "pose")
        if truth is None:
            continue
        start = (truth.at("x", goal.start), truth.at("y", goal.start), truth.at("theta", goal.start))
        recorded = (goal.end or float(truth.t[-1])) - goal.start
        if not 0.0 <= recorded <= MAX_RESIM:
            print(f"forkfleet what-if: goal {goal.goal_id} lasts {recorded:.0f} s in the recording: skipped")
            continue
        duration = math.ceil((recorded + RESIM_MARGIN) / PERIOD) * PERIOD
        s = replace(
            base,
            name=f"what-if {goal.goal_id}",
            start=start,
            goal=goal.goal,
            params=params,
            duration=duration,
            tolerance=goal.tolerance,
        )
        result = simulate_with_noise(s, residuals(rec, goal, s.steps), start)
        items.append((goal, result, compare(rec, goal, result)))
    rows = [item[2] for item in items]
    text = table(rows)
    to_rerun(rec, items, args.save, text)
    print(json.dumps(rows, indent=2) if args.json else text)
    print(f"written: {args.save}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
