"""The robust controller's manoeuvres, as pure functions on floats or arrays: the speed profile, the corridor on
the goal's axis where the paper's local law runs, the carrot the global law steers to, the staging leg (rotate,
translate, rotate) and the pivot at full lock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.controller.law import Navigation, navigation, wrap_angle
from services.controller.params import Gains, RobustOptions
from services.controller.robust_state import Array, where


def staging_pose(
    goal_x: Array, goal_y: Array, goal_theta: Array, side: Array, distance: Array
) -> tuple[Array, Array, Array]:
    """The pose ``distance`` behind the goal on its axis (side +1), or in front of it (side −1)."""
    d = np.multiply(side, distance)
    return np.subtract(goal_x, d * np.cos(goal_theta)), np.subtract(goal_y, d * np.sin(goal_theta)), goal_theta


def corridor_speed_gain(gains: Gains, options: RobustOptions) -> float:
    """The corridor's speed gain: ``local_speed_gain``, but at most half the lateral rate (a share of the local
    law's heading rate k_θ / k_v), so the offset shrinks faster than the distance and is gone on arrival."""
    return min(options.local_speed_gain, 0.5 * options.axis_rate_share * gains.k_theta / gains.k_v)


def frame_speed(
    rho: Array, alpha: Array, theta_e: Array, local: Array, last_sign: Array, gains: Gains, options: RobustOptions
) -> Array:
    """The speed in the chosen frame: (11) with the stall floor outside Ω_l, the creep and stop band inside."""
    cos_a = np.cos(alpha)
    # Outside Ω_l: (11) with the speed gain, |v| ≥ k ρ share, signed by cos α, keeping the last sign near
    # α = ±π/2 (no dithering), and never faster than the truck can brake within ρ.
    sign_g = where(np.abs(cos_a) < options.abeam_share, last_sign, where(cos_a >= 0.0, 1.0, -1.0))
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
    magnitude_l = np.maximum(np.maximum(corridor_speed_gain(gains, options) * np.abs(along), final), floor_l)
    # ... and never faster than the truck can brake within the distance left.
    magnitude_l = np.minimum(
        magnitude_l, np.maximum(np.sqrt(2.0 * options.braking * np.abs(along)), options.creep_speed)
    )
    magnitude_l = np.minimum(magnitude_l, gains.v_max)
    v_local = where(np.abs(along) > options.stop_distance, where(along >= 0.0, 1.0, -1.0) * magnitude_l, 0.0)
    return where(local, v_local, v_global)


@dataclass(frozen=True)
class Corridor:
    local: Array
    """In the corridor (or the paper's Ω_l): the local law runs."""
    nav_axis: Navigation
    """The navigation variables with θ_e replaced by the heading error towards the axis, θ_e + atan(k_y y)."""


def heading_room(rho: Array, options: RobustOptions) -> Array:
    """The heading error the corridor admits at ``rho`` from its target: it shrinks towards the goal (what is
    left at 0.1 m cannot be turned out)."""
    return np.maximum(options.corridor_heading_min, options.corridor_heading * np.minimum(1.0, rho))


def frame_navigation(
    x: Array, y: Array, theta: Array, target: tuple[Array, Array, Array], reverse: Array
) -> Navigation:
    """Navigation variables in the frame of travel: a reversing truck is the same kinematics with θ + π."""
    tx, ty, tt = target
    return navigation(x, y, where(reverse, np.add(theta, np.pi), theta), tx, ty, where(reverse, np.add(tt, np.pi), tt))


def corridor(nav: Navigation, was_local: Array, staging: Array, gains: Gains, options: RobustOptions) -> Corridor:
    """The corridor along the target's axis (lateral offset y < ``corridor_lateral``, heading within the room
    below, the target ahead, closer than ``corridor_length``) where the local law (25) runs on the heading error
    towards the axis θ_e + atan(k_y y): lateral offset and heading converge together as the truck drives in, and
    the global law's k_α α / v term, hypersensitive to noise at low speed, is not used near the goal."""
    y_frame = -nav.rho * np.sin(nav.phi)
    room = heading_room(nav.rho, options)
    in_corridor = (
        np.less(nav.rho, options.corridor_length)
        & np.less(np.abs(y_frame), options.corridor_lateral)
        & np.less(np.abs(nav.theta_e), room)
        & (np.greater(np.cos(nav.phi), 0.0) | np.less(nav.rho, gains.eps_p))
    )
    stay_corridor = (
        np.less(nav.rho, options.corridor_length * 1.2)
        & np.less(np.abs(y_frame), options.corridor_lateral * 2.0)
        & np.less(np.abs(nav.theta_e), room * 2.0)
    )
    local = where(was_local, stay_corridor, in_corridor) & ~np.asarray(staging, dtype=bool)
    # k_y scheduled with the planned speed (k_y = rate / |v|, at most ``axis_gain_max``): the lateral offset decays
    # at a share of the heading loop's rate k_θ / k_v whatever the speed.
    speed = np.clip(
        corridor_speed_gain(gains, options) * nav.rho * np.abs(np.cos(nav.alpha)), options.creep_speed, gains.v_max
    )
    axis_rate = options.axis_rate_share * gains.k_theta / gains.k_v
    k_y = np.minimum(axis_rate / speed, options.axis_gain_max)
    # Inside the paper's Ω_l the offset is already small and the heading is what is left: (25) exactly.
    fade = np.clip((nav.rho - 0.5 * gains.eps_p) / (0.5 * gains.eps_p), 0.0, 1.0)
    toward_axis = fade * np.arctan(k_y * y_frame)
    along_sign = where(np.cos(nav.alpha) >= 0.0, 1.0, -1.0)
    return Corridor(local, Navigation(nav.rho, nav.phi, nav.alpha, nav.theta_e + along_sign * toward_axis))


