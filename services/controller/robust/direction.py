"""Which way the robust controller drives: a reversing truck is the same kinematics with θ + π, −v and −δ, so the
law runs in whichever frame reaches the target more cheaply."""

from __future__ import annotations

import math
from typing import NamedTuple

from services.common.numeric import SCALAR, Flag, Ops, Real
from services.controller.law import Navigation, navigation
from services.controller.params import Gains, RobustOptions


def frame_navigation(
    xp: Ops, pose: tuple[Real, Real, Real], target: tuple[Real, Real, Real], reverse: Flag
) -> Navigation:
    """Navigation variables in the frame of travel: a reversing truck is the same kinematics with θ + π."""
    x, y, theta = pose
    tx, ty, tt = target
    return navigation(x, y, xp.where(reverse, theta + math.pi, theta), tx, ty, xp.where(reverse, tt + math.pi, tt))


class Direction(NamedTuple):
    """The frame of travel chosen, its navigation variables and the forward frame's (both already computed)."""

    reverse: Flag
    nav: Navigation
    forward: Navigation


def choose_direction(
    xp: Ops, was_reverse: Flag, pose: tuple[Real, Real, Real], target: tuple[Real, Real, Real], gains: Gains,
    options: RobustOptions,
) -> Direction:  # fmt: skip
    """Drive in reverse when the reversed truck reaches the target more cheaply (k_φ φ² + α²), switching only
    when the other frame costs less than ``direction_hysteresis`` of this one, and never within
    ``direction_hold`` × ε_p of the target. The chosen frame's navigation variables are the ones
    :func:`frame_navigation` gives (the same arithmetic), so the step does not compute them again."""
    x, y, theta = pose
    tx, ty, tt = target
    forward = navigation(x, y, theta, tx, ty, tt)
    backward = navigation(x, y, theta + math.pi, tx, ty, tt + math.pi)
    cost_f = gains.k_phi * forward.phi**2 + forward.alpha**2
    cost_r = gains.k_phi * backward.phi**2 + backward.alpha**2
    switch_to_reverse = cost_r < options.direction_hysteresis * cost_f
    switch_to_forward = cost_f < options.direction_hysteresis * cost_r
    wanted = xp.where(was_reverse, xp.logical_not(switch_to_forward), switch_to_reverse)
    far = forward.rho > options.direction_hold * gains.eps_p
    reverse: Flag = xp.where(far, wanted, was_reverse)
    if xp is SCALAR:
        return Direction(reverse, backward if reverse else forward, forward)
    chosen = Navigation(*(xp.where(reverse, b, f) for f, b in zip(forward, backward, strict=True)))
    return Direction(reverse, chosen, forward)
