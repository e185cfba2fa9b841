"""The robust controller's pose estimate: the NAV200's 8 mm noise is as large as a docking tolerance, so the law
runs on the last estimate moved by the kinematics with the odometry (wheel speed and steering angle, or the last
command), pulled towards each measurement by 1 / (samples in the estimate): at rest the running mean, capped
so it keeps following while moving. A jump larger than ``filter_reset`` restarts it at the measurement.
"""

from __future__ import annotations

from services.common.numeric import Ops, Real, wrap_angle
from services.controller.params import Gains, RobustOptions
from services.controller.robust.state import RobustState


def filter_pose(
    xp: Ops,
    state: RobustState,
    pose: tuple[Real, Real, Real],
    odometry: tuple[Real, Real],
    gains: Gains,
    options: RobustOptions,
    dt: float,
) -> tuple[Real, Real, Real, Real]:
    """The estimate (and the samples in it): prediction with the odometry, corrected by the measurement."""
    x, y, theta = pose
    v = 0.5 * (odometry[0] + state.odometry_v)
    delta = 0.5 * (odometry[1] + state.odometry_delta)
    # Kinematics (1)-(3): the wheel's speed v along its own direction; body speed v cos δ, θ̇ = −v sin δ / l.
    turn = -v * xp.sin(delta) / gains.l * dt
    mid = state.est_theta + 0.5 * turn
    forward = v * xp.cos(delta) * dt
    px = state.est_x + forward * xp.cos(mid)
    py = state.est_y + forward * xp.sin(mid)
    pt = state.est_theta + turn
    ix, iy, it = x - px, y - py, wrap_angle(theta - pt)
    # A growing window: the gain is 1 / (samples in the estimate), which at rest is the running mean, capped so
    # the estimate keeps following (1 / gain samples while moving, more at rest).
    moving = xp.abs(v) > options.still_speed
    cap = xp.where(moving, 1.0 / options.filter_gain_moving, 1.0 / options.filter_gain_still)
    jump = (xp.hypot(ix, iy) > options.filter_reset) | (xp.abs(it) > options.filter_reset)
    restart = xp.logical_not(state.est_ok) | jump
    samples = xp.where(restart, 1.0, xp.minimum(state.est_samples + 1.0, cap))
    k_p = 1.0 / samples
    k_h = xp.maximum(k_p, xp.where(moving, options.filter_heading_gain_moving, options.filter_heading_gain_still))
    ex = xp.where(restart, x, px + k_p * ix)
    ey = xp.where(restart, y, py + k_p * iy)
    et = wrap_angle(xp.where(restart, theta, pt + k_h * it))
    return ex, ey, et, samples