def in_goal_corridor(
    x: Array, y: Array, theta: Array, goal: tuple[Array, Array, Array], reverse: Array, min_distance: Array,
    options: RobustOptions,
) -> Array:  # fmt: skip
    """On the way to the staging pose: already inside ``staging_exit`` of the goal's corridor (and at least
    ``min_distance`` from the goal), so the staging pose can be skipped."""
    nav_g = frame_navigation(x, y, theta, goal, reverse)
    y_goal = -nav_g.rho * np.sin(nav_g.phi)
    room = heading_room(nav_g.rho, options)
    return (
        np.less(nav_g.rho, options.corridor_length)
        & np.greater(nav_g.rho, min_distance)
        & np.less(np.abs(y_goal), options.staging_exit * options.corridor_lateral)
        & np.less(np.abs(nav_g.theta_e), options.staging_exit * room)
        & np.greater(np.cos(nav_g.phi), 0.0)
    )


def carrot(x: Array, y: Array, frame_theta: Array, target: tuple[Array, Array, Array], distance: float) -> Navigation:
    """The navigation variables to a carrot on the target's axis, ``distance`` ahead of the truck's projection
    on it and never beyond the target: the global law steering to it joins the axis before it arrives."""
    tx, ty, tt = target
    along_axis = np.cos(tt) * np.subtract(x, tx) + np.sin(tt) * np.subtract(y, ty)
    ahead = np.minimum(0.0, along_axis + distance) if distance > 0 else 0.0
    return navigation(x, y, frame_theta, np.add(tx, ahead * np.cos(tt)), np.add(ty, ahead * np.sin(tt)), tt)


@dataclass(frozen=True)
class StagingLeg:
    reverse: Array
    v: Array
    """Speed in the leg's frame."""
    delta: Array
    turn_error: Array
    """Heading change still wanted (> 0: the heading must grow): towards the staging pose, then to the goal's."""
    aligning: Array
    align_error: Array


def staging_leg(
    x: Array, y: Array, theta: Array, staging: tuple[Array, Array, Array], goal_theta: Array, was_reverse: Array,
    active: Array, gains: Gains, options: RobustOptions,
) -> StagingLeg:  # fmt: skip
    """Rotate, translate, rotate (the quick way for a truck that turns nearly on the spot): face the staging pose,
    forwards or in reverse whichever is nearer, drive to it by pure pursuit, then turn to the goal's heading."""
    sx, sy, _ = staging
    bearing = np.arctan2(np.subtract(sy, y), np.subtract(sx, x))
    fwd_err, rev_err = wrap_angle(bearing - theta), wrap_angle(bearing - theta - np.pi)
    margin = 0.5 * np.pi + options.direction_margin
    was_rev = np.asarray(was_reverse, dtype=bool)
    rho_s = np.hypot(np.subtract(sx, x), np.subtract(sy, y))
    align_err = wrap_angle(np.subtract(goal_theta, theta))  # the body's heading at the goal, either way of travel
    aligning = np.asarray(active, dtype=bool) & np.less(rho_s, options.staging_align_radius)
    reverse = where(was_rev, np.less(np.abs(rev_err), margin), np.greater(np.abs(fwd_err), margin))
    reverse = where(aligning, was_rev, reverse)  # turning on the spot: keep the frame (no wheel swing across)
    translate_err = where(reverse, rev_err, fwd_err)
    v = np.minimum(np.minimum(np.sqrt(2.0 * options.braking * rho_s), gains.v_max), options.staging_speed_gain * rho_s)
    v = where(aligning, 0.0, np.maximum(v, options.creep_speed))
    # Pure pursuit: curvature 2 sin e / ρ; with θ̇ = −v sin δ / l and body speed v cos δ, tan δ = −l κ.
    delta = np.clip(-np.arctan(2.0 * gains.l * np.sin(translate_err) / np.maximum(rho_s, 0.05)), -gains.delta_max,
                    gains.delta_max)  # fmt: skip
    turn_error = where(aligning, align_err, translate_err)
    return StagingLeg(reverse, v, delta, turn_error, aligning, align_err)


@dataclass(frozen=True)
class Pivot:
    active: Array
    unwind: Array
    v: Array
    delta: Array


def pivot(
    turn_error: Array, enter: Array, leave: Array, was_pivot: Array, was_unwind: Array, allowed: Array,
    wheel: Array, v: Array, delta: Array, gains: Gains, options: RobustOptions,
) -> Pivot:  # fmt: skip
    """Turn nearly on the spot at full lock (the body moves at v cos δ ≈ 0.09 v) while |turn_error| > enter,
    until it is < leave. The wheel turns to the lock with the truck standing, then drives, slowing as the
    heading comes round; afterwards the wheel comes back to the angle the next leg asks for, again standing.
    ``wheel`` is the wheel's angle and ``v``, ``delta`` the command otherwise, all in the frame."""
    was = np.asarray(was_pivot, dtype=bool)
    active = np.asarray(allowed, dtype=bool) & where(
        was, np.greater(np.abs(turn_error), leave), np.greater(np.abs(turn_error), enter)
    )
    lock = -np.sign(turn_error) * gains.delta_max
    locked = np.greater(wheel * np.sign(lock), options.pivot_lock * gains.delta_max)
    unwind = ~active & (was | np.asarray(was_unwind, dtype=bool))
    unwind = unwind & np.greater(np.abs(wheel - delta), options.unwind_tolerance)
    pivot_v = np.clip(options.pivot_gain * np.abs(turn_error), options.creep_speed, options.pivot_speed)
    v_out = where(active, where(locked, pivot_v, 0.0), where(unwind, 0.0, v))
    return Pivot(active, unwind, v_out, where(active, lock, delta))
