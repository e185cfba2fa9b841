"""The robust controller's phase logic: when it settles, re-approaches via a staging pose, leaves the staging leg,
and the reason it gives for each change (``Reason``)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from services.common.numeric import Flag, Ops, Real
from services.controller.law import Navigation
from services.controller.modes import Mode, Reason
from services.controller.params import Gains, RobustOptions
from services.controller.robust.curve import choose_curve
from services.controller.robust.state import Count, RobustState


class Motion(NamedTuple):
    """What the command part of the sample found, as the phase logic needs it."""

    to_goal: Navigation
    """The estimate relative to the goal (forward frame)."""
    nav: Navigation
    """The estimate relative to the current target, in the frame of travel."""
    local: Flag
    """In the corridor (or Ω_l)."""
    reverse: Flag
    v: Real
    """The command's speed so far."""
    turning: Flag
    """Pivoting or unwinding (the wheel turns while standing)."""
    aligned: Flag
    """At the staging pose with the goal's heading."""
    skip_staging: Flag
    """Inside the goal's corridor on the way to the staging pose."""
    on_curve: Flag
    """Staging along the curved approach this sample."""
    pose: tuple[Real, Real, Real]
    """The estimate ..."""
    goal: tuple[Real, Real, Real]
    """... and the goal (for the curve a re-approach takes)."""


class Phases(NamedTuple):
    phase: Count
    reason: Count
    settled: Flag
    settle_time: Real
    stopped_time: Real
    phase_time: Real
    staging_side: Real
    staging_distance: Real
    reapproaches: Count
    curve: Flag
    curve_reverse: Flag


def settle_band(options: RobustOptions, tolerance: tuple[float, float] | None) -> tuple[float, float]:
    """Where the truck settles: ``settle_share`` of the goal's tolerance, or the options' own band."""
    if tolerance is None:
        return options.settle_position, options.settle_heading
    return options.settle_share * tolerance[0], options.settle_share * tolerance[1]


def next_phase(
    xp: Ops, state: RobustState, motion: Motion, band: tuple[float, float], gains: Gains, options: RobustOptions,
    dt: float,
) -> Phases:  # fmt: skip
    """The phase after this sample: approach or corridor, staging, settled (see ``services.controller.robust``)."""
    to_goal, settle_p, settle_h = motion.to_goal, band[0], band[1]
    staging, was_local, settled_before = (
        state.phase == Mode.STAGING,
        state.phase == Mode.LOCAL,
        state.phase == Mode.SETTLED,
    )
    inside = (to_goal.rho < settle_p) & (xp.abs(to_goal.theta_e) < settle_h)
    outside_release = (to_goal.rho > options.release * settle_p) | (
        xp.abs(to_goal.theta_e) > options.release * settle_h
    )
    settle_time = xp.where(inside & xp.logical_not(staging), state.settle_time + dt, 0.0)
    stopped = (motion.v == 0.0) & xp.logical_not(settled_before) & xp.logical_not(motion.turning)
    stopped_time = xp.where(stopped, state.stopped_time + dt, 0.0)

    phase = xp.where(motion.local, Mode.LOCAL, Mode.GLOBAL)
    reason = xp.where(
        motion.local & xp.logical_not(was_local) & xp.logical_not(settled_before), Reason.ENTERED_LOCAL, state.reason
    )
    reason = xp.where(xp.logical_not(motion.local) & was_local, Reason.LEFT_LOCAL, reason)
    reapproach = _reapproach(xp, state, motion, inside, stopped_time, gains, options)
    side = xp.where(reapproach.start, reapproach.side, state.staging_side)
    distance = xp.where(reapproach.start, reapproach.distance, state.staging_distance)
    reapproaches = xp.where(reapproach.start, state.reapproaches + 1, state.reapproaches)
    curve = xp.where(reapproach.start, reapproach.curve, motion.on_curve)
    curve_reverse = xp.where(reapproach.start, reapproach.curve_reverse, state.curve_reverse)
    reason = xp.where(reapproach.start, reapproach.reason, reason)
    phase = xp.where(reapproach.start, Mode.STAGING, phase)

    # The staging pose is only a way into the goal's corridor: once in it, approach the goal.
    staging_reached = staging & (motion.aligned | motion.skip_staging)
    staging_late = staging & xp.logical_not(staging_reached) & (state.phase_time + dt > options.staging_timeout)
    still_staging = staging & xp.logical_not(staging_reached) & xp.logical_not(staging_late)
    phase = xp.where(still_staging, Mode.STAGING, phase)
    curve = curve & (reapproach.start | still_staging)
    reason = xp.where(staging_reached, Reason.ON_STAGING, xp.where(staging_late, Reason.STAGING_TIMEOUT, reason))

    arrive = xp.logical_not(settled_before) & (settle_time >= options.dwell)
    disturbed = settled_before & outside_release
    settled = arrive | (settled_before & xp.logical_not(outside_release))
    phase = xp.where(settled, Mode.SETTLED, phase)
    reason = xp.where(arrive, Reason.ARRIVED, xp.where(disturbed, Reason.DISTURBED, reason))
    reapproaches = xp.where(disturbed, 0, reapproaches)
    phase_time = xp.where(phase != state.phase, 0.0, state.phase_time + dt)
    return Phases(
        phase, reason, settled, settle_time, stopped_time, phase_time, side, distance, reapproaches,
        curve & xp.logical_not(settled), curve_reverse,
    )  # fmt: skip


