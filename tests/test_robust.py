"""The ``robust`` controller: each mechanism on its own (pure functions), then the closed loop on hard cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from services.common.numeric import SCALAR
from services.controller.command import Goal2D
from services.controller.controllers import controller
from services.controller.modes import Mode, Reason
from services.controller.params import ControlParams, RobustOptions, gain_set
from services.controller.robust import RobustState, robust_initial_state, robust_step
from services.controller.robust.direction import choose_direction
from services.controller.robust.estimator import filter_pose
from services.controller.robust.manoeuvres import staging_pose
from sim.closed_loop import simulate, simulate_batch
from sim.scenarios import scenario

EXP = gain_set("paper-experiment")
PARAMS = ControlParams(controller="robust", gains=EXP)
OPTIONS = PARAMS.robust
GOAL = (0.0, 0.0, 0.0)


def step(state: RobustState, x: float, y: float, theta: float, odometry: tuple[float, float] = (0.0, 0.0)):  # type: ignore[no-untyped-def]
    return robust_step(state, (x, y, theta), Goal2D(*GOAL), PARAMS, 0.1, odometry)


# -- the pose filter --------------------------------------------------------------------------------------------
def test_the_filter_averages_the_noise_of_a_truck_at_rest() -> None:
    rng = np.random.default_rng(0)
    state = robust_initial_state()
    estimates = []
    for k in range(600):
        noisy = rng.normal(0.0, 0.008, 2)
        ex, ey, et, n = filter_pose(SCALAR, state, (1.0 + noisy[0], 2.0 + noisy[1], 0.3), (0.0, 0.0), EXP, OPTIONS, 0.1)
        state = replace(state, est_x=ex, est_y=ey, est_theta=et, est_ok=True, est_samples=n)
        if k >= 100:
            estimates.append((float(ex), float(ey)))
    spread = np.std(np.asarray(estimates), axis=0)
    assert np.all(spread < 0.3 * 0.008), spread  # the measurement's σ is 8 mm
    assert abs(np.mean(estimates, axis=0)[0] - 1.0) < 0.002


def test_the_filter_follows_the_odometry_between_measurements() -> None:
    # Perfect measurements of a truck driving straight at 0.5 m/s: the prediction alone is right.
    state = replace(robust_initial_state(), est_ok=True, odometry_v=0.5)
    ex, ey, et, _ = filter_pose(SCALAR, state, (0.05, 0.0, 0.0), (0.5, 0.0), EXP, OPTIONS, 0.1)
    assert float(ex) == pytest.approx(0.05) and float(ey) == pytest.approx(0.0) and float(et) == pytest.approx(0.0)
    # Steering: θ̇ = −v sin δ / l, as the plant.
    state = replace(robust_initial_state(), est_ok=True, odometry_v=0.5, odometry_delta=0.3)
    _, _, et, _ = filter_pose(
        SCALAR, state, (0.05, 0.0, -0.5 * math.sin(0.3) / 1.2 * 0.1), (0.5, 0.3), EXP, OPTIONS, 0.1
    )
    assert float(et) == pytest.approx(-0.5 * math.sin(0.3) / 1.2 * 0.1)


def test_the_filter_restarts_on_a_jump() -> None:
    state = replace(robust_initial_state(), est_ok=True)
    ex, ey, _, n = filter_pose(SCALAR, state, (3.0, -1.0, 0.0), (0.0, 0.0), EXP, OPTIONS, 0.1)
    assert (float(ex), float(ey), float(n)) == (3.0, -1.0, 1.0)


# -- direction, stall, corridor, stop band -------------------------------------------------------------------
def test_a_goal_behind_is_approached_in_reverse_and_one_ahead_forwards() -> None:
    behind, out = step(robust_initial_state(), 2.0, 0.0, 0.0)
    assert bool(behind.reverse) and float(out.v) < 0.0
    ahead, out = step(robust_initial_state(), -2.0, 0.0, 0.0)
    assert not bool(ahead.reverse) and float(out.v) > 0.0


def test_direction_choice_keeps_its_direction_when_both_are_alike() -> None:
    for was in (False, True):
        assert bool(choose_direction(SCALAR, was, (0.0, -2.0, 0.0), (0.0, 0.0, 0.0), EXP, OPTIONS).reverse) == was


def test_a_goal_abeam_does_not_stall_the_truck() -> None:
    # α = ±π/2: the paper's v = k_v ρ cos α is zero; the robust floor keeps it moving and turning.
    state = replace(robust_initial_state(), phase=0, reapproaches=1)  # past the staging decision
    _, out = step(state, 0.0, -2.0, 0.0)
    hybrid_law = controller("hybrid")
    hybrid = hybrid_law.step(
        hybrid_law.initial_state(()), (0.0, -2.0, 0.0), Goal2D(*GOAL), ControlParams(gains=EXP), 0.1, None
    )[1]
    assert abs(float(hybrid.v)) < 1e-9
    # (the wheel still straight: the steering-rate awareness scales the floor down while it turns)
    floor = min(OPTIONS.abeam_share * OPTIONS.speed_gain * 2.0, EXP.v_max)  # k ρ share, at most the speed limit
    assert abs(float(out.v)) >= OPTIONS.steer_gap_floor * floor - 1e-9
    assert abs(float(out.delta)) > 0.0


def test_off_axis_starts_go_via_the_staging_pose() -> None:
    state, _ = step(robust_initial_state(), 0.0, -2.0, math.pi / 2)
    assert int(state.phase) == Mode.STAGING and int(state.reason) == Reason.OFF_AXIS
    sx, sy, st = staging_pose(SCALAR, (0.0, 0.0, 0.0), state.staging_side, state.staging_distance)
    # On the goal's axis, on the side the quickest curve reaches (``test_robust_curve``) ...
    assert (abs(float(sx)), float(sy), float(st)) == (OPTIONS.staging_distance, 0.0, 0.0) and state.curve
    assert Reason(int(state.reason)).text.startswith("off the goal's approach cone")
    # ... and without curves, the side the truck is on (rotate, translate, rotate there).
    no_curves = replace(PARAMS, robust=replace(OPTIONS, curve_curvature_max=0.0))
    state, _ = robust_step(robust_initial_state(), (0.0, -2.0, math.pi / 2), Goal2D(*GOAL), no_curves, 0.1, (0.0, 0.0))
    sx, sy, st = staging_pose(SCALAR, (0.0, 0.0, 0.0), state.staging_side, state.staging_distance)
    assert (float(sx), float(sy), float(st)) == (-OPTIONS.staging_distance, 0.0, 0.0) and not state.curve


def test_on_the_axis_the_local_law_runs_with_a_speed_above_the_deadband_then_exactly_zero() -> None:
    state = replace(robust_initial_state(), est_ok=True, est_x=-0.03, last_v=0.02, odometry_v=0.0)
    state, out = step(state, -0.03, 0.0, 0.0)
    assert int(out.mode) == Mode.LOCAL
    assert float(out.v) >= OPTIONS.creep_speed  # the motor's deadband is 5 mm/s
    state = replace(state, est_x=-0.002)
    _, out = step(state, -0.002, 0.0, 0.0)
    assert float(out.v) == 0.0


def test_the_steering_command_is_rate_limited() -> None:
    state = replace(robust_initial_state(), est_ok=True, est_x=-3.0, est_y=0.5, last_delta=-1.0, reapproaches=1)
    _, out = step(state, -3.0, 0.5, 0.0)
    assert abs(float(out.delta) - -1.0) <= OPTIONS.steer_rate * 0.1 + 1e-12


# -- re-approach, settled ----------------------------------------------------------------------------------------
def test_reaching_the_position_with_the_heading_off_re_approaches_from_the_staging_pose() -> None:
    state = replace(robust_initial_state(), est_ok=True, est_x=-0.02, est_theta=0.4, reapproaches=1)
    state, _ = step(state, -0.02, 0.0, 0.4)
    assert int(state.phase) == Mode.STAGING and int(state.reason) == Reason.HEADING_AT_GOAL
    assert float(state.staging_distance) == OPTIONS.staging_distance


def test_settled_holds_zero_speed_and_the_steering_under_noise_and_resumes_when_pushed_off() -> None:
    rng = np.random.default_rng(1)
    state = replace(robust_initial_state(), est_ok=True, last_delta=0.2)
    phases, speeds, deltas = [], [], []
    for _ in range(150):
        nx, ny = rng.normal(0.0, 0.008, 2)
        state, out = step(state, nx, ny, rng.normal(0.0, math.radians(0.1)))
        phases.append(int(out.mode))
        speeds.append(float(out.v))
        deltas.append(float(out.delta))
    first = phases.index(Mode.SETTLED)
    assert first * 0.1 >= OPTIONS.dwell - 1e-9
    assert all(p == Mode.SETTLED for p in phases[first:])
    assert all(v == 0.0 for v in speeds[first:])
    assert max(deltas[first:]) - min(deltas[first:]) == 0.0
    assert int(state.reason) == Reason.ARRIVED
    # A push of 5 cm: it resumes.
    for _ in range(40):
        state, out = step(state, -0.05, 0.0, 0.0)
    assert int(state.phase) != Mode.SETTLED and int(state.reason) != Reason.ARRIVED
    assert Reason.DISTURBED in (int(state.reason),) or float(out.v) != 0.0


def test_robust_batch_equals_single_runs() -> None:
    rng = np.random.default_rng(3)
    xs, ys, ths = rng.uniform(-4, 4, 50), rng.uniform(-4, 4, 50), rng.uniform(-math.pi, math.pi, 50)
    _, batch = robust_step(
        robust_initial_state((50,)), (xs, ys, ths), Goal2D(*GOAL), PARAMS, 0.1, (np.zeros(50), np.zeros(50))
    )
    for i in range(50):
        _, one = robust_step(
            robust_initial_state(), (float(xs[i]), float(ys[i]), float(ths[i])), Goal2D(*GOAL), PARAMS, 0.1
        )
        assert float(one.v) == batch.v[i]  # type: ignore[index]
        assert float(one.delta) == batch.delta[i]  # type: ignore[index]
        assert int(one.mode) == batch.mode[i]  # type: ignore[index]


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="creep_speed"):
        RobustOptions(creep_speed=-1.0)
    with pytest.raises(ValueError, match="filter_gain_still"):
        RobustOptions(filter_gain_still=0.0)


# -- closed loop: the hard cases -----------------------------------------------------------------------------------
HARD_CASES = {
    "goal behind": (2.0, 0.0, 0.0),
    "goal abeam": (0.0, -3.0, 0.0),
    "goal at 1 m facing away": (-1.0, 0.0, math.pi),
}


def robust_ring() -> object:
    s = scenario("ring")
    return replace(s, params=replace(s.params, controller="robust"), tolerance=(0.01, 0.005))


@pytest.mark.parametrize("case", list(HARD_CASES))
def test_hard_cases_arrive_within_a_centimetre_and_rest_still(case: str) -> None:
    s = replace(robust_ring(), starts=(), start=HARD_CASES[case])  # type: ignore[type-var]
    result = simulate(s, seed=5)
    summary = result.summary()
    assert summary["converged"], summary
    tr = result.trajectory
    settled = np.flatnonzero(tr["mode"] == Mode.SETTLED)
    assert settled.size and settled[-1] == len(tr["t"]) - 1
    rest = slice(int(settled[0]), None)
    assert np.all(tr["v_cmd"][rest] == 0.0)
    last_10s = tr["delta_cmd"][-100:]
    assert np.sum(np.abs(np.diff(last_10s))) <= 0.01


def test_a_slice_of_the_ring_with_nav200_noise_arrives_every_time() -> None:
    s = robust_ring()
    starts = s.starts[::7]  # type: ignore[attr-defined]
    batch = simulate_batch(replace(s, starts=starts), len(starts), seed=11)  # type: ignore[type-var]
    assert batch.metrics["converged"].all(), np.flatnonzero(~batch.metrics["converged"])
    assert np.nanmax(batch.metrics["time_to_goal"]) <= 120.0


def test_the_phases_used_on_the_ring() -> None:
    s = replace(robust_ring(), starts=(), start=(0.0, -3.0, math.pi / 2))  # type: ignore[type-var]
    modes = set(simulate(s, seed=0).trajectory["mode"].astype(int))
    assert {Mode.STAGING, Mode.LOCAL, Mode.SETTLED} <= modes


@pytest.mark.parametrize("name", ["paper-sim-random", "paper-sim-constant"])
def test_under_the_papers_disturbances_robust_arrives_and_keeps_the_hybrids_steadiness(name: str) -> None:
    base = replace(scenario(name), duration=60.0)
    runs = {
        c: simulate_batch(replace(base, params=replace(base.params, controller=c)), 40, seed=2)  # type: ignore[arg-type]
        for c in ("hybrid", "robust")
    }
    robust, hybrid = runs["robust"].metrics, runs["hybrid"].metrics
    assert robust["converged"].all(), np.flatnonzero(~robust["converged"])
    assert np.all(robust["steering_variation_tail"] <= np.median(hybrid["steering_variation_tail"]) + 1e-9)


def test_a_pivot_turns_the_wheel_standing_then_drives_at_full_lock_and_unwinds_standing() -> None:
    from services.controller.robust.manoeuvres import pivot

    def turn(error: float, was: bool, unwind: bool, wheel: float, delta: float = 0.0):  # type: ignore[no-untyped-def]
        return pivot(SCALAR, error, 2.0, 0.8, was, unwind, True, wheel, 0.5, delta, EXP, OPTIONS)

    start = turn(2.5, False, False, wheel=0.0)  # the target behind, to the left: heading must grow
    assert bool(start.active) and float(start.v) == 0.0 and float(start.delta) == -EXP.delta_max
    driving = turn(2.0, True, False, wheel=-EXP.delta_max)
    assert bool(driving.active) and 0.0 < float(driving.v) <= OPTIONS.pivot_speed
    done = turn(0.5, True, False, wheel=-EXP.delta_max, delta=0.1)  # inside the exit band: unwind first
    assert not bool(done.active) and bool(done.unwind) and float(done.v) == 0.0 and float(done.delta) == 0.1
    free = turn(0.5, False, True, wheel=0.05, delta=0.1)
    assert not bool(free.unwind) and float(free.v) == 0.5


def test_the_staging_leg_faces_the_staging_pose_then_turns_to_the_goals_heading() -> None:
    from services.controller.robust.manoeuvres import staging_leg

    far = staging_leg(SCALAR, (0.0, 0.0, 0.0), (0.0, 2.0, 0.0), 0.0, False, True, EXP, OPTIONS)
    assert not bool(far.aligning) and float(far.turn_error) == pytest.approx(math.pi / 2) and float(far.v) > 0
    behind = staging_leg(SCALAR, (0.0, 0.0, 0.0), (-2.0, 0.0, 0.0), 0.0, False, True, EXP, OPTIONS)
    assert bool(behind.reverse) and abs(float(behind.turn_error)) < 1e-9  # straight back, in reverse
    there = staging_leg(SCALAR, (-1.5, 0.05, 0.6), (-1.5, 0.0, 0.0), 0.0, False, True, EXP, OPTIONS)
    assert bool(there.aligning) and float(there.v) == 0.0 and float(there.turn_error) == pytest.approx(-0.6)


def test_the_carrot_runs_ahead_on_the_axis_and_never_past_the_target() -> None:
    from services.controller.law import navigation
    from services.controller.robust.manoeuvres import carrot

    ahead = carrot(SCALAR, (-3.0, 0.5, 0.0), 0.0, (0.0, 0.0, 0.0), 1.0)  # projection at −3: the carrot at (−2, 0)
    assert float(ahead.rho) == pytest.approx(math.hypot(1.0, 0.5))
    near = carrot(SCALAR, (-0.5, 0.1, 0.0), 0.0, (0.0, 0.0, 0.0), 1.0)  # would be beyond the target: the target itself
    assert float(near.rho) == pytest.approx(float(navigation(-0.5, 0.1, 0.0, 0.0, 0.0, 0.0).rho))
    off = carrot(SCALAR, (-3.0, 0.5, 0.0), 0.0, (0.0, 0.0, 0.0), 0.0)  # 0: no carrot, the target itself
    assert float(off.rho) == pytest.approx(math.hypot(3.0, 0.5))
