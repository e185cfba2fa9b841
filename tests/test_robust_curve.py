"""The robust controller's curved approach (``services.controller.robust.curve``): the curve, its price, the
choice at a re-approach, and the closed loop against rotate–translate–rotate."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from services.common.numeric import ARRAY, SCALAR
from services.controller.modes import Mode
from services.controller.params import ControlParams, gain_set
from services.controller.robust import robust_initial_state
from services.controller.robust.curve import choose_curve, curve, curve_leg
from sim.closed_loop import simulate
from sim.scenarios import scenario
from sim.time_limit import time_limit

EXP = gain_set("paper-experiment")
OPTIONS = ControlParams(controller="robust", gains=EXP).robust
GOAL = (0.0, 0.0, 0.0)


def test_a_curve_straight_ahead_is_the_chord_and_steers_straight() -> None:
    planned = curve(SCALAR, (-2.0, 0.0), 0.0, (0.0, 0.0), 0.0, EXP, OPTIONS)
    assert planned.gentle
    assert float(planned.wheel_path) == pytest.approx(2.0, abs=1e-9)
    ax, ay = planned.lookahead
    assert float(ay) == pytest.approx(0.0, abs=1e-12) and -2.0 < float(ax) < 0.0
    leg = curve_leg(SCALAR, (-2.0, 0.0, 0.0), (0.0, 0.0, 0.0), False, True, 0.0, EXP, OPTIONS)
    assert leg.active and float(leg.delta) == pytest.approx(0.0, abs=1e-12)
    assert float(leg.v) == pytest.approx(min(1.0, math.sqrt(2 * OPTIONS.braking * 2.0)))


def test_a_sideways_curve_costs_its_turning_in_wheel_path_and_steers_towards_the_side() -> None:
    planned = curve(SCALAR, (-2.0, 1.0), 0.0, (0.0, 0.0), 0.0, EXP, OPTIONS)
    assert planned.gentle
    chord = math.hypot(2.0, 1.0)
    assert float(planned.wheel_path) > chord  # the heading turns out and back: l·Δφ on top of the distance
    # The target is to the right (y < 0): θ̇ = −v sin δ / l < 0 needs δ > 0.
    leg = curve_leg(SCALAR, (-2.0, 1.0, 0.0), (0.0, 0.0, 0.0), False, True, 0.0, EXP, OPTIONS)
    assert leg.active and float(leg.delta) > 0.0


def test_a_target_behind_the_truck_is_no_gentle_curve_and_the_staging_leg_keeps_it() -> None:
    planned = curve(SCALAR, (1.0, 0.0), 0.0, (0.0, 0.0), 0.0, EXP, OPTIONS)
    assert not planned.gentle
    leg = curve_leg(SCALAR, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), False, True, 0.0, EXP, OPTIONS)
    assert not leg.active
    # Driven in reverse, the same target is a straight line.
    assert curve_leg(SCALAR, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, True, 0.0, EXP, OPTIONS).active


def test_near_the_staging_pose_the_curve_hands_over_to_the_staging_leg() -> None:
    leg = curve_leg(SCALAR, (-0.1, 0.0, 0.0), (0.0, 0.0, 0.0), False, True, 0.0, EXP, OPTIONS)
    assert not leg.active  # within staging_align_radius: the leg aligns the heading there


def test_the_choice_takes_the_quickest_curve_and_none_when_none_is_gentle() -> None:
    # Abeam of the goal, parallel to it: forwards to a staging pose in front of the goal (then in reverse into
    # it) or in reverse to one behind it (then forwards) cost the same; one of them is taken.
    choice = choose_curve(SCALAR, (0.0, 1.0, 0.0), GOAL, 1.5, EXP, OPTIONS)
    assert choice.found
    assert (float(choice.side), bool(choice.reverse)) in ((-1.0, False), (1.0, True))
    # Well behind the goal, heading for it: forwards to the staging pose behind it, no change of direction.
    choice = choose_curve(SCALAR, (-4.0, 1.0, 0.0), GOAL, 1.5, EXP, OPTIONS)
    assert choice.found and float(choice.side) == 1.0 and not choice.reverse
    # Curves off: nothing is found.
    off = replace(OPTIONS, curve_curvature_max=0.0)
    assert not choose_curve(SCALAR, (-4.0, 1.0, 0.0), GOAL, 1.5, EXP, off).found


def test_the_choice_is_the_same_on_arrays() -> None:
    poses = [(0.0, 1.0, 0.0), (-4.0, 1.0, 0.0), (2.0, 2.0, math.pi / 2), (0.3, 0.0, math.pi)]
    columns = tuple(np.array(c) for c in zip(*poses, strict=True))
    batch = choose_curve(ARRAY, columns, GOAL, 1.5, EXP, OPTIONS)  # type: ignore[arg-type]
    for i, pose in enumerate(poses):
        one = choose_curve(SCALAR, pose, GOAL, 1.5, EXP, OPTIONS)
        assert bool(batch.found[i]) == bool(one.found)  # type: ignore[index]
        if one.found:
            assert float(batch.side[i]) == float(one.side) and bool(batch.reverse[i]) == bool(one.reverse)  # type: ignore[index]


def _run(start: tuple[float, float, float], curves: bool):  # type: ignore[no-untyped-def]
    s = scenario("ring")
    robust = s.params.robust if curves else replace(s.params.robust, curve_curvature_max=0.0)
    s = replace(s, params=replace(s.params, controller="robust", robust=robust))
    result = simulate(s, seed=0, start=start)
    limit = float(time_limit(np.array([start]), s.goal, s.params.gains.l, s.params.gains.v_max, s.motors)[0])
    return result, limit


@pytest.mark.parametrize("start", [(-2.12, 2.12, 0.0), (0.0, 3.0, math.pi / 2)])
def test_the_curve_arrives_sooner_than_rotate_translate_rotate_at_the_same_precision(
    start: tuple[float, float, float],
) -> None:
    curved, limit = _run(start, curves=True)
    straight, _ = _run(start, curves=False)
    for run in (curved, straight):
        summary = run.summary()
        assert summary["converged"] and summary["speed_tail_max"] == 0.0, summary
    staging = curved.trajectory["mode"] == Mode.STAGING
    assert staging.any()  # it did go via a staging pose ...
    # ... driving while the heading turned: no standing turn of the wheel on the way (a pivot stands to turn it)
    v, mode = curved.trajectory["v_wheel"], curved.trajectory["mode"]
    first_local = int(np.flatnonzero(mode == Mode.LOCAL)[0])
    standing = np.abs(v[1:first_local]) < 1e-3
    assert standing.sum() * 0.1 < 0.5
    ttg_curved, ttg_straight = curved.summary()["time_to_goal"], straight.summary()["time_to_goal"]
    assert limit < ttg_curved < ttg_straight, (ttg_curved, ttg_straight, limit)


def test_a_re_approach_starts_the_curve_and_the_state_remembers_its_frame() -> None:
    from services.controller.command import Goal2D
    from services.controller.robust import robust_step

    params = ControlParams(controller="robust", gains=EXP)
    state, _ = robust_step(robust_initial_state(), (-2.12, 2.12, 0.0), Goal2D(*GOAL), params, 0.1, (0.0, 0.0))
    assert int(state.phase) == Mode.STAGING and state.curve
    expected = choose_curve(SCALAR, (-2.12, 2.12, 0.0), GOAL, OPTIONS.staging_distance, EXP, OPTIONS)
    assert float(state.staging_side) == float(expected.side) and bool(state.curve_reverse) == bool(expected.reverse)
