"""The ``robust`` controller: the paper's hybrid law wrapped in what a truck needs to arrive from any start pose.

Pure functions of the measurement and the controller's memory (:class:`RobustState`), on floats or on numpy
arrays (a batch of trucks). Each sample:

1. **Pose estimate** (``estimator``): odometry prediction corrected by the measurement; the law runs on it.
2. **Target and direction.** The goal, or the staging pose on its axis. A reversing truck is the same kinematics
   with θ + π, −v and −δ; the law runs on the frame that makes the target cheaper (k_φ φ² + α²), with hysteresis,
   never switching close to the target.
3. **Approach.** The global law (13) steering to a carrot on the goal's axis, with the speed (11) floored at
   k ρ ``abeam_share`` (no stall at α = ±π/2), at most √(2 a ρ), and a pivot when the target is behind.
4. **Corridor** (``manoeuvres.corridor``): on the goal's axis, the local law (25) on the heading error towards
   the axis; inside the paper's Ω_l, (25) exactly. The speed stays above the motor deadband until the goal is
   within ``stop_distance`` along the heading, where it is exactly zero.
5. **Staging leg**: rotate, translate, rotate to the staging pose, then the corridor. Taken when the start is off
   the goal's approach cone, when the truck reaches the goal's position with its heading off, or stops at the
   goal outside the tolerance (a short ``trim`` move when only a small heading error is left).
6. **Settled** after ``dwell`` inside half the goal's tolerance: the drive law (11), exactly zero below twice the
   motor deadband (a truck on its brake stands; one pushed by a constant speed error is held against it, as the
   paper's hybrid holds it), steering held; it resumes only beyond ``release`` × that band.
7. **Actuators**: slower while the wheel is far from the angle asked for, the steering command slew-limited, the
   steering held whenever the truck stands (except to turn the wheel for a pivot).

Every phase change carries its reason (``REASONS``), published in ``ControllerState``.
"""

from __future__ import annotations

import numpy as np

from services.controller.estimator import filter_pose
from services.controller.law import Goal2D, choose_reverse, navigation, steer_global, steer_local
from services.controller.manoeuvres import (
    carrot,
    corridor,
    frame_navigation,
    frame_speed,
    in_goal_corridor,
    pivot,
    staging_leg,
    staging_pose,
)
from services.controller.params import ControlParams
from services.controller.robust_state import (
    PHASE_APPROACH,
    PHASE_LOCAL,
    PHASE_SETTLED,
    PHASE_STAGING,
    REASON_ARRIVED,
    REASON_DISTURBED,
    REASON_ENTERED_LOCAL,
    REASON_HEADING_AT_GOAL,
    REASON_LEFT_LOCAL,
    REASON_OFF_AXIS,
    REASON_ON_STAGING,
    REASON_STAGING_TIMEOUT,
    REASON_STOPPED_OFF_TOLERANCE,
    REASON_TRIM,
    Array,
    RobustOutput,
    RobustState,
    robust_initial_state,
    where,
)

__all__ = ["RobustOutput", "RobustState", "robust_initial_state", "robust_update"]


