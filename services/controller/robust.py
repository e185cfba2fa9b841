"""The ``robust`` controller: the paper's hybrid law wrapped in what a truck needs to arrive from any start pose.

Pure functions of the measurement and the controller's memory (:class:`RobustState`), on floats or on numpy
arrays (a batch of trucks). Each sample:

1. **Pose filter.** The NAV200's 8 mm noise is as large as a docking tolerance, so the law runs on an estimate:
   the last estimate moved by the kinematics with the odometry (wheel speed and steering angle, or the last
   command), then pulled towards the measurement by a gain that is larger while moving than at rest (at rest it
   averages). A jump larger than ``filter_reset`` restarts it at the measurement.
2. **Target.** The goal, or while re-approaching the staging pose ``staging_distance`` behind it on its axis.
3. **Direction of travel.** A reversing truck is the same kinematics with θ + π, −v and −δ; the law runs on the
   frame that makes the target cheaper (k_φ φ² + α²), with hysteresis, never switching close to the target.
4. **The hybrid law** (11), (13), (25), (28) on that frame, with two actuator-aware changes to the speed:
   outside Ω_l |v| ≥ k_v ρ ``abeam_share`` (no stall at α = ±π/2: the truck keeps turning towards the goal);
   inside Ω_l the speed is k_v times the distance along the heading but at least ``creep_speed`` (above the
   motor deadband) until that distance is within ``stop_distance``, where it is exactly zero and the steering is
   held. The steering command moves at most ``steer_rate`` per second.
5. **Phases** with the reason of every change: approach (global or local) → settled after ``dwell`` inside the
   settle tolerance (zero speed, steering held; resumes only beyond ``release`` × the tolerance); approach →
   staging when the truck reaches the goal's position with its heading outside Ω_l, or stops at the goal outside
   the tolerance (lateral offset the local law cannot remove); staging → approach once on the staging pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from services.controller.law import (
    Goal2D,
    Navigation,
    choose_reverse,
    navigation,
    steer_global,
    steer_local,
)
from services.controller.params import ControlParams, Gains, RobustOptions

Array = Any
"""A float or a numpy array (one element per truck)."""

PHASE_APPROACH = 0
PHASE_LOCAL = 1
PHASE_SETTLED = 2
PHASE_STAGING = 3

REASON_NONE = 0
REASON_ENTERED_LOCAL = 1
REASON_LEFT_LOCAL = 2
REASON_ARRIVED = 3
REASON_DISTURBED = 4
REASON_HEADING_AT_GOAL = 5
REASON_STOPPED_OFF_TOLERANCE = 6
REASON_ON_STAGING = 7
REASON_STAGING_TIMEOUT = 8
REASON_OFF_AXIS = 9
REASON_TRIM = 10
REASONS = (
    "",
    "entered Ω_l",
    "left Ω_l",
    "inside the settle tolerance for the dwell time: zero speed, steering held",
    "pushed outside the release band: approaching again",
    "at the goal position with the heading outside Ω_l: re-approach from the staging pose",
    "stopped at the goal outside the tolerance: re-approach from the staging pose",
    "on the staging pose: approaching the goal along its axis",
    "staging pose not reached in time: approaching the goal",
    "off the goal's approach cone: going via the staging pose on its axis",
    "stopped at the goal with a small heading error: trimming it over a short move along the axis",
)


@dataclass(frozen=True)
class RobustState:
    """The robust controller's memory between samples."""

    phase: Array = PHASE_APPROACH
    reason: Array = REASON_NONE
    """The reason of the last phase change (index into ``REASONS``)."""
    reverse: Array = False
    est_x: Array = 0.0
    est_y: Array = 0.0
    est_theta: Array = 0.0
    est_ok: Array = False
    est_samples: Array = 0.0
    last_v: Array = 0.0
    last_delta: Array = 0.0
    odometry_v: Array = 0.0
    odometry_delta: Array = 0.0
    """The odometry of the previous sample (the prediction uses the mean over the interval)."""
    settle_time: Array = 0.0
    stopped_time: Array = 0.0
    phase_time: Array = 0.0
    staging_side: Array = 1.0
    """+1: staging pose behind the goal (approach forwards); −1: in front (approach in reverse)."""
    staging_distance: Array = 0.0
    """How far from the goal the current staging pose is, m."""
    reapproaches: Array = 0
    pivot: Array = False
    unwind: Array = False


