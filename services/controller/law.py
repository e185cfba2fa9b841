"""The hybrid feedback control law of Widyotriatmo, Hong and Prayudhi (2010), as pure functions.

Every function works on Python floats (with ``math``) and, element-wise, on numpy arrays of any shape (a batch
of trucks), so the controller service and the vectorised simulator share one implementation
(``services.controller.backend`` picks the operations by the inputs' type).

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

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from services.controller.backend import SCALAR, Flag, Real, backend
from services.controller.params import ControlParams, Gains

MODE_GLOBAL = 0
MODE_LOCAL = 1
MODE_SETTLED = 2
MODE_STAGING = 3
MODE_NAMES = ("global", "local", "settled", "staging")


def wrap_angle(angle: Real) -> Real:
    """Wrap to (−π, π]."""
    xp = SCALAR if type(angle) is float else backend(angle)
    value = float(angle) if xp is SCALAR else np.asarray(angle, dtype=float)
    wrapped = np.pi - (np.pi - value) % (2.0 * np.pi)
    # % may round up to 2π for inputs just above −π; fold that case back to π.
    result: Real = xp.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    return result


@dataclass(frozen=True)
class Navigation:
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


@dataclass(frozen=True)
class LawState:
    """The controller's memory between samples (scalars for one truck, arrays for a batch)."""

    local: Flag = False
    settled: Flag = False
    settle_time: Real = 0.0
    delta_hold: Real = 0.0
    robust: Any = None
    """``robust`` only: its ``RobustState`` (created on the first sample)."""


def initial_state(shape: tuple[int, ...] = ()) -> LawState:
    """A fresh memory: global mode, not settled."""
    if shape == ():
        return LawState()
    return LawState(
        local=np.zeros(shape, dtype=bool),
        settled=np.zeros(shape, dtype=bool),
        settle_time=np.zeros(shape),
        delta_hold=np.zeros(shape),
    )


@dataclass(frozen=True)
class Command:
    """One sample's output: the saturated command and the signals behind it."""

    v: Real
    delta: Real
    mode: int | NDArray[np.int64]
    nav: Navigation
    V_g: Real
    V_l: Real


@dataclass(frozen=True)
class Goal2D:
    x: Real
    y: Real
    theta: Real
    tolerance: tuple[float, float] | None = None
    """(m, rad) the goal asks for; ``robust`` settles inside half of it (else inside its own settle band)."""


DIRECTION_HYSTERESIS = 0.6
"""Switch direction only when the other frame's cost is below this share of the current one's."""


def choose_reverse(was_reverse: Flag, x: Real, y: Real, theta: Real, goal: Goal2D, gains: Gains) -> Flag:
    """Drive in reverse when the reversed truck reaches the goal more cheaply (with hysteresis)."""
    forward = navigation(x, y, theta, goal.x, goal.y, goal.theta)
    backward = navigation(x, y, theta + np.pi, goal.x, goal.y, goal.theta + np.pi)
    xp = backend(forward.rho)
    cost_f = gains.k_phi * forward.phi**2 + forward.alpha**2
    cost_r = gains.k_phi * backward.phi**2 + backward.alpha**2
    switch_to_reverse = cost_r < DIRECTION_HYSTERESIS * cost_f
    switch_to_forward = cost_f < DIRECTION_HYSTERESIS * cost_r
    wanted = xp.where(was_reverse, xp.logical_not(switch_to_forward), switch_to_reverse)
    far = forward.rho > 2.0 * gains.eps_p
    reverse: Flag = xp.where(far, wanted, was_reverse)
    return reverse


def update(
    state: LawState,
    x: Real,
    y: Real,
    theta: Real,
    goal: Goal2D,
    params: ControlParams,
    dt: float,
    odometry: tuple[Real, Real] | None = None,
) -> tuple[LawState, Command]:
    """One control sample: measured pose in, new memory and command out (no I/O, no clock).

    ``hybrid`` and ``global`` are the paper's laws on the measurement. ``robust`` (beyond the paper, see
    ``services.controller.robust``) runs the hybrid law on a filtered pose with direction choice, stall escape,
    re-approach and a settled state; ``odometry`` (wheel speed, steering angle) feeds its filter, or it uses its
    last command.
    """
    if params.controller == "robust":
        return _update_robust(state, x, y, theta, goal, params, dt, odometry)
    gains, options = params.gains, params.options
    nav = navigation(x, y, theta, goal.x, goal.y, goal.theta)
    xp = backend(nav.rho)
    v = drive_speed(nav, gains)
    local: Flag
    delta_raw: Real
    if params.controller == "hybrid":
        local = in_local_set(nav, gains, state.local, options.hysteresis)
        if xp is SCALAR:  # one truck: only the law in force (``where`` evaluates both)
            delta_raw = steer_local(nav, v, gains) if local else steer_global(nav, v, gains)
        else:
            delta_raw = xp.where(local, steer_local(nav, v, gains), steer_global(nav, v, gains))
    else:
        local = np.zeros(np.shape(nav.rho), dtype=bool) if np.ndim(nav.rho) else False
        delta_raw = steer_global(nav, v, gains)
    delta = xp.clip(delta_raw, -gains.delta_max, gains.delta_max)
    mode = xp.where(local, MODE_LOCAL, MODE_GLOBAL)

    settled: Flag = state.settled
    settle_time: Real = state.settle_time
    if options.settle:
        err_p, err_h = nav.rho, xp.abs(nav.theta_e)
        inside = (err_p < options.settle_position) & (err_h < options.settle_heading)
        settle_time = xp.where(inside, state.settle_time + dt, 0.0)
        release = options.settle_release
        outside = (err_p > release * options.settle_position) | (err_h > release * options.settle_heading)
        settled = (state.settled & xp.logical_not(outside)) | (settle_time >= options.settle_dwell)
        v = xp.where(settled, 0.0, v)
        delta = xp.where(settled, state.delta_hold, delta)
        mode = xp.where(settled, MODE_SETTLED, mode)

    new_state = LawState(local=local, settled=settled, settle_time=settle_time, delta_hold=delta)
    command = Command(v=v, delta=delta, mode=mode, nav=nav, V_g=lyapunov_global(nav, gains), V_l=lyapunov_local(nav))
    return new_state, command


def _update_robust(
    state: LawState,
    x: Real,
    y: Real,
    theta: Real,
    goal: Goal2D,
    params: ControlParams,
    dt: float,
    odometry: tuple[Real, Real] | None,
) -> tuple[LawState, Command]:
    from services.controller.robust import robust_initial_state, robust_update

    inner = state.robust if state.robust is not None else robust_initial_state(np.shape(x))
    inner, out = robust_update(inner, x, y, theta, (goal.x, goal.y, goal.theta), params, dt, odometry, goal.tolerance)
    nav = Navigation(out.rho, out.phi, out.alpha, out.theta_e)
    scalar = np.ndim(x) == 0
    v, delta, mode = (float(out.v), float(out.delta), int(out.phase)) if scalar else (out.v, out.delta, out.phase)
    new_state = LawState(
        local=out.phase == MODE_LOCAL, settled=out.phase == MODE_SETTLED, delta_hold=delta, robust=inner
    )
    command = Command(
        v=v, delta=delta, mode=mode, nav=nav, V_g=lyapunov_global(nav, params.gains), V_l=lyapunov_local(nav)
    )
    return new_state, command
