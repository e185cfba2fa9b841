"""The hybrid feedback control law of Widyotriatmo, Hong and Prayudhi (2010), as pure functions.

Every function works on Python floats (with ``math``) and, element-wise, on numpy arrays of any shape (a batch
of trucks), so the controller service and the vectorised simulator share one implementation
(``services.common.numeric`` picks the operations by the inputs' type). The controllers built on it are in
``services.controller.paper_laws`` (the paper's hybrid and global) and ``services.controller.robust``.

Equations (numbers as in the paper):

- navigation variables (4)–(6): ρ = |p_d − p|, φ = atan2(y_d − y, x_d − x) − θ_d, θ_e = θ − θ_d, α = φ − θ_e;
- drive law (11): v = k_v ρ cos α, saturated to |v| ≤ v_max;
- global steering (13): δ_g = −atan(l (k_α α / v + (α + k_φ φ) sin α / (ρ α))); the printed (18) divides the
  first term by k_v v instead (``steering_form="printed"``); the two agree when k_v = 1;
- local steering (25): δ_l = atan(l k_θ θ_e / (k_v v));
- hybrid switching (28): δ_l inside Ω_l = {ρ < ε_p, |θ_e| < ε_θe}, δ_g elsewhere; |δ| ≤ δ_max.

Singularities: sin α / α is evaluated as ``sinc``; the fractions are written as ``atan2(num, den)`` with
``den ≥ 0``, so ρ = 0 and v = 0 give finite angles (±π/2 before saturation when the numerator is non-zero,
0 when it is zero). The speed used in the steering laws is the saturated one actually commanded, which keeps
V̇_g2 = −k_α α² cos δ of the derivation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from services.common.numeric import SCALAR, Flag, Real, backend, wrap_angle
from services.controller.params import Gains


class Navigation(NamedTuple):
    """Navigation variables of the truck relative to the goal frame."""

    rho: Real
    phi: Real
    alpha: Real
    theta_e: Real


def navigation(x: Real, y: Real, theta: Real, goal_x: Real, goal_y: Real, goal_theta: Real) -> Navigation:
    """ρ, φ, α, θ_e of eqs. (4)–(6), angles wrapped to (−π, π]; at ρ = 0 the bearing is taken as 0."""
    xp = backend(x, y, theta, goal_x, goal_y, goal_theta)
    if xp is not SCALAR:
        x, y, theta, goal_x, goal_y, goal_theta = (
            np.asarray(value, dtype=float) for value in (x, y, theta, goal_x, goal_y, goal_theta)
        )
    dx = goal_x - x
    dy = goal_y - y
    rho = xp.hypot(dx, dy)
    phi = wrap_angle(xp.atan2(dy, dx) - goal_theta)
    theta_e = wrap_angle(theta - goal_theta)
    alpha = wrap_angle(phi - theta_e)
    return Navigation(rho, phi, alpha, theta_e)


def lyapunov_global(nav: Navigation, gains: Gains) -> Real:
    """V_g of eq. (10): ρ²/2 + (k_φ φ² + α²)/2."""
    return 0.5 * nav.rho**2 + 0.5 * (gains.k_phi * nav.phi**2 + nav.alpha**2)


def lyapunov_local(nav: Navigation) -> Real:
    """V_l of eq. (23): (ρ² + θ_e²)/2."""
    return 0.5 * (nav.rho**2 + nav.theta_e**2)


def drive_speed(nav: Navigation, gains: Gains) -> Real:
    """Drive law (11), v = k_v ρ cos α, saturated to |v| ≤ v_max."""
    xp = backend(nav.rho, nav.alpha)
    return xp.clip(gains.k_v * nav.rho * xp.cos(nav.alpha), -gains.v_max, gains.v_max)


def _atan_of_ratio(num: Real, den: Real) -> Real:
    """atan(num / den) without dividing: finite for den = 0 (±π/2, or 0 when num = 0 too)."""
    xp = backend(num, den)
    sign = xp.where(den < 0.0, -1.0, 1.0)
    return xp.atan2(num * sign, xp.abs(den))


def steer_global(nav: Navigation, v: Real, gains: Gains) -> Real:
    """Global steering law (13) (or the printed (18)), before saturation.

    δ_g = −atan(l (k α / v + (α + k_φ φ) sinc α / ρ)) = −atan(l (k α ρ + v (α + k_φ φ) sinc α) / (v ρ)),
    with k = k_α for (13) and k = k_α / k_v for (18).
    """
    k = gains.k_alpha if gains.steering_form == "derived" else gains.k_alpha / gains.k_v
    sinc_alpha = backend(nav.alpha).sinc(nav.alpha)
    num = gains.l * (k * nav.alpha * nav.rho + v * (nav.alpha + gains.k_phi * nav.phi) * sinc_alpha)
    den = v * nav.rho
    return -_atan_of_ratio(num, den)


def steer_local(nav: Navigation, v: Real, gains: Gains) -> Real:
    """Local steering law (25), δ_l = atan(l k_θ θ_e / (k_v v)), before saturation."""
    return _atan_of_ratio(gains.l * gains.k_theta * nav.theta_e, gains.k_v * v)


def in_local_set(nav: Navigation, gains: Gains, was_local: Flag = False, hysteresis: float = 0.0) -> Flag:
    """Membership of Ω_l = {ρ < ε_p, |θ_e| < ε_θe}; with hysteresis the set grows by (1 + h) once inside."""
    xp = backend(nav.rho, nav.theta_e)
    enter: Flag = (nav.rho < gains.eps_p) & (xp.abs(nav.theta_e) < gains.eps_theta)
    if hysteresis <= 0.0:
        return enter
    grow = 1.0 + hysteresis
    stay = (nav.rho < gains.eps_p * grow) & (xp.abs(nav.theta_e) < gains.eps_theta * grow)
    inside: Flag = xp.where(was_local, stay, enter)
    return inside
