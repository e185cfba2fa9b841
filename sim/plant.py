"""Kinematics (1)–(3) of a truck with one rear drive-and-steer wheel.

    Ẋ = v cos θ cos δ,   Ẏ = v sin θ cos δ,   θ̇ = −(v / l) sin δ

Integrated with the midpoint rule (second order in the step). Works on floats and numpy arrays.
"""

from __future__ import annotations

import numpy as np

from schemas.vehicle import PAPER_TRUCK
from services.common.numeric import Real, wrap_angle

WHEELBASE = PAPER_TRUCK.geometry.wheelbase
"""l of the paper's truck, m."""


def kinematics_step(
    x: Real, y: Real, theta: Real, v: Real, delta: Real, dt: float, wheelbase: float = WHEELBASE
) -> tuple[Real, Real, Real]:
    """Advance the pose by ``dt`` with drive speed ``v`` and steering angle ``delta`` held constant."""
    omega = -np.multiply(v, np.sin(delta)) / wheelbase
    forward = np.multiply(v, np.cos(delta))
    heading_mid = np.add(theta, 0.5 * dt * omega)
    x_next = x + dt * forward * np.cos(heading_mid)
    y_next = y + dt * forward * np.sin(heading_mid)
    theta_next = wrap_angle(theta + dt * omega)
    return x_next, y_next, theta_next
