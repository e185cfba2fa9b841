"""The time-optimal floor (``sim.time_optimal``) and ``forkfleet floor``: real IPOPT solves through CasADi."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim.time_limit import time_limit
from sim.time_optimal import Arrival, TruckLimits, fastest_arrival, in_goal_frame, integrate
from tools import floor

casadi = pytest.importorskip("casadi", reason="the floor extra (CasADi) is not installed")

LIMITS = TruckLimits()


def t_star(start: tuple[float, float, float]) -> float:
    return float(time_limit(np.array([start]), (0.0, 0.0, 0.0), LIMITS.wheelbase, LIMITS.v_max)[0])


def within_limits(arrival: Arrival, limits: TruckLimits) -> None:
    v, delta, rate = arrival.states[3], arrival.states[4], arrival.states[5]
    accel = arrival.controls[0]
    tol = 1e-6
    assert np.all(np.abs(v) <= limits.v_max + tol)
    assert np.all(np.abs(delta) <= limits.steer_max + tol)
    assert np.all(np.abs(rate) <= limits.steer_rate + tol)
    assert np.all(np.abs(arrival.controls[1]) <= limits.steer_accel + tol)
    speeding_up = accel * v[:-1] > 0
    assert np.all(np.abs(accel[speeding_up]) <= limits.accel + 0.01), "speeds up no harder than the drive can"
    assert np.all(np.abs(accel) <= limits.braking + tol)
    assert arrival.states[3, 0] == pytest.approx(0.0, abs=1e-9)
    assert arrival.states[3, -1] == pytest.approx(0.0, abs=1e-6)


def test_straight_in_the_floor_is_t_star() -> None:
    """Facing the goal 3 m behind it, nothing is left out: the floor is the bang-bang time itself."""
    start = (-3.0, 0.0, 0.0)
    arrival = fastest_arrival(start, intervals=30)
    assert arrival is not None
    assert arrival.time == pytest.approx(t_star(start), rel=0.02)  # 4.5 s
    assert arrival.reverses == 0 and float(np.max(arrival.states[3])) == pytest.approx(1.0, abs=0.01)
    within_limits(arrival, LIMITS)


def test_beside_the_goal_it_takes_far_longer_than_t_star_and_the_answer_stands_on_its_own() -> None:
    """0.4 m beside the goal and parallel to it: T* is 1.55 s, but the truck must turn out and back with a wheel
    that slews at 1.2 rad/s. The controls, integrated again without the solver, still end at the goal; the same
    controls played faster do not (so the check can fail)."""
    start = (0.0, 0.4, 0.0)
    arrival = fastest_arrival(start, intervals=40)
    assert arrival is not None
    assert arrival.time > 2.5 * t_star(start)
    within_limits(arrival, LIMITS)
    end = integrate(start, arrival, LIMITS)
    assert math.hypot(end[0], end[1]) < 0.002 and abs(end[2]) < 0.002 and abs(end[3]) < 1e-3
    rushed = integrate(start, replace(arrival, time=0.9 * arrival.time), LIMITS)
    assert math.hypot(rushed[0], rushed[1]) > 0.01


def test_the_goal_frame_does_not_change_the_answer() -> None:
    goal = (2.0, -1.0, 0.7)
    local = (-1.5, 0.5, 0.4)
    c, s = math.cos(goal[2]), math.sin(goal[2])
    world = (goal[0] + c * local[0] - s * local[1], goal[1] + s * local[0] + c * local[1], goal[2] + local[2])
    assert in_goal_frame(world, goal) == pytest.approx(local)
    there, here = fastest_arrival(world, goal, intervals=30), fastest_arrival(local, intervals=30)
    assert there is not None and here is not None
    assert there.time == pytest.approx(here.time, rel=1e-3)


def test_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="steer_max"):
        TruckLimits(steer_max=math.pi / 2)
    with pytest.raises(ValueError, match="accel"):
        TruckLimits(accel=0.0)
    with pytest.raises(ValueError, match="intervals"):
        fastest_arrival((1.0, 0.0, 0.0), intervals=2)


def test_floor_command_on_the_paper_experiment(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The paper's start: the floor a little above T*, the robust controller's own run against both."""
    out = tmp_path / "floor.json"
    argv = ["--scenario", "paper-experiment", "--controller", "robust", "--intervals", "30", "--json", str(out)]
    code = floor.main(argv)
    assert code == 0
    text = capsys.readouterr().out
    assert "time-optimal floor over T*" in text and "robust over the floor" in text
    summary = json.loads(out.read_text())
    (row,) = summary["rows"]
    assert row["start"] == pytest.approx([-5.47, 2.19, -1.414])
    assert 1.0 <= row["floor"] / row["t_star"] < 1.2
    assert row["controller"] is not None and row["controller"] > row["floor"]
    assert summary["overall"]["controller/floor"]["median"] == pytest.approx(row["controller"] / row["floor"])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "ring", "--every", "0"], "must be"),
        (["--scenario", "nowhere"], "invalid choice"),
    ],
)
def test_floor_bad_arguments(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as info:
        floor.main(argv)
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_floor_refuses_too_few_intervals(capsys: pytest.CaptureFixture[str]) -> None:
    assert floor.main(["--scenario", "ring", "--intervals", "3"]) == 2
    assert "--intervals must be at least 4" in capsys.readouterr().err


def test_a_run_that_never_arrived_is_infinitely_slow_not_nan() -> None:
    rows = [{"controller": t, "floor": 2.0} for t in (None, 4.0, 6.0, 8.0, None)]
    ratios = floor._ratios(rows, "controller", "floor")
    assert ratios == {"starts": 5, "not_arrived": 2, "median": 4.0, "p90": math.inf, "worst": math.inf}
    assert "2 never arrived" in floor._text(ratios)
