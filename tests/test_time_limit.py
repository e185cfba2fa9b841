"""The physical lower bound on time to goal (``sim.time_limit``): the bang–bang profile's two shapes, the wheel
path of a turn on the spot, and the issue's own figure for one."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from sim.motors import MotorLimits
from sim.time_limit import rest_to_rest_time, time_limit, wheel_path


def test_a_long_path_cruises_and_a_short_one_is_triangular() -> None:
    # 0.5 m/s² up, 1 m/s² braking, 1 m/s: top speed is reached after 1 + 0.5 m.
    long, short = rest_to_rest_time([4.0, 0.75], 0.5, 1.0, 1.0)
    assert long == pytest.approx(4.0 + 1.0 + 0.5)
    peak = math.sqrt(2 * 0.75 * 0.5 * 1.0 / 1.5)  # 0.707 m/s, never 1 m/s
    assert short == pytest.approx(peak / 0.5 + peak / 1.0)
    at_reach = rest_to_rest_time([1.5], 0.5, 1.0, 1.0)[0]
    assert at_reach == pytest.approx(1.0 / 0.5 + 1.0 / 1.0)  # both shapes meet where top speed is just reached
    assert rest_to_rest_time([0.0], 0.5, 1.0, 1.0)[0] == 0.0


def test_a_turn_on_the_spot_costs_the_wheel_its_arc() -> None:
    assert wheel_path(0.0, math.pi, 1.2)[()] == pytest.approx(1.2 * math.pi)
    assert wheel_path(3.0, 2 * math.pi - 0.1, 1.0)[()] == pytest.approx(math.hypot(3.0, 0.1))  # wrapped
    limits = MotorLimits()
    t = time_limit([(0.0, 0.0, math.pi), (3.0, 4.0, 0.0)], (0.0, 0.0, 0.0), 1.2, 1.0, limits)
    a, b, v = limits.drive_accel, limits.drive_decel, 1.0  # the speed allowed, below the motor's top speed
    assert t[1] == pytest.approx(5.0 / v + v / (2 * a) + v / (2 * b))
    assert 5.2 < t[0] < 5.4  # the 5.3 s for (0, 0, π) with the paper's truck
    assert t[0] < time_limit([(0.0, 0.0, math.pi)], (0.0, 0.0, 0.0), 1.5, 1.0, limits)[0]  # a longer wheelbase
    faster = time_limit([(3.0, 4.0, 0.0)], (0.0, 0.0, 0.0), 1.2, 9.0, limits)[0]  # capped at the motor's top
    top = limits.drive_speed_max
    assert faster == pytest.approx(5.0 / top + top / (2 * a) + top / (2 * b))


def test_bad_limits_and_paths_are_refused() -> None:
    with pytest.raises(ValueError, match="limits"):
        rest_to_rest_time([1.0], 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="path"):
        rest_to_rest_time([-1.0], 0.5, 1.0, 1.0)
    with pytest.raises(ValueError, match="path"):
        rest_to_rest_time([math.nan], 0.5, 1.0, 1.0)


def test_montecarlo_reports_every_run_slower_than_its_limit(capsys: pytest.CaptureFixture[str]) -> None:
    """No simulated run can beat T* (a T* computed too long would show here), and the bands hold every run."""
    from sim.closed_loop import simulate_batch
    from sim.scenarios import scenario
    from tools import cli
    from tools.montecarlo import time_to_limit

    base = scenario("ring")
    ring = replace(base, params=replace(base.params, controller="robust"))
    batch = simulate_batch(ring, 24, seed=2)
    limit = time_limit(batch.starts, ring.goal, ring.params.gains.l, ring.params.gains.v_max, ring.motors)
    arrived = np.isfinite(batch.metrics["time_to_goal"])
    assert arrived.all() and np.all(batch.metrics["time_to_goal"] > limit)
    summary = time_to_limit(batch)
    assert summary["ratio"]["median"] > 1.0 and summary["ratio"]["worst"] >= summary["ratio"]["p90"]
    assert sum(band["runs"] for band in summary["by_distance"].values()) == 24
    assert cli.main(["montecarlo", "--scenario", "ring", "--controller", "robust", "--runs", "12", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)["time_to_limit"]
    assert printed["ratio"]["median"] > 1.0 and printed["by_distance"]


def test_the_close_range_set_is_within_reach_and_every_heading() -> None:
    from sim.scenarios import CLOSE_DISTANCES, close_starts, scenario

    starts = np.array(close_starts())
    distance = np.hypot(starts[:, 0], starts[:, 1])
    assert distance.max() == pytest.approx(max(CLOSE_DISTANCES)) and len(starts) == 3 * 12 * 12 + 11
    assert not np.any((distance < 1e-9) & (np.abs(starts[:, 2]) < 1e-9)), "no run starts at the goal itself"
    assert len({round(h, 6) for h in starts[:, 2]}) == 12  # every heading of the ring, a turn on the spot among them
    assert scenario("close-range").tolerance == scenario("ring").tolerance