def robust_update(
    state: RobustState,
    x: Array,
    y: Array,
    theta: Array,
    goal: tuple[Array, Array, Array],
    params: ControlParams,
    dt: float,
    odometry: tuple[Array, Array] | None = None,
    tolerance: tuple[float, float] | None = None,
) -> tuple[RobustState, RobustOutput]:
    """One sample of the robust controller (see the module docstring); ``tolerance`` is the goal's (m, rad)."""
    gains, options = params.gains, params.robust
    settle_p, settle_h = options.settle_position, options.settle_heading
    if tolerance is not None:
        settle_p, settle_h = 0.5 * tolerance[0], 0.5 * tolerance[1]
    odo = odometry if odometry is not None else (state.last_v, state.last_delta)
    ex, ey, et, samples = filter_pose(state, x, y, theta, odo, gains, options, dt)
    gx, gy, gt = goal
    phase = np.asarray(state.phase)
    staging = phase == PHASE_STAGING
    was_local = phase == PHASE_LOCAL
    settled_before = phase == PHASE_SETTLED
    sx, sy, st = staging_pose(gx, gy, gt, state.staging_side, state.staging_distance)
    tx, ty, tt = where(staging, sx, gx), where(staging, sy, gy), where(staging, st, gt)

    # -- the command ---------------------------------------------------------------------------------------------
    reverse = choose_reverse(state.reverse, ex, ey, et, Goal2D(tx, ty, tt), gains)
    frame_theta = where(reverse, et + np.pi, et)
    frame_goal = where(reverse, tt + np.pi, tt)
    nav = frame_navigation(ex, ey, et, (tx, ty, tt), reverse)
    to_goal = navigation(ex, ey, et, gx, gy, gt)
    lane = corridor(nav, was_local, staging, gains, options)
    local = lane.local
    last_sign = where(np.multiply(state.last_v, where(reverse, -1.0, 1.0)) < 0.0, -1.0, 1.0)
    nav_c = carrot(ex, ey, frame_theta, (tx, ty, frame_goal), options.carrot_distance)
    v_frame = where(
        local,
        frame_speed(nav.rho, nav.alpha, lane.nav_axis.theta_e, local, last_sign, gains, options),
        frame_speed(nav.rho, nav_c.alpha, nav.theta_e, local, last_sign, gains, options),
    )
    delta_frame = where(local, steer_local(lane.nav_axis, v_frame, gains), steer_global(nav_c, v_frame, gains))
    delta_frame = np.clip(delta_frame, -gains.delta_max, gains.delta_max)

    leg = staging_leg(ex, ey, et, (sx, sy, st), gt, state.reverse, staging, gains, options)
    reverse = where(staging, leg.reverse, reverse)
    frame_sign = where(reverse, -1.0, 1.0)
    v_frame = where(staging, leg.v, v_frame)
    delta_frame = where(staging, leg.delta, delta_frame)
    turn = pivot(
        turn_error=where(staging, leg.turn_error, nav_c.alpha),
        enter=where(
            staging, where(leg.aligning, options.staging_heading, options.pivot_enter_staging), options.pivot_enter
        ),
        leave=where(staging, options.pivot_exit_staging, options.pivot_exit),
        was_pivot=state.pivot,
        was_unwind=state.unwind,
        allowed=~local,
        wheel=frame_sign * np.asarray(odo[1]),
        v=v_frame,
        delta=delta_frame,
        gains=gains,
        options=options,
    )
    v_frame, delta_frame = turn.v, turn.delta
    aligned = leg.aligning & ~turn.active & np.less(np.abs(leg.align_error), options.staging_heading)
    # Steering-rate awareness: while the wheel is far from the angle the law asks for, drive slower (the steering
    # motor turns at a limited rate; at full speed the truck would swing through its heading meanwhile).
    steer_gap = np.abs(delta_frame - frame_sign * np.asarray(odo[1]))
    scale = np.clip(1.0 - steer_gap / options.steer_gap_band, options.steer_gap_floor, 1.0)
    v_frame = where(turn.active, v_frame, v_frame * scale)
    v = frame_sign * v_frame
    delta = frame_sign * delta_frame

    # -- phases ------------------------------------------------------------------------------------------------
    inside = np.less(to_goal.rho, settle_p) & np.less(np.abs(to_goal.theta_e), settle_h)
    outside_release = np.greater(to_goal.rho, options.release * settle_p) | np.greater(
        np.abs(to_goal.theta_e), options.release * settle_h
    )
    settle_time = where(inside & ~staging, np.add(state.settle_time, dt), 0.0)
    stopped = np.equal(v, 0.0) & ~settled_before & ~turn.active & ~turn.unwind
    stopped_time = where(stopped, np.add(state.stopped_time, dt), 0.0)
    phase_time = np.add(state.phase_time, dt)

    new_phase = where(local, PHASE_LOCAL, PHASE_APPROACH)
    reason = where(local & ~was_local & ~settled_before, REASON_ENTERED_LOCAL, state.reason)
    reason = where(~local & was_local, REASON_LEFT_LOCAL, reason)
    side = np.asarray(state.staging_side, dtype=float)
    reapproaches = np.asarray(state.reapproaches)

    # Re-approach via the staging pose: off the approach cone at the start, heading off at the goal's position,
    # or stopped at the goal outside the tolerance (a short trim when only a small heading error is left).
    on_goal_target = ~staging & ~settled_before
    near_goal = np.less(to_goal.rho, options.reapproach_radius)
    heading_bad = on_goal_target & ~local & near_goal
    stuck = on_goal_target & np.greater_equal(stopped_time, options.stop_wait) & ~inside & near_goal
    off_axis = (
        on_goal_target
        & ~local
        & np.greater(to_goal.rho, options.reapproach_radius * 4.0)
        & np.greater(np.abs(np.sin(nav.phi)), np.sin(options.approach_cone))
        & np.equal(reapproaches, 0)
    )
    reapproach = (heading_bad | stuck | off_axis) & np.less(reapproaches, options.max_reapproaches)
    behind_goal = to_goal.rho * np.cos(to_goal.phi + np.pi) <= 0.0  # the truck's side of the goal on its axis
    new_side = where(off_axis, where(behind_goal, 1.0, -1.0), where(reverse, -1.0, 1.0))
    side = where(reapproach, new_side, side)
    lateral = np.abs(to_goal.rho * np.sin(to_goal.phi))
    trim = stuck & np.less(lateral, options.trim_lateral) & np.less(np.abs(to_goal.theta_e), gains.eps_theta)
    distance = where(reapproach, where(trim, options.trim_distance, options.staging_distance), state.staging_distance)
    reapproaches = where(reapproach, reapproaches + 1, reapproaches)
    why = where(heading_bad, REASON_HEADING_AT_GOAL, where(trim, REASON_TRIM, REASON_STOPPED_OFF_TOLERANCE))
    reason = where(reapproach, where(off_axis, REASON_OFF_AXIS, why), reason)
    new_phase = where(reapproach, PHASE_STAGING, new_phase)

    # The staging pose is only a way into the goal's corridor: once in it, approach the goal.
    skip = in_goal_corridor(
        ex, ey, et, (gx, gy, gt), np.less(state.staging_side, 0.0), 0.5 * np.asarray(state.staging_distance), options
    )
    staging_reached = staging & (aligned | skip)
    staging_late = staging & ~staging_reached & np.greater(phase_time, options.staging_timeout)
    new_phase = where(staging & ~staging_reached & ~staging_late, PHASE_STAGING, new_phase)
    reason = where(staging_reached, REASON_ON_STAGING, where(staging_late, REASON_STAGING_TIMEOUT, reason))

    arrive = ~settled_before & np.greater_equal(settle_time, options.dwell)
    disturbed = settled_before & outside_release
    settled = arrive | (settled_before & ~outside_release)
    new_phase = where(settled, PHASE_SETTLED, new_phase)
    reason = where(arrive, REASON_ARRIVED, where(disturbed, REASON_DISTURBED, reason))
    reapproaches = where(disturbed, 0, reapproaches)

    # -- settled, and the steering at rest and in motion ----------------------------------------------------------
    hold_v = frame_sign * gains.k_v * nav.rho * np.cos(nav.alpha)
    # (twice the deadband: the estimate's wander at rest never starts the drive)
    hold_v = where(np.abs(hold_v) >= 2.0 * options.drive_deadband, hold_v, 0.0)
    v = where(settled, hold_v, v)
    hold = (np.equal(v, 0.0) | settled) & ~turn.active & ~turn.unwind  # these turn the wheel standing
    step = options.steer_rate * dt
    delta = where(hold, state.last_delta, np.clip(delta, state.last_delta - step, state.last_delta + step))
    phase_time = where(new_phase != phase, 0.0, phase_time)

    new_state = RobustState(
        phase=new_phase,
        reason=reason,
        reverse=reverse,
        est_x=ex,
        est_y=ey,
        est_theta=et,
        est_ok=np.ones_like(np.asarray(state.est_ok), dtype=bool),
        est_samples=samples,
        last_v=v,
        last_delta=delta,
        odometry_v=np.asarray(odo[0], dtype=float),
        odometry_delta=np.asarray(odo[1], dtype=float),
        settle_time=settle_time,
        stopped_time=stopped_time,
        phase_time=phase_time,
        staging_side=side,
        staging_distance=distance,
        reapproaches=reapproaches,
        pivot=turn.active,
        unwind=turn.unwind,
    )
    output = RobustOutput(
        v=v,
        delta=delta,
        phase=new_phase,
        rho=to_goal.rho,
        phi=to_goal.phi,
        alpha=to_goal.alpha,
        theta_e=to_goal.theta_e,
        estimate=(ex, ey, et),
    )
    return new_state, output
