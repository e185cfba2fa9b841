"""The controller's goal lifecycle as pure logic, driven by a simulated truck (no bus): the robust mode's phase
changes come out with their reasons, the odometry reaches its filter, and the goal succeeds."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from schemas import Goal, Pose2D
from services.controller.config import ControllerConfig
from services.controller.goals import GoalTracker
from sim.motors import MotorLimits, MotorState, motors_step
from sim.plant import kinematics_step

NS = 1_000_000_000


def drive(
    tracker: GoalTracker,
    start: tuple[float, float, float],
    seconds: float,
    seed: int = 0,
    speeds: list[float] | None = None,
) -> list[str]:
    """Close the loop at 10 Hz through the motor model with NAV200-level noise; the reasons published (and the
    commanded speeds in ``speeds``)."""
    rng = np.random.default_rng(seed)
    x, y, theta = start
    motors, limits = MotorState(), MotorLimits()
    reasons = []
    for k in range(round(seconds * 10)):
        now = k * NS // 10 + NS
        pose = Pose2D(
            stamp=now,
            x=x + rng.normal(0.0, 0.008),
            y=y + rng.normal(0.0, 0.008),
            theta=math.remainder(theta + rng.normal(0.0, math.radians(0.1)), math.tau),
            quality=100,
            reflectors=6,
            source="sim",
        )
        out, statuses = tracker.on_pose(pose, now, (float(motors.v), float(motors.delta)))
        if speeds is not None:
            speeds.append(out.v)
        if out.reason and (not reasons or reasons[-1] != out.reason):
            reasons.append(out.reason)
        for status in statuses:
            reasons.append(f"status {status.state}")
        for _ in range(10):
            motors = motors_step(motors, out.v, out.delta, limits)
            x, y, theta = (float(v) for v in kinematics_step(x, y, theta, motors.v, motors.delta, 0.01))
    return reasons


def test_a_robust_goal_abeam_goes_via_the_staging_pose_and_succeeds_with_the_reasons_published() -> None:
    tracker = GoalTracker(ControllerConfig(vehicle="f1", controller="robust"))
    goal = Goal(stamp=NS, goal_id="g1", vehicle="f1", x=0.0, y=0.0, theta=0.0, tolerance_position=0.01,
                tolerance_heading=0.005)  # fmt: skip
    reply, _ = tracker.submit(goal, NS)
    assert reply.accepted
    reasons = drive(tracker, (0.0, -3.0, math.pi / 2), 60.0)
    assert any("off the goal's approach cone" in r for r in reasons), reasons
    assert any("on the staging pose" in r for r in reasons), reasons
    assert "status succeeded" in reasons and reasons[-1] == "idle", reasons
    assert tracker.last_pose is not None
    assert math.hypot(tracker.last_pose.x, tracker.last_pose.y) < 0.04  # measured (8 mm noise)


def test_hybrid_mode_changes_still_name_omega_l() -> None:
    tracker = GoalTracker(ControllerConfig(vehicle="f1", controller="hybrid"))
    goal = Goal(stamp=NS, goal_id="g1", vehicle="f1", x=0.0, y=0.0, theta=0.0)
    tracker.submit(goal, NS)
    reasons = drive(tracker, (-3.0, 0.5, 0.0), 40.0)
    assert any("entered Ω_l" in r for r in reasons), reasons


def test_the_hybrid_with_the_settle_option_names_its_settling() -> None:
    from services.controller.params import Options

    config = ControllerConfig(vehicle="f1", controller="hybrid", options=Options(settle=True, settle_position=0.05))
    tracker = GoalTracker(replace(config, success_dwell=30.0))  # keep the goal active while it settles
    tracker.submit(Goal(stamp=NS, goal_id="g1", vehicle="f1", x=0.0, y=0.0, theta=0.0, tolerance_heading=0.1), NS)
    reasons = drive(tracker, (-2.0, 0.0, 0.0), 30.0)
    assert any("local → settled: inside the settle tolerance" in r for r in reasons), reasons


# -- the default controller and the progress check -----------------------------------------------------------
def test_the_default_controller_arrives_from_one_metre_abeam() -> None:
    tracker = GoalTracker(ControllerConfig(vehicle="f2"))  # forklift-2 of `forkfleet up`, the goal 1 m abeam
    assert tracker.config.controller == "robust"
    tracker.submit(Goal(stamp=NS, goal_id="g1", vehicle="f2", x=0.0, y=5.0, theta=0.0), NS)
    reasons = drive(tracker, (0.0, 6.0, 0.0), 60.0)
    assert "status succeeded" in reasons and not any("stalled" in r for r in reasons), reasons


def test_a_goal_that_makes_no_progress_is_aborted_as_stalled() -> None:
    # The paper's hybrid law with the goal abeam: α = ±π/2, so v = k_v ρ cos α = 0 and the truck sits.
    tracker = GoalTracker(ControllerConfig(vehicle="f2", controller="hybrid"))
    tracker.submit(Goal(stamp=NS, goal_id="g1", vehicle="f2", x=0.0, y=5.0, theta=0.0), NS)
    reasons = drive(tracker, (0.0, 6.0, 0.0), 40.0)
    stalled = [r for r in reasons if r.startswith("stalled")]
    assert "status aborted" in reasons and stalled, reasons
    assert stalled[0].startswith("stalled: no progress for 30 s (distance 0.99")
    assert tracker.active is None


def test_progress_and_a_new_manoeuvre_restart_the_stall_clock_and_zero_disables_it() -> None:
    from services.controller.progress import ProgressCheck, ProgressPolicy

    check = ProgressCheck(ProgressPolicy(stall_time=10.0), since=0)
    assert check.update(1.0, 0.5, "global", 0) is None
    assert check.update(0.99, 0.5, "global", 9 * NS) is None  # 1 cm: less than the 2 cm that count
    assert check.update(0.99, 0.5, "global", 11 * NS) is not None  # 11 s since the last progress
    assert check.update(0.97, 0.5, "global", 12 * NS) is None  # 3 cm closer: progress
    assert check.update(0.97, 0.5, "staging", 21 * NS) is None  # another manoeuvre
    assert check.update(0.97, 0.5, "staging", 30 * NS) is None and check.update(0.97, 0.5, "staging", 32 * NS)
    never = ProgressCheck(ProgressPolicy(stall_time=0.0), since=0)
    assert never.update(1.0, 0.5, "global", 0) is None and never.update(1.0, 0.5, "global", 3600 * NS) is None
    config = ControllerConfig.from_dict({"progress": {"stall_time": 12.0}}, "f1")
    assert config.progress.stall_time == 12.0
    try:
        ProgressPolicy(distance=-1.0)
    except ValueError as error:
        assert "progress distance" in str(error)
    else:
        raise AssertionError("a negative distance was accepted")


def test_a_goal_with_its_own_speed_limit_is_driven_below_it() -> None:
    for limit in (None, 0.3):
        tracker = GoalTracker(ControllerConfig(vehicle="f1", controller="robust"))
        goal = Goal(stamp=NS, goal_id="g1", vehicle="f1", x=4.0, y=0.0, theta=0.0, max_speed=limit)
        assert tracker.submit(goal, NS)[0].accepted
        speeds: list[float] = []
        reasons = drive(tracker, (0.0, 0.0, 0.0), 40.0, speeds=speeds)
        assert "status succeeded" in reasons, reasons
        fastest = max(map(abs, speeds))
        assert (fastest <= 0.3 and fastest > 0.29) if limit else fastest > 0.6, (limit, fastest)
