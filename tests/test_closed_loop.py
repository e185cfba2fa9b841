"""The closed loop holds the paper's claims (section 4) on the project's own scenarios."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.closed_loop import RunResult, Scenario, _runs_last, simulate, simulate_batch
from sim.scenarios import SCENARIOS, ring_starts, scenario


def run(name: str, controller: str, seed: int = 0) -> RunResult:
    s = scenario(name)
    return simulate(replace(s, params=replace(s.params, controller=controller)), seed=seed)  # type: ignore[arg-type]


@pytest.mark.parametrize("controller", ["global", "hybrid"])
def test_without_noise_both_controllers_reach_the_goal(controller: str) -> None:
    summary = run("paper-sim-none", controller).summary()
    assert summary["converged"]
    assert summary["error"]["position"] < 1e-3 and summary["error"]["orientation"] < 1e-3


@pytest.mark.parametrize("controller", ["global", "hybrid"])
def test_with_random_disturbances_both_controllers_reach_the_goal(controller: str) -> None:
    s = scenario("paper-sim-random")
    batch = simulate_batch(replace(s, params=replace(s.params, controller=controller)), 100, seed=0)  # type: ignore[arg-type]
    # Every run reaches the goal position; the heading is pushed about by the ±0.01 m/s speed disturbance once v
    # is that small, so it is held to its median (measured today: ≈ 0.003 rad hybrid, ≈ 0.03 rad global, and
    # about one run in five ends beyond 0.05 rad for both: see paper.md).
    assert np.all(batch.metrics["error_position"] <= 0.02)
    assert np.median(batch.metrics["error_orientation"]) <= 0.05


def test_constant_disturbances_make_the_global_law_chatter_and_the_hybrid_hold() -> None:
    hybrid = run("paper-sim-constant", "hybrid").summary()
    global_ = run("paper-sim-constant", "global").summary()
    ratio = hybrid["steering_variation_tail"] / global_["steering_variation_tail"]
    # Measured today: hybrid ≈ 1e-6 rad against ≈ 255 rad for the global law.
    assert global_["steering_variation_tail"] > 10.0
    assert ratio <= 0.01
    assert hybrid["switches"] == 1, "the hybrid enters Ω_l once and never leaves it"
    assert hybrid["local_fraction"] > 0.5


def test_experiment_scenario_ends_within_the_papers_reported_error() -> None:
    summary = run("paper-experiment", "hybrid").summary()
    final = summary["final"]
    assert abs(final["x"]) <= 0.1 and abs(final["y"]) <= 0.05 and abs(final["theta"]) <= 0.01
    assert summary["error"]["position"] <= 0.02 and summary["error"]["orientation"] <= 0.01
    assert summary["converged"]


def test_batch_equals_single_runs_for_the_same_seeds() -> None:
    s = scenario("paper-experiment")
    batch = simulate_batch(s, 6, seed=11, chunk=4)  # two chunks: chunking must not matter either
    for i in range(6):
        # A single run's law runs on floats (math), the batch's on arrays (numpy): equal up to the rounding
        # the two libms differ by, accumulated over the run.
        single = simulate(s, seed=11, index=i).metrics
        for name in ("final_x", "final_y", "final_theta", "steering_variation_tail", "switches"):
            assert float(single[name]) == pytest.approx(float(batch.metrics[name][i]), rel=1e-9, abs=1e-9), name


def test_runs_are_stacked_into_the_last_axis_block_by_block() -> None:
    rng = np.random.default_rng(3)
    per_run = [rng.standard_normal((7, 3)) for _ in range(11)]
    assert np.array_equal(_runs_last(per_run, block=4), np.stack(per_run, axis=-1))  # 4 + 4 + 3 runs


def test_ring_batch_uses_every_start_pose_and_matches_single_runs() -> None:
    s = replace(scenario("ring"), duration=20.0)
    batch = simulate_batch(s, 5, seed=2)
    assert np.array_equal(batch.starts, np.array(ring_starts()[:5]))
    single = simulate(s, seed=2, index=3)
    assert float(single.metrics["final_x"]) == pytest.approx(float(batch.metrics["final_x"][3]), abs=1e-9)


def test_ring_covers_distances_bearings_and_headings() -> None:
    starts = np.array(ring_starts())
    assert len(starts) == 6 * 12 * 12
    distances = np.round(np.hypot(starts[:, 0], starts[:, 1]), 9)
    assert set(distances) == {1.0, 2.0, 3.0, 4.0, 5.0, 6.0}
    assert len(set(np.round(starts[:, 2], 9))) == 12


def test_runs_are_deterministic_and_seeds_matter() -> None:
    a = run("paper-sim-random", "hybrid", seed=4).trajectory
    b = run("paper-sim-random", "hybrid", seed=4).trajectory
    c = run("paper-sim-random", "hybrid", seed=5).trajectory
    assert np.array_equal(a["x"], b["x"])
    assert not np.array_equal(a["x"], c["x"])


def test_trajectory_is_sampled_every_control_step() -> None:
    result = run("paper-sim-none", "hybrid")
    s = result.scenario
    assert len(result.trajectory["t"]) == s.steps
    assert np.allclose(np.diff(result.trajectory["t"]), s.control_period)
    assert set(np.unique(result.trajectory["mode"])) <= {0.0, 1.0}


def test_scenario_validation() -> None:
    with pytest.raises(ValueError, match="10 ms"):
        Scenario(name="x", start=(0, 0, 0), plant_step=0.02)
    with pytest.raises(ValueError, match="whole number"):
        Scenario(name="x", start=(0, 0, 0), control_period=0.105)
    with pytest.raises(ValueError, match="unknown scenario"):
        scenario("nope")
    assert {"paper-sim-none", "paper-sim-random", "paper-sim-constant", "paper-experiment", "ring"} <= set(SCENARIOS)


def test_robust_reaches_a_goal_behind_that_the_hybrid_cannot() -> None:
    s = replace(scenario("paper-experiment"), start=(2.0, 0.0, 0.0), duration=60.0)
    hybrid = simulate(s, seed=0).summary()
    robust = simulate(replace(s, params=replace(s.params, controller="robust")), seed=0).summary()
    assert not hybrid["converged"]
    assert robust["converged"] and robust["error"]["position"] <= 0.02