class Reapproach(NamedTuple):
    start: Flag
    side: Real
    distance: Real
    reason: Count
    curve: Flag
    curve_reverse: Flag


def _reapproach(
    xp: Ops, state: RobustState, motion: Motion, inside: Flag, stopped_time: Real, gains: Gains,
    options: RobustOptions,
) -> Reapproach:  # fmt: skip
    """Re-approach via the staging pose: off the approach cone at the start, heading off at the goal's position,
    or stopped at the goal outside the tolerance (a short trim when only a small heading error is left)."""
    to_goal, nav = motion.to_goal, motion.nav
    on_goal_target = xp.logical_not(state.phase == Mode.STAGING) & xp.logical_not(state.phase == Mode.SETTLED)
    not_local = xp.logical_not(motion.local)
    near_goal = to_goal.rho < options.reapproach_radius
    heading_bad = on_goal_target & not_local & near_goal
    stuck = on_goal_target & (stopped_time >= options.stop_wait) & xp.logical_not(inside) & near_goal
    off_axis = (
        on_goal_target
        & not_local
        & (to_goal.rho > options.off_axis_distance)
        & (xp.abs(xp.sin(nav.phi)) > xp.sin(options.approach_cone))
        & (state.reapproaches == 0)
    )
    start = (heading_bad | stuck | off_axis) & (state.reapproaches < options.max_reapproaches)
    behind_goal = to_goal.rho * xp.cos(to_goal.phi + math.pi) <= 0.0  # the truck's side on the axis
    side = xp.where(off_axis, xp.where(behind_goal, 1.0, -1.0), xp.where(motion.reverse, -1.0, 1.0))
    lateral = xp.abs(to_goal.rho * xp.sin(to_goal.phi))
    trim = stuck & (lateral < options.trim_lateral) & (xp.abs(to_goal.theta_e) < gains.eps_theta)
    distance = xp.where(trim, options.trim_distance, options.staging_distance)
    why = xp.where(heading_bad, Reason.HEADING_AT_GOAL, xp.where(trim, Reason.TRIM, Reason.STOPPED_OFF_TOLERANCE))
    reason = xp.where(off_axis, Reason.OFF_AXIS, why)
    # Where a gentle curve reaches a staging pose, the quickest one decides the side (a trim backs off straight).
    if not np.any(start):  # (priced only when some truck starts a re-approach)
        return Reapproach(start, side, distance, reason, False, False)
    bend = choose_curve(xp, motion.pose, motion.goal, distance, gains, options)
    use = bend.found & xp.logical_not(trim)
    side = xp.where(use, bend.side, side)
    return Reapproach(start, side, distance, reason, use, use & bend.reverse)
