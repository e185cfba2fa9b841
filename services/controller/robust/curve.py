"""The curved approach: instead of rotate–translate–rotate to the staging pose, one smooth curve to it, driven
while the heading turns.

The curve is a cubic Hermite from the truck (its heading, in the frame of travel) to the staging pose (the goal's
heading), planned again at every sample from the estimate, so a disturbance bends the rest of the curve and
nothing is remembered but the choice of frame and side. The truck steers by pure pursuit to a point
``curve_lookahead`` along it. A curve is driven only when it is gentle (at most ``curve_curvature_max`` and
``curve_turn_max`` of turning in all); near the staging pose, or once the curve is no longer gentle, the staging
leg (``manoeuvres.staging_leg``) takes over and aligns the truck at the staging pose as before.

At a re-approach, :func:`choose_curve` prices four curves (either frame of travel, to the staging pose behind or
in front of the goal) by their rest-to-rest time over the drive wheel's path and that of the corridor after it,
a stop between them when the direction of travel changes there, and takes the cheapest gentle one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from services.common.limits import rest_to_rest_time
from services.common.numeric import Flag, Ops, Real, wrap_angle
from services.controller.params import Gains, RobustOptions
from services.controller.robust.manoeuvres import pursuit_steering

SAMPLES = 9
"""Points along a curve at which its curvature and length are taken."""

Point = tuple[Real, Real]


def _basis(u: Real) -> tuple[tuple[Real, ...], tuple[Real, ...], tuple[Real, ...]]:
    """The cubic Hermite's basis at ``u`` (for p0, t0, p1, t1; a float or an array): position, first and second
    derivative."""
    return (
        (2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2),
        (6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u),
        (12 * u - 6, 6 * u - 4, -12 * u + 6, 6 * u - 2),
    )


_BASES = tuple(_basis(i / (SAMPLES - 1)) for i in range(SAMPLES))


class Curve(NamedTuple):
    gentle: Flag
    """Curvature and total turning within the options' limits."""
    wheel_path: Real
    """The drive wheel's path along the curve, √(ds² + (l dφ)²) summed, m."""
    lookahead: Point
    """The point the truck steers to."""


def curve(
    xp: Ops, position: Point, frame_heading: Real, target: Point, target_heading: Real, gains: Gains,
    options: RobustOptions,
) -> Curve:  # fmt: skip
    """The Hermite from ``position`` heading ``frame_heading`` to ``target`` heading ``target_heading`` (both in
    the frame of travel), its tangents ``curve_tangent`` × the chord long."""
    chord = xp.hypot(target[0] - position[0], target[1] - position[1])
    scale = options.curve_tangent * chord
    t0 = (scale * xp.cos(frame_heading), scale * xp.sin(frame_heading))
    t1 = (scale * xp.cos(target_heading), scale * xp.sin(target_heading))
    kappa_max: Real = 0.0
    turning: Real = 0.0
    wheel: Real = 0.0
    (x0, y0), (x1, y1), (a0, b0), (a1, b1) = position, target, t0, t1
    previous: tuple[Real, Real, Real, Real] | None = None  # the last sample's point and first derivative
    for h, d, c in _BASES:  # (written out: this runs at every sample of a staging truck)
        px, py = h[0] * x0 + h[1] * a0 + h[2] * x1 + h[3] * a1, h[0] * y0 + h[1] * b0 + h[2] * y1 + h[3] * b1
        dx, dy = d[0] * x0 + d[1] * a0 + d[2] * x1 + d[3] * a1, d[0] * y0 + d[1] * b0 + d[2] * y1 + d[3] * b1
        cx, cy = c[0] * x0 + c[1] * a0 + c[2] * x1 + c[3] * a1, c[0] * y0 + c[1] * b0 + c[2] * y1 + c[3] * b1
        speed = xp.maximum(xp.hypot(dx, dy), 1e-9)
        kappa_max = xp.maximum(kappa_max, xp.abs(dx * cy - dy * cx) / (speed * speed * speed))
        if previous is not None:
            qx, qy, ex, ey = previous
            turn = xp.atan2(xp.abs(ex * dy - ey * dx), ex * dx + ey * dy)  # the angle between the two tangents
            turning = turning + turn
            wheel = wheel + xp.hypot(xp.hypot(px - qx, py - qy), gains.l * turn)
        previous = (px, py, dx, dy)
    gentle = (kappa_max <= options.curve_curvature_max) & (turning <= options.curve_turn_max)
    u_ahead = xp.clip(options.curve_lookahead / xp.maximum(chord, 1e-9), 0.0, 1.0)
    h = _basis(u_ahead)[0]
    ahead = (h[0] * x0 + h[1] * a0 + h[2] * x1 + h[3] * a1, h[0] * y0 + h[1] * b0 + h[2] * y1 + h[3] * b1)
    return Curve(gentle, wheel, ahead)


