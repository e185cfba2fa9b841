"""The robust controller's pose estimate: the NAV200's 8 mm noise is as large as a docking tolerance, so the law
runs on the last estimate moved by the kinematics with the odometry (wheel speed and steering angle, or the last
command), pulled towards each measurement by 1 / (samples in the estimate): at rest the running mean, capped
so it keeps following while moving. A jump larger than ``filter_reset`` restarts it at the measurement.
"""

from __future__ import annotations

import numpy as np

from services.controller.law import wrap_angle
from services.controller.params import Gains, RobustOptions
from services.controller.robust_state import Array, RobustState, where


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
    ix, iy, it = np.subtract(x, px), np.subtract(y, py), wrap_angle(np.subtract(theta, pt))
    # A growing window: the gain is 1 / (samples in the estimate), which at rest is the running mean, capped so
    # the estimate keeps following (1 / gain samples while moving, more at rest).
    moving = np.greater(np.abs(v), 1e-6)
    cap = where(moving, 1.0 / options.filter_gain_moving, 1.0 / options.filter_gain_still)
    jump = np.greater(np.hypot(ix, iy), options.filter_reset) | np.greater(np.abs(it), options.filter_reset)
    restart = ~np.asarray(state.est_ok) | jump
    samples = where(restart, 1.0, np.minimum(np.add(state.est_samples, 1.0), cap))
    k_p = 1.0 / samples
    k_h = np.maximum(k_p, where(moving, options.filter_heading_gain_moving, options.filter_heading_gain_still))
    ex = where(restart, x, px + k_p * ix)
    ey = where(restart, y, py + k_p * iy)
    et = wrap_angle(where(restart, theta, pt + k_h * it))
    return ex, ey, et, samples
