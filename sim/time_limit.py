"""The fastest a truck can physically arrive: the bang–bang lower bound T* on time to goal.

With the paper's kinematics (Ẋ = v cos θ cos δ, Ẏ = v sin θ cos δ, θ̇ = −(v/l) sin δ) the drive wheel's speed
obeys v² = |ṗ|² + (l θ̇)², so from a start at distance D from the goal with a heading change Δθ (wrapped to
[−π, π]) the wheel travels at least s = √(D² + (l |Δθ|)²). Covering s from rest to rest with the drive's limits
(acceleration ``a``, braking ``b``, the speed allowed ``v_max``) takes at least

- s / v_max + v_max / 2a + v_max / 2b when s reaches top speed (s ≥ v_max² / 2a + v_max² / 2b);
- v_p / a + v_p / b with v_p = √(2 s a b / (a + b)) otherwise (a triangular profile).

Steering slew and reversals are left out, so every real run takes longer: the ratio of a run's time to goal to
T* says how close to the limit it came. Pure numpy, vectorised over runs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.common.limits import rest_to_rest_time as bang_bang
from sim.motors import MotorLimits


def wheel_path(distance: ArrayLike, heading_change: ArrayLike, wheelbase: float) -> NDArray[np.float64]:
    """The least distance the drive wheel covers, m: √(D² + (l |Δθ|)²), Δθ wrapped to [−π, π]."""
    d = np.asarray(distance, dtype=float)
    turn = np.abs(np.angle(np.exp(1j * np.asarray(heading_change, dtype=float))))
    result: NDArray[np.float64] = np.hypot(d, wheelbase * turn)
    return result


def rest_to_rest_time(path: ArrayLike, accel: float, brake: float, v_max: float) -> NDArray[np.float64]:
    """The bang–bang time to cover ``path`` m from rest to rest, s."""
    if not (accel > 0 and brake > 0 and v_max > 0):
        raise ValueError(f"limits must be > 0, got accel {accel}, brake {brake}, v_max {v_max}")
    s = np.asarray(path, dtype=float)
    if np.any(s < 0) or not np.all(np.isfinite(s)):
        raise ValueError("a path must be finite and >= 0")
    result: NDArray[np.float64] = np.asarray(bang_bang(s, accel, brake, v_max), dtype=float)
    return result


def time_limit(
    starts: ArrayLike,
    goal: tuple[float, float, float],
    wheelbase: float,
    v_max: float,
    motors: MotorLimits | None = None,
) -> NDArray[np.float64]:
    """T* for each start pose (rows of x, y, θ) to ``goal``: ``motors``' acceleration and braking (default: the
    paper's truck), and the lower of ``v_max`` (the speed the truck is allowed) and the motor's top speed."""
    limits = motors or MotorLimits()
    poses = np.atleast_2d(np.asarray(starts, dtype=float))
    distance = np.hypot(poses[:, 0] - goal[0], poses[:, 1] - goal[1])
    path = wheel_path(distance, goal[2] - poses[:, 2], wheelbase)
    top = min(v_max, limits.drive_speed_max)
    return rest_to_rest_time(path, limits.drive_accel, limits.drive_decel, top)
