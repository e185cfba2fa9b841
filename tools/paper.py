"""``forkfleet paper``: the paper's figures and claims, reproduced and put beside what we measure.

Examples::

    forkfleet paper --out paper-out
    forkfleet paper --out paper-out --runs 10000
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from sim.closed_loop import RunResult, Scenario, simulate, simulate_batch
from sim.scenarios import scenario
from tools.args import positive_int
from tools.montecarlo import limit_ratios, summarize

CONTROLLERS = ("global", "hybrid")
RING_CONTROLLERS = (*CONTROLLERS, "robust")
LIMIT_CONTROLLERS = ("hybrid", "robust")
"""The controllers whose time to goal is held against the physical limit T*."""
LIMIT_TARGETS = (1.5, 2.0, 3.0)
"""Time to goal over T* aimed for: median, p90, worst."""


def with_controller(s: Scenario, controller: str) -> Scenario:
    return replace(s, params=replace(s.params, controller=controller))  # type: ignore[arg-type]


def run_pair(name: str, seed: int = 0) -> dict[str, RunResult]:
    """The scenario under the global controller (18) and the hybrid (28), same seed."""
    return {c: simulate(with_controller(scenario(name), c), seed=seed) for c in CONTROLLERS}


def _figures(out: Path, pairs: dict[str, dict[str, RunResult]]) -> list[str]:
    from tools.plots import plot_inputs, plot_path, plot_states

    made = []
    specs = (
        ("paper-sim-random", "fig2_random_paths.png", plot_path, "Fig. 2: random noise and disturbances"),
        ("paper-sim-random", "fig3_random_states.png", plot_states, "Fig. 3: X, Y, θ (random)"),
        ("paper-sim-random", "fig4_random_inputs.png", plot_inputs, "Fig. 4: v and δ (random)"),
        (
            "paper-sim-constant",
            "fig5_constant_paths.png",
            plot_path,
            "Fig. 5: constant noise and disturbances",
        ),
        ("paper-sim-constant", "fig6_constant_states.png", plot_states, "Fig. 6: X, Y, θ (constant)"),
        ("paper-sim-constant", "fig7_constant_inputs.png", plot_inputs, "Fig. 7: v and δ (constant)"),
        ("paper-experiment", "fig9_experiment_paths.png", plot_path, "Fig. 9: experiment scenario, X–Y"),
        ("paper-experiment", "fig10_experiment_states.png", plot_states, "Fig. 10: experiment, X, Y, θ"),
        ("paper-experiment", "fig10_experiment_inputs.png", plot_inputs, "Fig. 10: experiment, v and δ"),
    )
    for name, filename, plot, title in specs:
        results = [pairs[name][c] for c in CONTROLLERS]
        plot(results, out / filename, f"{title} — global (18) left, hybrid (28) right")
        made.append(filename)
    return made


def _limit_figure(out: Path, ratios: dict[str, Any]) -> str:
    from tools.plots import plot_limit_ratios

    name = "time_to_limit.png"
    title = "Time to goal over the physical limit T* (dotted: 1.5×, 2×, 3×)"
    plot_limit_ratios(
        {key.replace("/", ", "): value for key, value in ratios.items()}, out / name, title, LIMIT_TARGETS
    )
    return name


def _limit_lines(mc: dict[str, Any]) -> list[str]:
    """The ratio of time to goal to T*, per scenario and controller, by start distance."""

    def cell(r: dict[str, Any] | None) -> str:
        return "none arrived" if r is None else f"{r['median']:.2f}× / {r['p90']:.2f}× / {r['worst']:.2f}×"

    lines = [
        "",
        "### How close to the physical limit",
        "",
        "T* is the fastest a run could arrive: the bang–bang rest-to-rest time (0.5 m/s² up, 1.0 m/s² braking, "
        "1 m/s) over the drive wheel's shortest path √(D² + (l·Δθ)²), steering slew and reversals left out "
        "(`sim/time_limit.py`), so every run takes longer. Time to goal over T*, median / p90 / worst (aimed for: "
        f"{' / '.join(f'{t:g}×' for t in LIMIT_TARGETS)}); the close-range set starts within 0.6 m of the goal, "
        "every bearing and heading, and turns on the spot (`time_to_limit.png`).",
        "",
        "| scenario, controller | runs | all | by start distance |",
        "|---|---|---|---|",
    ]
    for key, summary in mc.items():
        name, controller = key.split("/")
        if controller not in LIMIT_CONTROLLERS or name not in ("ring", "close-range", "paper-experiment"):
            continue
        limit = summary["time_to_limit"]
        bands = "; ".join(f"{band}: {cell(r)}" for band, r in limit["by_distance"].items())
        lines.append(f"| {name}, {controller} | {summary['runs']} | {cell(limit['ratio'])} | {bands} |")
    return lines


HARD_CASES = {
    "goal_behind": ((2.0, 0.0, 0.0), "goal 2 m behind"),
    "goal_abeam": ((0.0, -3.0, 0.0), "goal abeam, 3 m to the left"),
    "goal_1m_facing_away": ((-1.0, 0.0, math.pi), "goal at 1 m, truck facing away"),
}
STEADINESS = ("paper-sim-constant", "paper-sim-random", "paper-experiment")
STEADINESS_DURATION = 60.0


def _hard_cases(out: Path, seed: int) -> tuple[list[str], dict[str, Any]]:
    """Hybrid beside robust on the hard cases of the ring (experiment gains, NAV200 noise, motors)."""
    from tools.plots import plot_inputs, plot_path

    made, summaries = [], {}
    for name, (start, title) in HARD_CASES.items():
        base = replace(scenario("ring"), starts=(), start=start)
        results = [simulate(with_controller(base, c), seed=seed) for c in ("hybrid", "robust")]
        summaries[name] = {r.scenario.params.controller: r.summary() for r in results}
        plot_path(results, out / f"robust_{name}_paths.png", f"{title}: hybrid (28) left, robust right")
        plot_inputs(results, out / f"robust_{name}_inputs.png", f"{title}: v and δ, hybrid left, robust right")
        made += [f"robust_{name}_paths.png", f"robust_{name}_inputs.png"]
    return made, summaries


def _steadiness(seed: int) -> dict[str, Any]:
    """The paper's section 4.1 scenarios (and the experiment) under the hybrid and the robust mode, 60 s each."""
    result = {}
    for name in STEADINESS:
        base = replace(scenario(name), duration=max(STEADINESS_DURATION, scenario(name).duration))
        result[name] = {c: simulate(with_controller(base, c), seed=seed).summary() for c in ("hybrid", "robust")}
    return result


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def collect(runs: int, seed: int, ring_seeds: int = 3) -> dict[str, Any]:
    """Every number that paper.md reports."""
    names = ("paper-sim-none", "paper-sim-random", "paper-sim-constant", "paper-experiment")
    pairs = {name: run_pair(name, seed) for name in names}
    single = {name: {c: pairs[name][c].summary() for c in CONTROLLERS} for name in names}
    batches: dict[str, Any] = {}
    ratios: dict[str, Any] = {}
    sets = (
        ("paper-sim-random", runs, CONTROLLERS),
        ("paper-experiment", runs, RING_CONTROLLERS),
        ("ring", 0, RING_CONTROLLERS),
        ("close-range", 0, LIMIT_CONTROLLERS),
    )
    for name, n, controllers in sets:
        for c in controllers:
            s = with_controller(scenario(name), c)
            count = n or len(s.starts) * ring_seeds
            started = time.perf_counter()
            batch = simulate_batch(s, count, seed=seed)
            batches[f"{name}/{c}"] = summarize(batch, time.perf_counter() - started)
            if c in LIMIT_CONTROLLERS and name in ("ring", "close-range", "paper-experiment"):
                ratios[f"{name}/{c}"] = limit_ratios(batch)[1]
    printed = simulate(
        replace(
            scenario("paper-experiment"),
            params=replace(
                scenario("paper-experiment").params,
                gains=replace(scenario("paper-experiment").params.gains, steering_form="printed"),
            ),
        ),
        seed=seed,
    ).summary()
    constant = single["paper-sim-constant"]
    return {
        "seed": seed,
        "single_runs": single,
        "montecarlo": batches,
        "experiment_printed_form": printed,
        "constant_tail_ratio": _ratio(
            constant["hybrid"]["steering_variation_tail"], constant["global"]["steering_variation_tail"]
        ),
        "steadiness": _steadiness(seed),
        "_pairs": pairs,
        "_ratios": ratios,
    }


