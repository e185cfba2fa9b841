"""``forkfleet bench step``: one control sample of each controller on one truck (the float path the controller
service runs), warm (back to back) and cold (after the ~100 ms a service sleeps between poses), against the
paper's hybrid law measured in the same run.

The poses are a recorded approach (a simulated robust run on the experiment scenario), so each controller's
memory evolves as it would on a truck. Beside them, the robust step's floor: its evaluations of the navigation
variables alone, timed the same way: what the step needs before any of its own logic.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from typing import Any

from services.controller.command import Goal2D
from services.controller.controllers import CONTROLLERS
from services.controller.law import navigation
from services.controller.modes import ControllerKind
from services.controller.params import ControlParams
from sim.closed_loop import simulate
from sim.scenarios import scenario
from tools.args import positive_int
from tools.bench.report import BenchReport, Figure

Sample = tuple[tuple[float, float, float], tuple[float, float]]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--step-samples", type=positive_int, default=30, help="cold samples per controller")
    parser.add_argument("--step-pause", type=float, default=0.1, help="s asleep before a cold sample")


def approach() -> list[Sample]:
    """Measured poses and odometry of a robust run from the experiment's start (ring tolerances)."""
    base = scenario("paper-experiment")
    run = simulate(replace(base, params=replace(base.params, controller=ControllerKind.ROBUST)), seed=0)
    t = run.trajectory
    return [
        ((float(t["x_meas"][k]), float(t["y_meas"][k]), float(t["theta_meas"][k])),
         (float(t["v_wheel"][k]), float(t["delta_wheel"][k])))
        for k in range(len(t["t"]))
    ]  # fmt: skip


def step_times(samples: list[Sample], pause: float, cold_samples: int) -> dict[str, tuple[float, float]]:
    """Median µs of one step of every controller and of the robust step's floor, warm (every sample back to
    back) and cold (after ``pause`` s asleep). The contenders take turns on each sample, so a drift of the
    machine's speed during the run weighs on all of them alike."""
    base = scenario("paper-experiment")
    goal = Goal2D(*base.goal, tolerance=base.tolerance)
    steps: dict[str, Callable[[Any, Sample], Any]] = {}
    for kind in ControllerKind:
        law, params = CONTROLLERS[kind], replace(base.params, controller=kind)
        steps[kind.value] = partial(_one_step, law.step, goal, params, base.control_period)
    steps[FLOOR] = _geometry
    initial = {kind.value: CONTROLLERS[kind].initial_state(()) for kind in ControllerKind} | {FLOOR: None}
    warm: dict[str, list[float]] = {name: [] for name in steps}
    state = dict(initial)
    for sample in samples:
        for name, step in steps.items():
            begin = time.perf_counter()
            state[name] = step(state[name], sample)
            warm[name].append(time.perf_counter() - begin)
    cold: dict[str, list[float]] = {name: [] for name in steps}
    state = dict(initial)
    for sample in samples[:cold_samples]:
        for name, step in steps.items():
            time.sleep(pause)
            begin = time.perf_counter()
            state[name] = step(state[name], sample)
            cold[name].append(time.perf_counter() - begin)
    return {name: (statistics.median(warm[name]) * 1e6, statistics.median(cold[name]) * 1e6) for name in steps}


def _one_step(
    step: Callable[..., tuple[Any, Any]], goal: Goal2D, params: ControlParams, dt: float, state: Any, sample: Sample
) -> Any:
    pose, odometry = sample
    return step(state, pose, goal, params, dt, odometry)[0]


FLOOR = "robust_geometry_floor"
ROBUST_NAVIGATIONS = 3
"""How many times one robust sample on its approach evaluates the navigation variables (4)–(6): forward and
reversed for the direction (the chosen frame's and the goal's are among them), and to the carrot."""
GOAL = scenario("paper-experiment").goal


def _geometry(state: None, sample: Sample) -> None:
    """The robust step's floor: its ``ROBUST_NAVIGATIONS`` evaluations of the navigation variables and nothing
    else, what the robust law cannot do without."""
    for _ in range(ROBUST_NAVIGATIONS):
        navigation(*sample[0], *GOAL)


def run(args: argparse.Namespace) -> BenchReport:
    samples = approach()
    report = BenchReport("step")
    times = step_times(samples, args.step_pause, args.step_samples)
    hybrid_warm, hybrid_cold = times[ControllerKind.HYBRID.value]
    for kind in ControllerKind:
        if kind is ControllerKind.HYBRID:
            continue
        warm, cold = times[kind.value]
        for label, value, baseline in (("warm", warm, hybrid_warm), ("cold", cold, hybrid_cold)):
            report.figures[f"{kind.value}_{label}"] = Figure(
                value,
                "µs",
                baseline=f"hybrid step, {label}",
                baseline_value=baseline,
                target="ratio <= 2" if kind is ControllerKind.ROBUST else None,
                met=value <= 2.0 * baseline if kind is ControllerKind.ROBUST else None,
            )
    floor_warm, floor_cold = times[FLOOR]
    for label, value, baseline in (("warm", floor_warm, hybrid_warm), ("cold", floor_cold, hybrid_cold)):
        report.figures[f"{FLOOR}_{label}"] = Figure(
            value, "µs", baseline=f"hybrid step, {label}", baseline_value=baseline
        )
    report.notes.append(
        f"the robust step's floor: its {ROBUST_NAVIGATIONS} evaluations of the navigation variables alone, "
        f"{floor_warm / hybrid_warm:.1f}× the hybrid's whole step warm, {floor_cold / hybrid_cold:.1f}× cold"
    )
    report.notes.append(
        f"{len(samples)} poses of a robust approach on paper-experiment; cold = after {args.step_pause * 1e3:.0f} ms "
        f"asleep, median of {args.step_samples}; the contenders take turns on each pose; "
        f"hybrid {hybrid_warm:.1f} µs warm, {hybrid_cold:.1f} µs cold"
    )
    return report