def robust_initial_state(shape: tuple[int, ...] = ()) -> RobustState:
    if shape == ():
        return RobustState()
    zeros, false = np.zeros(shape), np.zeros(shape, dtype=bool)
    return RobustState(
        phase=np.zeros(shape, dtype=np.int64),
        reason=np.zeros(shape, dtype=np.int64),
        reverse=false,
        est_x=zeros,
        est_y=zeros,
        est_theta=zeros,
        est_ok=false,
        est_samples=zeros,
        last_v=zeros,
        last_delta=zeros,
        odometry_v=zeros,
        odometry_delta=zeros,
        settle_time=zeros,
        stopped_time=zeros,
        phase_time=zeros,
        staging_side=np.ones(shape),
        staging_distance=zeros,
        reapproaches=np.zeros(shape, dtype=np.int64),
        pivot=false,
        unwind=false,
    )


def _where(condition: Array, a: Array, b: Array) -> Array:
    """``np.where``, typed loosely (the batch and the scalar paths share every line)."""
    return np.where(condition, a, b)


def _wrap(angle: Array) -> Array:
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)


def filter_pose(
    state: RobustState,
    x: Array,
    y: Array,
    theta: Array,
    odometry: tuple[Array, Array],
    gains: Gains,
    options: RobustOptions,
    dt: float,
) -> tuple[Array, Array, Array, Array]:
    """The estimate (and the samples in it): prediction with the odometry, corrected by the measurement."""
    v = 0.5 * np.add(odometry[0], state.odometry_v)
    delta = 0.5 * np.add(odometry[1], state.odometry_delta)
    # Kinematics (1)-(3): the wheel's speed v along its own direction; body speed v cos δ, θ̇ = −v sin δ / l.
    turn = -np.asarray(v) * np.sin(delta) / gains.l * dt
    mid = state.est_theta + 0.5 * turn
    forward = np.asarray(v) * np.cos(delta) * dt
    px = state.est_x + forward * np.cos(mid)
    py = state.est_y + forward * np.sin(mid)
    pt = state.est_theta + turn
    ix, iy, it = np.subtract(x, px), np.subtract(y, py), _wrap(np.subtract(theta, pt))
    # A growing window: the gain is 1 / (samples in the estimate), which at rest is the running mean, capped so
    # the estimate keeps following (1 / gain samples while moving, more at rest).
    moving = np.greater(np.abs(v), 1e-6)
    cap = _where(moving, 1.0 / options.filter_gain_moving, 1.0 / options.filter_gain_still)
    jump = np.greater(np.hypot(ix, iy), options.filter_reset) | np.greater(np.abs(it), options.filter_reset)
    restart = ~np.asarray(state.est_ok) | jump
    samples = _where(restart, 1.0, np.minimum(np.add(state.est_samples, 1.0), cap))
    k_p = 1.0 / samples
    k_h = np.maximum(k_p, _where(moving, options.filter_heading_gain_moving, options.filter_heading_gain_still))
    ex = _where(restart, x, px + k_p * ix)
    ey = _where(restart, y, py + k_p * iy)
    et = _wrap(_where(restart, theta, pt + k_h * it))
    return ex, ey, et, samples


@dataclass(frozen=True)
class RobustOutput:
    v: Array
    delta: Array
    phase: Array
    rho: Array
    phi: Array
    alpha: Array
    theta_e: Array
    estimate: tuple[Array, Array, Array]


def staging_pose(
    goal_x: Array, goal_y: Array, goal_theta: Array, side: Array, distance: Array
) -> tuple[Array, Array, Array]:
    """The pose ``distance`` behind the goal on its axis (side +1), or in front of it (side −1)."""
    d = np.multiply(side, distance)
    return np.subtract(goal_x, d * np.cos(goal_theta)), np.subtract(goal_y, d * np.sin(goal_theta)), goal_theta