def _fmt(value: float | None, digits: int = 4) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def write_markdown(data: dict[str, Any], path: Path, figures: list[str]) -> None:
    s = data["single_runs"]
    mc = data["montecarlo"]
    exp_h, exp_g = s["paper-experiment"]["hybrid"], s["paper-experiment"]["global"]
    con_h, con_g = s["paper-sim-constant"]["hybrid"], s["paper-sim-constant"]["global"]
    ran_h, ran_g = s["paper-sim-random"]["hybrid"], s["paper-sim-random"]["global"]
    non_h, non_g = s["paper-sim-none"]["hybrid"], s["paper-sim-none"]["global"]
    ratio = data["constant_tail_ratio"]
    mce = mc["paper-experiment/hybrid"]
    final = exp_h["final"]
    within_reported = abs(final["x"]) <= 0.1 and abs(final["y"]) <= 0.05 and abs(final["theta"]) <= 0.01
    lines = [
        "# The paper's claims beside this implementation",
        "",
        "Made by `forkfleet paper` (seed "
        f"{data['seed']}). Scenarios are defined in `sim/scenarios.py`; every number below is measured, none "
        "is copied from the paper. Steering variation is Σ|Δδ| of the commanded steering over the last 10 s.",
        "",
        "The global steering law follows the derivation (13), k_α α / v; the paper prints (18) with "
        "k_α α / (k_v v). They agree for the simulation gains (k_v = 1). For the experiment gains (k_v = 0.5) "
        f"the printed form ends at {_fmt(data['experiment_printed_form']['error']['position'])} m / "
        f"{_fmt(data['experiment_printed_form']['error']['orientation'])} rad "
        f"against {_fmt(exp_h['error']['position'])} m / {_fmt(exp_h['error']['orientation'])} rad for (13).",
        "",
        "| paper's claim (section) | measured here | holds |",
        "|---|---|---|",
        f"| Without disturbances both controllers reach the goal (4.1) | global {_fmt(non_g['error']['position'])} m / "
        f"{_fmt(non_g['error']['orientation'])} rad, hybrid {_fmt(non_h['error']['position'])} m / "
        f"{_fmt(non_h['error']['orientation'])} rad | {non_g['converged'] and non_h['converged']} |",
        f"| Random noise and disturbances (±0.01): both reach the goal, paths alike (Fig. 2) | global "
        f"{_fmt(ran_g['error']['position'])} m / {_fmt(ran_g['error']['orientation'])} rad, hybrid "
        f"{_fmt(ran_h['error']['position'])} m / {_fmt(ran_h['error']['orientation'])} rad | "
        f"{ran_g['converged'] and ran_h['converged']} |",
        f"| Random, {mc['paper-sim-random/hybrid']['runs']} noise seeds | within 0.05 m / 0.05 rad: global "
        f"{100 * mc['paper-sim-random/global']['success_rate']:.1f} %, hybrid "
        f"{100 * mc['paper-sim-random/hybrid']['success_rate']:.1f} %; position error p100 global "
        f"{_fmt(mc['paper-sim-random/global']['error_position']['p100'])} m, hybrid "
        f"{_fmt(mc['paper-sim-random/hybrid']['error_position']['p100'])} m; heading error p50 global "
        f"{_fmt(mc['paper-sim-random/global']['error_orientation']['p50'])} rad, hybrid "
        f"{_fmt(mc['paper-sim-random/hybrid']['error_orientation']['p50'])} rad. The misses are heading only: "
        "once v is as small as the ±0.01 m/s speed disturbance, the heading drifts; a run whose |θ_e| stays above "
        "ε_θe never switches and is then the global run | partly |",
        f"| Random: global δ oscillates, hybrid δ only slightly after the switch (Fig. 4) | steering variation "
        f"global {_fmt(ran_g['steering_variation_tail'], 2)} rad, hybrid {_fmt(ran_h['steering_variation_tail'], 2)} "
        "rad: the hybrid's δ_l = atan(l k_θ θ_e / (k_v v)) swings to ±δ_max whenever the noise flips the sign of "
        "v near the goal | partly |",
        f"| Constant noise and disturbances (0.01): the global law keeps turning at the goal (Fig. 5) | global "
        f"steering variation {_fmt(con_g['steering_variation_tail'], 2)} rad, final heading error "
        f"{_fmt(con_g['error']['orientation'])} rad | {con_g['steering_variation_tail'] > 1.0} |",
        f"| Constant: the hybrid stays in Ω_l with steady steering (Figs. 5–7) | hybrid steering variation "
        f"{_fmt(con_h['steering_variation_tail'], 6)} rad = {_fmt(None if ratio is None else 100 * ratio, 4)} % of "
        f"the global's; {con_h['switches']} switch, {_fmt(con_h['local_fraction'], 2)} of the run in Ω_l | "
        f"{ratio is not None and ratio <= 0.01 and con_h['switches'] == 1} |",
        f"| Experiment: final (0.1 m, 0.05 m, 0.01 rad) at 80 s (4.2) | hybrid final ({_fmt(exp_h['final']['x'])}, "
        f"{_fmt(exp_h['final']['y'])}, {_fmt(exp_h['final']['theta'])}); error {_fmt(exp_h['error']['position'])} m"
        f" / {_fmt(exp_h['error']['orientation'])} rad | "
        f"{within_reported} |",
        f"| Experiment: the truck does not escape Ω_l once inside (4.2) | {exp_h['switches']} switches between "
        f"global and local | {exp_h['switches'] == 1} |",
        f"| Experiment, {mce['runs']} noise seeds (Monte Carlo) | within 0.02 m / 0.01 rad: "
        f"{100 * mce['success_rate']:.1f} %; heading error p50 {_fmt(mce['error_orientation']['p50'])}, p99 "
        f"{_fmt(mce['error_orientation']['p99'])} rad; position p99 {_fmt(mce['error_position']['p99'])} m | — |",
        f"| Experiment under the global law alone (not in the paper) | error {_fmt(exp_g['error']['position'])} m / "
        f"{_fmt(exp_g['error']['orientation'])} rad | — |",
        "",
        "## Known limits of the paper's law, and the `robust` mode: the ring",
        "",
        "Start poses at 1–6 m in 12 bearings × 12 headings around the goal, experiment gains, limits, NAV200 noise "
        f"and the motor model, 120 s, each start with {mc['ring/robust']['runs'] // 864} noise seed(s) "
        f"(`forkfleet montecarlo --scenario ring --controller C --runs {mc['ring/robust']['runs']}`). At the goal "
        "means within 0.01 m and 0.005 rad on ground truth at the end of the run; at rest means that and a "
        "commanded speed of exactly 0 with Σ|Δδ| ≤ 0.01 rad over the last 10 s. The time budget of a run is 1.5 × "
        f"its straight-line distance at the speed limit (1 m/s) + a turning allowance of "
        f"{mc['ring/robust']['time_budget']['turn_allowance']:g} s (up to 2π of heading at full lock and top "
        "speed, 7.6 s; four lock-to-lock wheel swings, 4.9 s; the last 0.1 m and the stop, 2.5 s).",
        "",
        "| controller | at the goal | fails on position only | heading only | both | at rest | "
        "time to goal p50 / p90 / max [s] | median budget [s] | within budget |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in RING_CONTROLLERS:
        r = mc[f"ring/{c}"]
        f = r["failures"]
        ttg = r["time_to_goal"] or {}
        tb = r["time_budget"]
        lines.append(
            f"| {c} | {100 * r['success_rate']:.1f} % of {r['runs']} | {f['position_only']} | {f['heading_only']} | "
            f"{f['position_and_heading']} | {100 * r['at_rest']['share']:.1f} % | {_fmt(ttg.get('p50'), 1)} / "
            f"{_fmt(ttg.get('p90'), 1)} / {_fmt(ttg.get('p100'), 1)} | {tb['budget_p50']:.1f} | "
            f"{100 * tb['within_budget']:.1f} % |"
        )
    rob = mc["ring/robust"]
    median_ok = (rob["time_budget"]["time_to_goal_p50"] or math.inf) <= rob["time_budget"]["budget_p50"]
    lines += [
        "",
        "Where the paper's law fails: the drive law v = k_v ρ cos α vanishes when the goal is abeam (α = ±π/2), "
        "the position converges long before the heading, so the truck comes to rest with a heading error, and a "
        "goal behind the truck makes the law steer to the stop instead of reversing.",
        "",
        "The `robust` mode (`services/controller/robust/`, beyond the paper) keeps the paper's laws and adds: a "
        "pose estimate on the odometry (8 mm NAV200 noise is a docking tolerance); the direction of travel chosen "
        "per goal; a speed floor out of the abeam stall; a corridor on the goal's axis where the local law (25) "
        "runs on the heading error towards the axis; a staging pose on the axis for starts off the approach cone "
        "and for arrivals with the heading off, reached along the quickest gentle curve (either side of the goal, "
        "either way of travel) or else by pivoting at full lock, driving, and pivoting again; a "
        "settled state (zero speed below the deadband, steering held); steering-rate and deadband awareness. "
        f"Median time to goal {'is' if median_ok else 'is not'} within its budget "
        f"({_fmt(rob['time_budget']['time_to_goal_p50'], 1)} s against {rob['time_budget']['budget_p50']:.1f} s; "
        f"{100 * rob['time_budget']['within_budget']:.0f} % of runs within their own budget, the longest "
        f"{_fmt(rob['time_budget']['longest'], 1)} s). Within budget by start distance: "
        + ", ".join(
            f"{d} m {100 * share:.0f} %" for d, share in rob["time_budget"]["within_budget_by_distance"].items()
        )
        + ": the short runs pay the way to the staging pose and the corridor's last metre on a small straight-line "
        "time.",
        "",
        "### Steadiness under the paper's disturbances (60 s runs)",
        "",
        "| scenario | hybrid: error, steering variation | robust: error, steering variation | robust no worse |",
        "|---|---|---|---|",
    ]
    for name, pair in data["steadiness"].items():
        h, r = pair["hybrid"], pair["robust"]
        lines.append(
            f"| {name} | {_fmt(h['error']['position'])} m / {_fmt(h['error']['orientation'])} rad, "
            f"{_fmt(h['steering_variation_tail'], 6)} rad | {_fmt(r['error']['position'])} m / "
            f"{_fmt(r['error']['orientation'])} rad, {_fmt(r['steering_variation_tail'], 6)} rad | "
            f"{r['steering_variation_tail'] <= h['steering_variation_tail'] + 1e-9} |"
        )
    lines += [
        "",
        "Under the constant speed error the settled robust truck is held against it by the drive law (11), a "
        "little further off than the hybrid (it settles inside half the goal's tolerance, 0.025 m here).",
        "",
        *_limit_lines(mc),
        "",
        "### Hard cases (hybrid beside robust)",
        "",
        "| case | hybrid: at the goal, error | robust: at the goal, error, time |",
        "|---|---|---|",
    ]
    for name, pair in data["hard_cases"].items():
        h, r = pair["hybrid"], pair["robust"]
        lines.append(
            f"| {HARD_CASES[name][1]} | {h['converged']}, {_fmt(h['error']['position'])} m / "
            f"{_fmt(h['error']['orientation'])} rad | {r['converged']}, {_fmt(r['error']['position'])} m / "
            f"{_fmt(r['error']['orientation'])} rad, {_fmt(r['time_to_goal'], 1)} s |"
        )
    lines += [
        "",
        "## Figures",
        "",
        *[f"- `{name}`" for name in figures],
        "",
    ]
    path.write_text("\n".join(lines))


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet paper", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--runs",
        type=positive_int,
        default=1000,
        help="Monte Carlo runs of the experiment scenario (default 1000)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--ring-seeds", type=positive_int, default=3, help="noise seeds per ring start pose (default 3)"
    )
    return parser


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    data = collect(args.runs, args.seed, args.ring_seeds)
    pairs = data.pop("_pairs")
    ratios = data.pop("_ratios")
    figures = _figures(out, pairs)
    figures.append(_limit_figure(out, ratios))
    hard_figures, data["hard_cases"] = _hard_cases(out, args.seed)
    figures += hard_figures
    (out / "paper.json").write_text(json.dumps(data, indent=2))
    write_markdown(data, out / "paper.md", figures)
    print(f"figures: {', '.join(str(out / f) for f in figures)}")
    print(f"metrics: {out / 'paper.json'}")
    print(f"claims:  {out / 'paper.md'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
