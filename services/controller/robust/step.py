"""One sample of the robust controller: the pose filtered, the command built from the manoeuvres, the phase
advanced, the actuators respected (see ``services.controller.robust``)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from services.common.numeric import SCALAR, Flag, Ops, Real, backend
from services.controller.command import Command, Goal2D, Odometry, Pose
from services.controller.law import Navigation, lyapunov_global, lyapunov_local, navigation, steer_global, steer_local
from services.controller.modes import Mode
from services.controller.params import ControlParams, Gains, RobustOptions
from services.controller.robust.curve import CurveLeg, curve_leg
from services.controller.robust.direction import choose_direction
from services.controller.robust.estimator import filter_pose
from services.controller.robust.manoeuvres import (
    Corridor,
    StagingLeg,
    carrot,
    corridor,
    frame_speed,
    in_goal_corridor,
    pivot,
    staging_leg,
    staging_pose,
)
from services.controller.robust.phases import Motion, next_phase, settle_band
from services.controller.robust.state import RobustState


def robust_step(
    state: RobustState, pose: Pose, goal: Goal2D, params: ControlParams, dt: float, odometry: Odometry | None = None
) -> tuple[RobustState, Command]:
    """One control sample; ``odometry`` (wheel speed, steering angle) feeds the filter, else the last command."""
    gains, options = params.gains, params.robust
    xp = backend(*pose)
    odo = odometry if odometry is not None else (state.last_v, state.last_delta)
    ex, ey, et, samples = filter_pose(xp, state, pose, odo, gains, options, dt)
    estimate = (ex, ey, et)
    drive = _drive(xp, state, estimate, (goal.x, goal.y, goal.theta), odo[1], gains, options)
    phases = next_phase(xp, state, drive.motion, settle_band(options, goal.tolerance), gains, options, dt)

    # Settled: the drive law (11), exactly zero below ``hold_deadband_factor`` × the drive deadband (the
    # estimate's wander at rest never starts the drive).
    nav = drive.motion.nav
    hold_v = drive.frame_sign * gains.k_v * nav.rho * xp.cos(nav.alpha)
    hold_v = xp.where(xp.abs(hold_v) >= options.hold_deadband_factor * options.drive_deadband, hold_v, 0.0)
    v = xp.where(phases.settled, hold_v, drive.motion.v)
    # The steering: held whenever the truck stands (a pivot and its unwinding turn it standing), else slew-limited.
    hold = ((v == 0.0) | phases.settled) & xp.logical_not(drive.motion.turning)
    step = options.steer_rate * dt
    delta = xp.where(hold, state.last_delta, xp.clip(drive.delta, state.last_delta - step, state.last_delta + step))

    new_state = RobustState(
        phase=phases.phase,
        reason=phases.reason,
        reverse=drive.motion.reverse,
        est_x=ex,
        est_y=ey,
        est_theta=et,
        est_ok=state.est_ok | True,  # every element has an estimate now
        est_samples=samples,
        last_v=v,
        last_delta=delta,
        odometry_v=odo[0],
        odometry_delta=odo[1],
        settle_time=phases.settle_time,
        stopped_time=phases.stopped_time,
        phase_time=phases.phase_time,
        staging_side=phases.staging_side,
        staging_distance=phases.staging_distance,
        reapproaches=phases.reapproaches,
        pivot=drive.pivot,
        unwind=drive.unwind,
        curve=phases.curve,
        curve_reverse=phases.curve_reverse,
    )
    to_goal = drive.motion.to_goal
    command = Command(
        v=v,
        delta=delta,
        mode=phases.phase,
        nav=to_goal,
        V_g=lyapunov_global(to_goal, gains),
        V_l=lyapunov_local(to_goal),
        reason=phases.reason,
        estimate=estimate,
    )
    return new_state, command


class Drive(NamedTuple):
    motion: Motion
    delta: Real
    frame_sign: Real
    pivot: Flag
    unwind: Flag


def _drive(
    xp: Ops, state: RobustState, estimate: Pose, goal: Pose, wheel_angle: Real, gains: Gains, options: RobustOptions
) -> Drive:
    """The command before the phase logic: target (goal or staging pose) and direction, the approach or the
    corridor, the staging leg, the pivot, and the speed scaled by how far the wheel is from its angle."""
    ex, ey, et = estimate
    gx, gy, gt = goal
    staging, was_local = state.phase == Mode.STAGING, state.phase == Mode.LOCAL
    sx, sy, st = staging_pose(xp, goal, state.staging_side, state.staging_distance)
    target = (xp.where(staging, sx, gx), xp.where(staging, sy, gy), xp.where(staging, st, gt))
    tx, ty, tt = target

    reverse, nav, forward = choose_direction(xp, state.reverse, estimate, target, gains, options)
    frame_theta = xp.where(reverse, et + math.pi, et)
    frame_goal = xp.where(reverse, tt + math.pi, tt)
    # One truck on its way to the goal: the target is the goal, so the forward frame's variables are to_goal's.
    one = xp is SCALAR
    to_goal = forward if one and not staging else navigation(ex, ey, et, gx, gy, gt)
    lane = corridor(xp, nav, was_local, staging, gains, options)
    last_sign = xp.where(state.last_v * xp.where(reverse, -1.0, 1.0) < 0.0, -1.0, 1.0)
    nav_c = carrot(xp, estimate, frame_theta, (tx, ty, frame_goal), options.carrot_distance)
    # One truck: only what is in force is computed (``where`` evaluates both sides); a batch computes all.
    v_frame: Real
    delta_frame: Real
    if one and staging:
        v_frame, delta_frame = 0.0, 0.0  # the staging leg's below
    else:
        v_frame, delta_frame = _lane_command(xp, lane, nav, nav_c, last_sign, gains, options)
    on_curve: Flag
    if one and not staging:
        leg, on_curve, bend = NO_LEG, False, NO_CURVE
    else:
        leg = staging_leg(xp, estimate, (sx, sy, st), gt, state.reverse, staging, gains, options)
        if np.any(staging & state.curve):
            stop_there = (state.staging_side < 0.0) != state.curve_reverse  # the direction changes there
            bend = curve_leg(
                xp, estimate, (sx, sy, st), state.curve_reverse, stop_there, state.staging_distance, gains, options
            )
            on_curve = staging & state.curve & bend.active
        else:
            bend, on_curve = NO_CURVE, staging & False
    reverse = xp.where(staging, xp.where(on_curve, state.curve_reverse, leg.reverse), reverse)
    frame_sign = xp.where(reverse, -1.0, 1.0)
    v_frame = xp.where(staging, xp.where(on_curve, bend.v, leg.v), v_frame)
    delta_frame = xp.where(staging, xp.where(on_curve, bend.delta, leg.delta), delta_frame)
    pivot_enter = xp.where(leg.aligning, options.staging_heading, options.pivot_enter_staging)
    turn = pivot(
        xp,
        turn_error=xp.where(staging, leg.turn_error, nav_c.alpha),
        enter=xp.where(staging, pivot_enter, options.pivot_enter),
        leave=xp.where(staging, options.pivot_exit_staging, options.pivot_exit),
        was_pivot=state.pivot,
        was_unwind=state.unwind,
        allowed=xp.logical_not(lane.local) & xp.logical_not(on_curve),
        wheel=frame_sign * wheel_angle,
        v=v_frame,
        delta=delta_frame,
        gains=gains,
        options=options,
    )
    aligned = leg.aligning & xp.logical_not(turn.active) & (xp.abs(leg.align_error) < options.staging_heading)
    # Steering-rate awareness: while the wheel is far from the angle the law asks for, drive slower (the steering
    # motor turns at a limited rate; at full speed the truck would swing through its heading meanwhile).
    steer_gap = xp.abs(turn.delta - frame_sign * wheel_angle)
    scale = xp.clip(1.0 - steer_gap / options.steer_gap_band, options.steer_gap_floor, 1.0)
    v_frame = xp.where(turn.active, turn.v, turn.v * scale)
    # Skipping the staging pose means something only while staging.
    skip: Flag = (
        False
        if one and not staging
        else in_goal_corridor(
            xp, estimate, goal, state.staging_side < 0.0, options.staging_skip_share * state.staging_distance, options
        )
    )
    motion = Motion(
        to_goal=to_goal,
        nav=nav,
        local=lane.local,
        reverse=reverse,
        v=frame_sign * v_frame,
        turning=turn.active | turn.unwind,
        aligned=aligned,
        skip_staging=skip,
        on_curve=on_curve,
        pose=estimate,
        goal=goal,
    )
    return Drive(motion, frame_sign * turn.delta, frame_sign, turn.active, turn.unwind)


NO_LEG = StagingLeg(reverse=False, v=0.0, delta=0.0, turn_error=0.0, aligning=False, align_error=0.0)
"""What the staging leg gives a truck that is not staging (its values are not used then) ..."""
NO_CURVE = CurveLeg(active=False, v=0.0, delta=0.0)
"""... and the curved approach."""


def _lane_command(
    xp: Ops, lane: Corridor, nav: Navigation, nav_c: Navigation, last_sign: Real, gains: Gains, options: RobustOptions
) -> tuple[Real, Real]:
    """Speed and steering in the frame of travel: in the corridor the local law (25) on the heading error towards
    the axis, else the global law (13) to the carrot."""
    if xp is SCALAR:
        if lane.local:
            v = frame_speed(xp, nav.rho, nav.alpha, lane.nav_axis.theta_e, True, last_sign, gains, options)
            delta = steer_local(lane.nav_axis, v, gains)
        else:
            v = frame_speed(xp, nav.rho, nav_c.alpha, nav.theta_e, False, last_sign, gains, options)
            delta = steer_global(nav_c, v, gains)
    else:
        v = xp.where(
            lane.local,
            frame_speed(xp, nav.rho, nav.alpha, lane.nav_axis.theta_e, lane.local, last_sign, gains, options),
            frame_speed(xp, nav.rho, nav_c.alpha, nav.theta_e, lane.local, last_sign, gains, options),
        )
        delta = xp.where(lane.local, steer_local(lane.nav_axis, v, gains), steer_global(nav_c, v, gains))
    return v, xp.clip(delta, -gains.delta_max, gains.delta_max)