class CurveLeg(NamedTuple):
    active: Flag
    v: Real
    """Speed in the frame of travel."""
    delta: Real


def curve_leg(
    xp: Ops, pose: tuple[Real, Real, Real], staging: tuple[Real, Real, Real], reverse: Flag, stop_there: Flag,
    beyond: Real, gains: Gains, options: RobustOptions,
) -> CurveLeg:  # fmt: skip
    """Speed and steering along the curve to the staging pose, in the frame ``reverse`` gives; ``active`` while
    the curve is gentle and the staging pose further than ``staging_align_radius``. The speed brakes onto the
    staging pose when the direction changes there (``stop_there``), else onto the goal ``beyond`` it."""
    x, y, theta = pose
    sx, sy, st = staging
    flip = xp.where(reverse, math.pi, 0.0)
    frame_heading, target_heading = theta + flip, st + flip
    planned = curve(xp, (x, y), frame_heading, (sx, sy), target_heading, gains, options)
    rho_s = xp.hypot(sx - x, sy - y)
    active = planned.gentle & (rho_s > options.staging_align_radius)
    ax, ay = planned.lookahead
    error = wrap_angle(xp.atan2(ay - y, ax - x) - frame_heading)
    delta = pursuit_steering(xp, error, xp.hypot(ax - x, ay - y), gains, options)
    left = planned.wheel_path + xp.where(stop_there, 0.0, beyond)
    v = xp.minimum(xp.sqrt(2.0 * options.braking * left), gains.v_max)
    return CurveLeg(active, xp.maximum(v, options.creep_speed), delta)


class CurveChoice(NamedTuple):
    found: Flag
    side: Real
    """+1: the staging pose behind the goal (the goal approached forwards); −1: in front (in reverse)."""
    reverse: Flag
    """The frame the curve is driven in."""


def _priced(path: Real, gains: Gains, options: RobustOptions) -> Real:
    """The rest-to-rest time over ``path`` with ``curve_acceleration`` and the profile's ``braking``."""
    return rest_to_rest_time(path, options.curve_acceleration, options.braking, gains.v_max)


def choose_curve(
    xp: Ops, pose: tuple[Real, Real, Real], goal: tuple[Real, Real, Real], distance: Real, gains: Gains,
    options: RobustOptions,
) -> CurveChoice:  # fmt: skip
    """The quickest gentle curve to a staging pose ``distance`` behind or in front of the goal, and the corridor
    from there (see the module's docstring)."""
    x, y, theta = pose
    gx, gy, gt = goal
    best_time: Real = math.inf
    found: Flag = False
    side: Real = 1.0
    reverse: Flag = False
    for side_c in (1.0, -1.0):
        sx, sy = gx - side_c * distance * xp.cos(gt), gy - side_c * distance * xp.sin(gt)
        for reverse_c in (False, True):
            flip = math.pi if reverse_c else 0.0
            planned = curve(xp, (x, y), theta + flip, (sx, sy), gt + flip, gains, options)
            # The corridor is driven forwards from behind the goal, in reverse from in front of it.
            stop = (side_c < 0.0) != reverse_c
            time = xp.where(
                stop,
                _priced(planned.wheel_path, gains, options) + _priced(distance, gains, options),
                _priced(planned.wheel_path + distance, gains, options),
            )
            better = planned.gentle & (time < best_time)
            best_time = xp.where(better, time, best_time)
            found = found | better
            side = xp.where(better, side_c, side)
            reverse = xp.where(better, reverse_c, reverse)
    return CurveChoice(found, side, reverse)