def _frame_speed(
    rho: Array, alpha: Array, theta_e: Array, local: Array, last_sign: Array, gains: Gains, options: RobustOptions
) -> Array:
    """The speed in the chosen frame: (11) with the stall floor outside Ω_l, the creep and stop band inside."""
    cos_a = np.cos(alpha)
    # Outside Ω_l: (11) with the speed gain, |v| ≥ k ρ share, signed by cos α, keeping the last sign near
    # α = ±π/2 (no dithering), and never faster than the truck can brake within ρ.
    sign_g = _where(np.abs(cos_a) < options.abeam_share, last_sign, _where(cos_a >= 0.0, 1.0, -1.0))
    magnitude_g = np.maximum(
        options.speed_gain * rho * np.maximum(np.abs(cos_a), options.abeam_share), options.creep_speed
    )
    brake_limit = np.sqrt(2.0 * options.braking * rho)
    v_global = sign_g * np.minimum(np.minimum(magnitude_g, brake_limit), gains.v_max)
    # Inside Ω_l: the distance along the heading, above the deadband until the stop band.
    along = rho * cos_a
    # Inside Ω_l the heading converges only while moving (θ̇ = −v sin δ / l): the floor grows with |θ_e| so the
    # local law's rate k_θ / k_v is reachable within the steering stop; zero only when both are done.
    turning_floor = np.abs(theta_e) * gains.k_theta / gains.k_v * gains.l / np.sin(gains.delta_max)
    floor_l = np.maximum(options.creep_speed, np.minimum(turning_floor, options.turning_speed_max))
    # Near the goal a constant-deceleration profile √(2 a d) instead of the exponential k d: the last
    # centimetres take a second, not several (at most ``final_braking``, so the stop stays within the band).
    final = np.sqrt(2.0 * options.final_braking * np.abs(along))
    magnitude_l = np.maximum(np.maximum(options.local_speed_gain * np.abs(along), final), floor_l)
    # ... and never faster than the truck can brake within the distance left.
    magnitude_l = np.minimum(
        magnitude_l, np.maximum(np.sqrt(2.0 * options.braking * np.abs(along)), options.creep_speed)
    )
    magnitude_l = np.minimum(magnitude_l, gains.v_max)
    v_local = _where(np.abs(along) > options.stop_distance, _where(along >= 0.0, 1.0, -1.0) * magnitude_l, 0.0)
    return _where(local, v_local, v_global)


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
    sx, sy, st = staging_pose(gx, gy, gt, state.staging_side, state.staging_distance)
    tx, ty, tt = _where(staging, sx, gx), _where(staging, sy, gy), _where(staging, st, gt)

    reverse = choose_reverse(state.reverse, ex, ey, et, Goal2D(tx, ty, tt), gains)
    frame_theta = _where(reverse, et + np.pi, et)
    frame_goal = _where(reverse, tt + np.pi, tt)
    nav = navigation(ex, ey, frame_theta, tx, ty, frame_goal)
    to_goal = navigation(ex, ey, et, gx, gy, gt)

    was_local = phase == PHASE_LOCAL
    # The local law also runs in a corridor along the target's axis (lateral offset y < ``corridor_lateral``,
    # heading within ``corridor_heading``, the target ahead, closer than ``corridor_length``), on the heading
    # error towards the axis θ_e + atan(k_y y): lateral offset and heading converge together as the truck drives
    # in, and the global law's k_α α / v term, hypersensitive to noise at low speed, is not used near the goal.
    y_frame = -nav.rho * np.sin(nav.phi)
    # The heading error the corridor admits shrinks towards the goal (what is left at 0.1 m cannot be turned out).
    heading_room = np.maximum(options.corridor_heading_min, options.corridor_heading * np.minimum(1.0, nav.rho))
    in_corridor = (
        np.less(nav.rho, options.corridor_length)
        & np.less(np.abs(y_frame), options.corridor_lateral)
        & np.less(np.abs(nav.theta_e), heading_room)
        & (np.greater(np.cos(nav.phi), 0.0) | np.less(nav.rho, gains.eps_p))
    )
    stay_corridor = (
        np.less(nav.rho, options.corridor_length * 1.2)
        & np.less(np.abs(y_frame), options.corridor_lateral * 2.0)
        & np.less(np.abs(nav.theta_e), heading_room * 2.0)
    )
    corridor = _where(was_local, stay_corridor, in_corridor)
    local = corridor & ~staging
    # k_y scheduled with the planned speed (k_y = rate / |v|, at most ``axis_gain_max``): the lateral offset decays at
    # a share of the heading loop's rate k_θ / k_v whatever the speed.
    speed_now = np.clip(
        options.local_speed_gain * nav.rho * np.abs(np.cos(nav.alpha)), options.creep_speed, gains.v_max
    )
    axis_rate = options.axis_rate_share * gains.k_theta / gains.k_v
    k_y = np.minimum(axis_rate / speed_now, options.axis_gain_max)
    # Inside the paper's Ω_l the offset is already small and the heading is what is left: (25) exactly.
    fade = np.clip((nav.rho - 0.5 * gains.eps_p) / (0.5 * gains.eps_p), 0.0, 1.0)
    toward_axis = fade * np.arctan(k_y * y_frame)
    along_sign = _where(np.cos(nav.alpha) >= 0.0, 1.0, -1.0)
    nav_axis = Navigation(nav.rho, nav.phi, nav.alpha, nav.theta_e + along_sign * toward_axis)
    frame_sign = _where(reverse, -1.0, 1.0)
    last_sign = _where(np.multiply(state.last_v, frame_sign) < 0.0, -1.0, 1.0)
    # The global law steers to a carrot on the target's axis, ``carrot_distance`` ahead of the truck's
    # projection on it (never beyond the target): the truck joins the axis before it arrives.
    along_axis = np.cos(frame_goal) * np.subtract(ex, tx) + np.sin(frame_goal) * np.subtract(ey, ty)
    carrot = np.minimum(0.0, along_axis + options.carrot_distance)
    cx = np.add(tx, carrot * np.cos(frame_goal))
    cy = np.add(ty, carrot * np.sin(frame_goal))
    nav_c = navigation(ex, ey, frame_theta, cx, cy, frame_goal)
    v_frame = _frame_speed(nav.rho, nav_c.alpha, nav.theta_e, local, last_sign, gains, options)
    v_local = _frame_speed(nav.rho, nav.alpha, nav_axis.theta_e, local, last_sign, gains, options)
    v_frame = _where(local, v_local, v_frame)
    delta_frame = _where(local, steer_local(nav_axis, v_frame, gains), steer_global(nav_c, v_frame, gains))
    delta_frame = np.clip(delta_frame, -gains.delta_max, gains.delta_max)
    # The staging leg: rotate, translate, rotate (the quick way for a truck that turns nearly on the spot):
    # pivot to face the staging pose (forwards or in reverse, whichever is nearer), drive to it, pivot to the
    # heading of the goal's approach.
    s_bearing = np.arctan2(np.subtract(sy, ey), np.subtract(sx, ex))
    fwd_err, rev_err = _wrap(s_bearing - et), _wrap(s_bearing - et - np.pi)
    margin = 0.5 * np.pi + options.direction_margin
    was_rev = np.asarray(state.reverse, dtype=bool)
    rho_s = np.hypot(np.subtract(sx, ex), np.subtract(sy, ey))
    align_err = _wrap(np.subtract(gt, et))  # the body's heading at the goal is the goal's, either way of travel
    aligning = staging & np.less(rho_s, options.staging_align_radius)
    rev_s = _where(was_rev, np.less(np.abs(rev_err), margin), np.greater(np.abs(fwd_err), margin))
    rev_s = _where(aligning, was_rev, rev_s)  # turning on the spot: keep the frame (no wheel swing across)
    translate_err = _where(rev_s, rev_err, fwd_err)
    v_s = np.minimum(np.minimum(np.sqrt(2.0 * options.braking * rho_s), gains.v_max), options.speed_gain * rho_s)
    v_s = _where(aligning, 0.0, np.maximum(v_s, options.creep_speed))
    delta_s = -np.arctan(2.0 * gains.l * np.sin(translate_err) / np.maximum(rho_s, 0.05))
    reverse = _where(staging, rev_s, reverse)
    frame_sign = _where(reverse, -1.0, 1.0)
    v_frame = _where(staging, v_s, v_frame)
    delta_frame = _where(staging, np.clip(delta_s, -gains.delta_max, gains.delta_max), delta_frame)
    # Pivot at full lock (the body moves at v cos δ ≈ 0.09 v): towards a target behind on the approach, and on
    # the staging leg as above. The wheel turns first, with the truck standing, then drives.
    turn_error = _where(staging, _where(aligning, align_err, translate_err), nav_c.alpha)  # > 0: heading grows
    enter = _where(staging, _where(aligning, options.staging_heading, options.pivot_enter_staging), options.pivot_enter)
    leave = _where(staging, options.pivot_exit_staging, options.pivot_exit)
    was_pivot = np.asarray(state.pivot, dtype=bool)
    pivot = ~local & _where(was_pivot, np.greater(np.abs(turn_error), leave), np.greater(np.abs(turn_error), enter))
    lock = -np.sign(turn_error) * gains.delta_max
    wheel_frame = frame_sign * np.asarray(odo[1])
    locked = np.greater(wheel_frame * np.sign(lock), options.pivot_lock * gains.delta_max)
    # After a pivot the wheel comes back from the lock with the truck standing, before the next leg drives.
    unwind = ~pivot & (was_pivot | np.asarray(state.unwind, dtype=bool))
    unwind = unwind & np.greater(np.abs(wheel_frame - delta_frame), options.unwind_tolerance)
    delta_frame = _where(pivot, lock, delta_frame)
    # The pivot slows as the heading comes round (ω ≈ 0.8 v / l at the lock), so it stops where it should.
    pivot_v = np.clip(options.pivot_gain * np.abs(turn_error), options.creep_speed, options.pivot_speed)
    v_frame = _where(pivot, _where(locked, pivot_v, 0.0), _where(unwind, 0.0, v_frame))
    aligned = aligning & ~pivot & np.less(np.abs(align_err), options.staging_heading)
    # Steering-rate awareness: while the wheel is far from the angle the law asks for, drive slower (the steering
    # motor turns at a limited rate; at full speed the truck would swing through its heading meanwhile).
    steer_gap = np.abs(delta_frame - frame_sign * np.asarray(odo[1]))
    v_frame = _where(
        pivot, v_frame, v_frame * np.clip(1.0 - steer_gap / options.steer_gap_band, options.steer_gap_floor, 1.0)
    )
    v = frame_sign * v_frame
    delta = frame_sign * delta_frame

    # -- phases ------------------------------------------------------------------------------------------------
    settled_before = phase == PHASE_SETTLED
    inside = np.less(to_goal.rho, settle_p) & np.less(np.abs(to_goal.theta_e), settle_h)
    outside_release = np.greater(to_goal.rho, options.release * settle_p) | np.greater(
        np.abs(to_goal.theta_e), options.release * settle_h
    )
    settle_time = _where(inside & ~staging, np.add(state.settle_time, dt), 0.0)
    stopped = np.equal(v, 0.0) & ~settled_before & ~pivot & ~unwind
    stopped_time = _where(stopped, np.add(state.stopped_time, dt), 0.0)
    phase_time = np.add(state.phase_time, dt)

    new_phase = _where(local, PHASE_LOCAL, PHASE_APPROACH)
    reason = _where(local & ~was_local & ~settled_before, REASON_ENTERED_LOCAL, state.reason)
    reason = _where(~local & was_local, REASON_LEFT_LOCAL, reason)
    side = np.asarray(state.staging_side, dtype=float)
    reapproaches = np.asarray(state.reapproaches)

    on_goal_target = ~staging & ~settled_before
    heading_bad = on_goal_target & ~local & np.less(to_goal.rho, options.reapproach_radius)
    stuck = (
        on_goal_target
        & np.greater_equal(stopped_time, options.stop_wait)
        & ~inside
        & np.less(to_goal.rho, options.reapproach_radius)
    )
    goal_frame_x = to_goal.rho * np.cos(to_goal.phi + np.pi)  # the truck's position along the goal's axis
    off_axis = (
        on_goal_target
        & ~local
        & np.greater(to_goal.rho, options.reapproach_radius * 4.0)
        & np.greater(np.abs(np.sin(nav.phi)), np.sin(options.approach_cone))
        & np.equal(reapproaches, 0)
    )
    reapproach = (heading_bad | stuck | off_axis) & np.less(reapproaches, options.max_reapproaches)
    new_side = _where(off_axis, _where(goal_frame_x <= 0.0, 1.0, -1.0), _where(reverse, -1.0, 1.0))
    side = _where(reapproach, new_side, side)
    lateral = np.abs(to_goal.rho * np.sin(to_goal.phi))
    trim = stuck & np.less(lateral, options.trim_lateral) & np.less(np.abs(to_goal.theta_e), gains.eps_theta)
    distance = _where(reapproach, _where(trim, options.trim_distance, options.staging_distance), state.staging_distance)
    reapproaches = _where(reapproach, reapproaches + 1, reapproaches)
    reason = _where(
        reapproach,
        _where(
            off_axis,
            REASON_OFF_AXIS,
            _where(heading_bad, REASON_HEADING_AT_GOAL, _where(trim, REASON_TRIM, REASON_STOPPED_OFF_TOLERANCE)),
        ),
        reason,
    )
    new_phase = _where(reapproach, PHASE_STAGING, new_phase)

    # The staging pose is only a way into the goal's corridor: once in it, approach the goal.
    goal_reverse = np.less(state.staging_side, 0.0)
    nav_g = navigation(
        ex, ey, _where(goal_reverse, et + np.pi, et), gx, gy, _where(goal_reverse, np.add(gt, np.pi), gt)
    )
    y_goal = -nav_g.rho * np.sin(nav_g.phi)
    goal_room = np.maximum(options.corridor_heading_min, options.corridor_heading * np.minimum(1.0, nav_g.rho))
    in_goal_corridor = (
        np.less(nav_g.rho, options.corridor_length)
        & np.greater(nav_g.rho, 0.5 * np.asarray(state.staging_distance))
        & np.less(np.abs(y_goal), options.staging_exit * options.corridor_lateral)
        & np.less(np.abs(nav_g.theta_e), options.staging_exit * goal_room)
        & np.greater(np.cos(nav_g.phi), 0.0)
    )
    staging_reached = staging & (aligned | in_goal_corridor)
    staging_late = staging & ~staging_reached & np.greater(phase_time, options.staging_timeout)
    new_phase = _where(staging & ~staging_reached & ~staging_late, PHASE_STAGING, new_phase)
    reason = _where(staging_reached, REASON_ON_STAGING, _where(staging_late, REASON_STAGING_TIMEOUT, reason))

    arrive = ~settled_before & np.greater_equal(settle_time, options.dwell)
    keep_settled = settled_before & ~outside_release
    disturbed = settled_before & outside_release
    settled = arrive | keep_settled
    new_phase = _where(settled, PHASE_SETTLED, new_phase)
    reason = _where(arrive, REASON_ARRIVED, _where(disturbed, REASON_DISTURBED, reason))
    reapproaches = _where(disturbed, 0, reapproaches)

    # -- actuator awareness: zero speed holds the steering; the steering command is rate limited ----------------
    # Settled: the paper's drive law (11) on the distance along the heading, with the steering held, and exactly
    # zero below the motor's deadband. A truck on its brake gets zero; one pushed by a constant speed error (the
    # paper's section 4.1) is held against it a few millimetres off, as the hybrid holds it.
    hold_v = frame_sign * gains.k_v * nav.rho * np.cos(nav.alpha)
    hold_v = _where(np.abs(hold_v) >= options.drive_deadband, hold_v, 0.0)
    v = _where(settled, hold_v, v)
    hold = (np.equal(v, 0.0) | settled) & ~pivot & ~unwind  # these turn the wheel with the truck standing
    step = options.steer_rate * dt
    delta = _where(hold, state.last_delta, np.clip(delta, state.last_delta - step, state.last_delta + step))
    changed = new_phase != phase
    phase_time = _where(changed, 0.0, phase_time)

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
        settle_time=_where(settled, settle_time, _where(arrive, 0.0, settle_time)),
        stopped_time=stopped_time,
        phase_time=phase_time,
        staging_side=side,
        staging_distance=distance,
        reapproaches=reapproaches,
        pivot=pivot,
        unwind=unwind,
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
