"""The robust controller's manoeuvres, as pure functions on floats or arrays (``xp`` is the backend): the speed
profile, the corridor on the goal's axis where the paper's local law runs, the carrot the global law steers to,
the staging leg (rotate, translate, rotate) and the pivot at full lock.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from services.common.numeric import Flag, Ops, Real, wrap_angle
from services.controller.law import Navigation, navigation
from services.controller.params import Gains, RobustOptions
from services.controller.robust.direction import frame_navigation


def staging_pose(xp: Ops, goal: tuple[Real, Real, Real], side: Real, distance: Real) -> tuple[Real, Real, Real]:
    """The pose ``distance`` behind the goal on its axis (side +1), or in front of it (side −1)."""
    goal_x, goal_y, goal_theta = goal
    d = side * distance
    return goal_x - d * xp.cos(goal_theta), goal_y - d * xp.sin(goal_theta), goal_theta


def corridor_speed_gain(gains: Gains, options: RobustOptions) -> float:
    """The corridor's speed gain: ``local_speed_gain``, but at most ``corridor_speed_share`` of the lateral rate
    (a share of the local law's heading rate k_θ / k_v), so the offset shrinks faster than the distance and is
    gone on arrival."""
    return min(
        options.local_speed_gain, options.corridor_speed_share * options.axis_rate_share * gains.k_theta / gains.k_v
    )


def frame_speed(
    xp: Ops, rho: Real, alpha: Real, theta_e: Real, local: Flag, last_sign: Real, gains: Gains,
    options: RobustOptions,
) -> Real:  # fmt: skip
    """The speed in the chosen frame: (11) with the stall floor outside Ω_l, the creep and stop band inside."""
    cos_a = xp.cos(alpha)
    # Outside Ω_l: (11) with the speed gain, |v| ≥ k ρ share, signed by cos α, keeping the last sign near
    # α = ±π/2 (no dithering), and never faster than the truck can brake within ρ.
    sign_g = xp.where(xp.abs(cos_a) < options.abeam_share, last_sign, xp.where(cos_a >= 0.0, 1.0, -1.0))
    magnitude_g = xp.maximum(
        options.speed_gain * rho * xp.maximum(xp.abs(cos_a), options.abeam_share), options.creep_speed
    )
    brake_limit = xp.sqrt(2.0 * options.braking * rho)
    v_global = sign_g * xp.minimum(xp.minimum(magnitude_g, brake_limit), gains.v_max)
    # Inside Ω_l: the distance along the heading, above the deadband until the stop band.
    along = rho * cos_a
    # Inside Ω_l the heading converges only while moving (θ̇ = −v sin δ / l): the floor grows with |θ_e| so the
    # local law's rate k_θ / k_v is reachable within the steering stop; zero only when both are done.
    turning_floor = xp.abs(theta_e) * gains.k_theta / gains.k_v * gains.l / math.sin(gains.delta_max)
    floor_l = xp.maximum(options.creep_speed, xp.minimum(turning_floor, options.turning_speed_max))
    # Near the goal a constant-deceleration profile √(2 a d) instead of the exponential k d: the last
    # centimetres take a second, not several (at most ``final_braking``, so the stop stays within the band).
    final = xp.sqrt(2.0 * options.final_braking * xp.abs(along))
    magnitude_l = xp.maximum(xp.maximum(corridor_speed_gain(gains, options) * xp.abs(along), final), floor_l)
    # ... and never faster than the truck can brake within the distance left.
    magnitude_l = xp.minimum(
        magnitude_l, xp.maximum(xp.sqrt(2.0 * options.braking * xp.abs(along)), options.creep_speed)
    )
    magnitude_l = xp.minimum(magnitude_l, gains.v_max)
    v_local = xp.where(xp.abs(along) > options.stop_distance, xp.where(along >= 0.0, 1.0, -1.0) * magnitude_l, 0.0)
    speed: Real = xp.where(local, v_local, v_global)
    return speed


class Corridor(NamedTuple):
    local: Flag
    """In the corridor (or the paper's Ω_l): the local law runs."""
    nav_axis: Navigation
    """The navigation variables with θ_e replaced by the heading error towards the axis, θ_e + atan(k_y y)."""


def heading_room(xp: Ops, rho: Real, options: RobustOptions) -> Real:
    """The heading error the corridor admits at ``rho`` from its target: it shrinks towards the goal (what is
    left at 0.1 m cannot be turned out)."""
    return xp.maximum(options.corridor_heading_min, options.corridor_heading * xp.minimum(1.0, rho))


def corridor(
    xp: Ops, nav: Navigation, was_local: Flag, staging: Flag, gains: Gains, options: RobustOptions
) -> Corridor:
    """The corridor along the target's axis (lateral offset y < ``corridor_lateral``, heading within the room
    below, the target ahead, closer than ``corridor_length``) where the local law (25) runs on the heading error
    towards the axis θ_e + atan(k_y y): lateral offset and heading converge together as the truck drives in, and
    the global law's k_α α / v term, hypersensitive to noise at low speed, is not used near the goal. Once in, it
    is left only beyond ``corridor_stay_length`` × its length or ``corridor_stay_width`` × its width and room."""
    y_frame = -nav.rho * xp.sin(nav.phi)
    room = heading_room(xp, nav.rho, options)
    in_corridor = (
        (nav.rho < options.corridor_length)
        & (xp.abs(y_frame) < options.corridor_lateral)
        & (xp.abs(nav.theta_e) < room)
        & ((xp.cos(nav.phi) > 0.0) | (nav.rho < gains.eps_p))
    )
    stay_corridor = (
        (nav.rho < options.corridor_length * options.corridor_stay_length)
        & (xp.abs(y_frame) < options.corridor_lateral * options.corridor_stay_width)
        & (xp.abs(nav.theta_e) < room * options.corridor_stay_width)
    )
    local = xp.where(was_local, stay_corridor, in_corridor) & xp.logical_not(staging)
    # k_y scheduled with the planned speed (k_y = rate / |v|, at most ``axis_gain_max``): the lateral offset decays
    # at a share of the heading loop's rate k_θ / k_v whatever the speed.
    speed = xp.clip(
        corridor_speed_gain(gains, options) * nav.rho * xp.abs(xp.cos(nav.alpha)), options.creep_speed, gains.v_max
    )
    axis_rate = options.axis_rate_share * gains.k_theta / gains.k_v
    k_y = xp.minimum(axis_rate / speed, options.axis_gain_max)
    # Inside the paper's Ω_l the offset is already small and the heading is what is left: (25) exactly (the
    # reference fades out from ε_p down to ``axis_fade_start`` × ε_p).
    fade_start = options.axis_fade_start * gains.eps_p
    fade = xp.clip((nav.rho - fade_start) / (gains.eps_p - fade_start), 0.0, 1.0)
    toward_axis = fade * xp.atan(k_y * y_frame)
    along_sign = xp.where(xp.cos(nav.alpha) >= 0.0, 1.0, -1.0)
    return Corridor(local, Navigation(nav.rho, nav.phi, nav.alpha, nav.theta_e + along_sign * toward_axis))


def in_goal_corridor(
    xp: Ops, pose: tuple[Real, Real, Real], goal: tuple[Real, Real, Real], reverse: Flag, min_distance: Real,
    options: RobustOptions,
) -> Flag:  # fmt: skip
    """On the way to the staging pose: already inside ``staging_exit`` of the goal's corridor (and at least
    ``min_distance`` from the goal), so the staging pose can be skipped."""
    nav_g = frame_navigation(xp, pose, goal, reverse)
    y_goal = -nav_g.rho * xp.sin(nav_g.phi)
    room = heading_room(xp, nav_g.rho, options)
    inside: Flag = (
        (nav_g.rho < options.corridor_length)
        & (nav_g.rho > min_distance)
        & (xp.abs(y_goal) < options.staging_exit * options.corridor_lateral)
        & (xp.abs(nav_g.theta_e) < options.staging_exit * room)
        & (xp.cos(nav_g.phi) > 0.0)
    )
    return inside


def carrot(
    xp: Ops, pose: tuple[Real, Real, Real], frame_theta: Real, target: tuple[Real, Real, Real], distance: float
) -> Navigation:
    """The navigation variables to a carrot on the target's axis, ``distance`` ahead of the truck's projection
    on it and never beyond the target: the global law steering to it joins the axis before it arrives."""
    x, y, _ = pose
    tx, ty, tt = target
    along_axis = xp.cos(tt) * (x - tx) + xp.sin(tt) * (y - ty)
    ahead = xp.minimum(0.0, along_axis + distance) if distance > 0 else 0.0
    return navigation(x, y, frame_theta, tx + ahead * xp.cos(tt), ty + ahead * xp.sin(tt), tt)


def pursuit_steering(xp: Ops, error: Real, distance: Real, gains: Gains, options: RobustOptions) -> Real:
    """Pure pursuit to a point ``distance`` away, ``error`` off the heading: curvature κ = 2 sin e / distance (the
    distance at least ``pursuit_min_distance``); with θ̇ = −v sin δ / l and body speed v cos δ, tan δ = −l κ."""
    steer: Real = xp.clip(
        -xp.atan(2.0 * gains.l * xp.sin(error) / xp.maximum(distance, options.pursuit_min_distance)),
        -gains.delta_max,
        gains.delta_max,
    )
    return steer


class StagingLeg(NamedTuple):
    reverse: Flag
    v: Real
    """Speed in the leg's frame."""
    delta: Real
    turn_error: Real
    """Heading change still wanted (> 0: the heading must grow): towards the staging pose, then to the goal's."""
    aligning: Flag
    align_error: Real


def staging_leg(
    xp: Ops, pose: tuple[Real, Real, Real], staging: tuple[Real, Real, Real], goal_theta: Real, was_reverse: Flag,
    active: Flag, gains: Gains, options: RobustOptions,
) -> StagingLeg:  # fmt: skip
    """Rotate, translate, rotate (the quick way for a truck that turns nearly on the spot): face the staging pose,
    forwards or in reverse whichever is nearer, drive to it by pure pursuit, then turn to the goal's heading."""
    x, y, theta = pose
    sx, sy, _ = staging
    bearing = xp.atan2(sy - y, sx - x)
    fwd_err, rev_err = wrap_angle(bearing - theta), wrap_angle(bearing - theta - math.pi)
    margin = 0.5 * math.pi + options.direction_margin
    rho_s = xp.hypot(sx - x, sy - y)
    align_err = wrap_angle(goal_theta - theta)  # the body's heading at the goal, either way of travel
    aligning = active & (rho_s < options.staging_align_radius)
    reverse = xp.where(was_reverse, xp.abs(rev_err) < margin, xp.abs(fwd_err) > margin)
    reverse = xp.where(aligning, was_reverse, reverse)  # turning on the spot: keep the frame (no wheel swing across)
    translate_err = xp.where(reverse, rev_err, fwd_err)
    v = xp.minimum(xp.minimum(xp.sqrt(2.0 * options.braking * rho_s), gains.v_max), options.staging_speed_gain * rho_s)
    v = xp.where(aligning, 0.0, xp.maximum(v, options.creep_speed))
    delta = pursuit_steering(xp, translate_err, rho_s, gains, options)
    turn_error = xp.where(aligning, align_err, translate_err)
    return StagingLeg(reverse, v, delta, turn_error, aligning, align_err)


class Pivot(NamedTuple):
    active: Flag
    unwind: Flag
    v: Real
    delta: Real


def pivot(
    xp: Ops, turn_error: Real, enter: Real, leave: Real, was_pivot: Flag, was_unwind: Flag, allowed: Flag,
    wheel: Real, v: Real, delta: Real, gains: Gains, options: RobustOptions,
) -> Pivot:  # fmt: skip
    """Turn nearly on the spot at full lock (the body moves at v cos δ ≈ 0.09 v) while |turn_error| > enter,
    until it is < leave. The wheel turns to the lock with the truck standing, then drives, slowing as the
    heading comes round; afterwards the wheel comes back to the angle the next leg asks for, again standing.
    ``wheel`` is the wheel's angle and ``v``, ``delta`` the command otherwise, all in the frame."""
    active = allowed & xp.where(was_pivot, xp.abs(turn_error) > leave, xp.abs(turn_error) > enter)
    lock = -xp.sign(turn_error) * gains.delta_max
    locked = wheel * xp.sign(lock) > options.pivot_lock * gains.delta_max
    unwind = xp.logical_not(active) & (was_pivot | was_unwind)
    unwind = unwind & (xp.abs(wheel - delta) > options.unwind_tolerance)
    pivot_v = xp.clip(options.pivot_gain * xp.abs(turn_error), options.creep_speed, options.pivot_speed)
    v_out = xp.where(active, xp.where(locked, pivot_v, 0.0), xp.where(unwind, 0.0, v))
    return Pivot(active, unwind, v_out, xp.where(active, lock, delta))
