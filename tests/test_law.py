"""The control law: equations, singularities, options, scalar/array agreement, properties."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.common.numeric import wrap_angle
from services.controller.command import Command, Goal2D
from services.controller.controllers import controller
from services.controller.law import (
    Navigation,
    drive_speed,
    in_local_set,
    navigation,
    steer_global,
    steer_local,
)
from services.controller.modes import Mode
from services.controller.paper_laws import PaperState, paper_initial_state
from services.controller.params import (
    ControlParams,
    Gains,
    NoiseBounds,
    Options,
    gain_set,
    thresholds_from_noise,
)


def initial_state(shape: tuple[int, ...] = ()) -> PaperState:
    return paper_initial_state(shape)


def update(  # type: ignore[no-untyped-def]
    state: PaperState, x, y, theta, goal: Goal2D, params: ControlParams, dt: float
) -> tuple[PaperState, Command]:
    """One sample of the controller ``params`` names (the paper's two laws here), as the closed loop runs it."""
    return controller(params.controller).step(state, (x, y, theta), goal, params, dt, None)


SIM = gain_set("paper-sim")
EXP = gain_set("paper-experiment")
coordinate = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-50.0, 50.0, allow_nan=False)


def test_wrap_angle_range() -> None:
    values = np.array([math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0, 7.0, -7.0])
    wrapped = wrap_angle(values)
    assert np.all(wrapped > -math.pi) and np.all(wrapped <= math.pi)
    assert wrapped[0] == pytest.approx(math.pi) and wrapped[1] == pytest.approx(math.pi)
    assert wrapped[5] == pytest.approx(7.0 - 2 * math.pi)


def test_navigation_variables_match_the_paper_definitions() -> None:
    nav = navigation(-3.0, 2.0, 0.3, 0.0, 0.0, 0.1)
    assert float(nav.rho) == pytest.approx(math.hypot(3, 2))
    assert float(nav.phi) == pytest.approx(math.atan2(-2, 3) - 0.1)
    assert float(nav.theta_e) == pytest.approx(0.2)
    assert float(nav.alpha) == pytest.approx(float(nav.phi) - 0.2)


def test_drive_law_and_saturation() -> None:
    nav = Navigation(rho=0.4, phi=0.0, alpha=0.5, theta_e=-0.5)
    assert float(drive_speed(nav, EXP)) == pytest.approx(0.5 * 0.4 * math.cos(0.5))
    far = Navigation(rho=10.0, phi=0.0, alpha=0.0, theta_e=0.0)
    assert float(drive_speed(far, EXP)) == EXP.v_max
    behind = Navigation(rho=10.0, phi=math.pi, alpha=math.pi, theta_e=0.0)
    assert float(drive_speed(behind, EXP)) == -EXP.v_max


def test_global_steering_equals_equation_13() -> None:
    rho, phi, alpha, v = 2.0, 0.3, -0.4, 0.7
    nav = Navigation(rho=rho, phi=phi, alpha=alpha, theta_e=phi - alpha)
    expected = -math.atan(
        EXP.l * (EXP.k_alpha * alpha / v + (alpha + EXP.k_phi * phi) * math.sin(alpha) / (rho * alpha))
    )
    assert float(steer_global(nav, v, EXP)) == pytest.approx(expected, abs=1e-12)
    printed = replace(EXP, steering_form="printed")
    expected_18 = -math.atan(
        EXP.l * (EXP.k_alpha * alpha / (EXP.k_v * v) + (alpha + EXP.k_phi * phi) * math.sin(alpha) / (rho * alpha))
    )
    assert float(steer_global(nav, v, printed)) == pytest.approx(expected_18, abs=1e-12)
    assert float(steer_global(nav, -v, EXP)) != pytest.approx(expected)


def test_printed_and_derived_forms_agree_when_k_v_is_one() -> None:
    nav = Navigation(rho=1.3, phi=-0.2, alpha=0.9, theta_e=-1.1)
    assert float(steer_global(nav, 0.4, SIM)) == pytest.approx(
        float(steer_global(nav, 0.4, replace(SIM, steering_form="printed")))
    )


def test_local_steering_equals_equation_25() -> None:
    nav = Navigation(rho=0.05, phi=0.01, alpha=0.0, theta_e=0.03)
    for v in (0.02, -0.02):
        assert float(steer_local(nav, v, EXP)) == pytest.approx(math.atan(EXP.l * EXP.k_theta * 0.03 / (EXP.k_v * v)))


def test_local_law_turns_heading_error_towards_zero_in_both_directions() -> None:
    # θ̇ = −v sin δ / l must have the opposite sign of θ_e whichever way the truck drives.
    for v in (0.05, -0.05):
        for theta_e in (0.04, -0.04):
            delta = float(steer_local(Navigation(0.05, 0.0, 0.0, theta_e), v, EXP))
            assert -v * math.sin(delta) / EXP.l * theta_e < 0


@pytest.mark.parametrize(
    ("rho", "alpha", "phi", "v"),
    [
        (0.0, 0.0, 0.0, 0.0),
        (0.0, 1.0, 0.5, 0.0),
        (1.0, 0.0, 0.0, 0.0),
        (1.0, math.pi / 2, 0.3, 0.0),
        (1e-300, 1e-300, 0.0, 1e-300),
        (5.0, math.pi, math.pi, -1.0),
        (1.0, 0.0, 0.0, 1.0),
    ],
)
def test_singular_points_give_finite_steering(rho: float, alpha: float, phi: float, v: float) -> None:
    nav = Navigation(rho=rho, phi=phi, alpha=alpha, theta_e=phi - alpha)
    for delta in (steer_global(nav, v, EXP), steer_local(nav, v, EXP)):
        assert math.isfinite(float(delta)) and abs(float(delta)) <= math.pi / 2


def test_at_the_goal_the_command_is_zero() -> None:
    _, cmd = update(initial_state(), 0.0, 0.0, 0.0, Goal2D(0.0, 0.0, 0.0), ControlParams(gains=EXP), 0.1)
    assert float(cmd.v) == 0.0 and float(cmd.delta) == 0.0 and int(cmd.mode) == Mode.LOCAL


def test_goal_behind_the_truck_steers_to_the_stop_as_the_paper_law_does() -> None:
    _, cmd = update(initial_state(), 1.0, 0.0, 0.0, Goal2D(0.0, 0.0, 0.0), ControlParams(gains=EXP), 0.1)
    assert float(cmd.v) < 0
    assert abs(float(cmd.delta)) == pytest.approx(EXP.delta_max)


def test_hybrid_switches_to_local_inside_omega_l_only() -> None:
    params = ControlParams(gains=EXP)
    _, inside = update(initial_state(), -0.05, 0.0, 0.02, Goal2D(0, 0, 0), params, 0.1)
    _, outside = update(initial_state(), -0.5, 0.0, 0.02, Goal2D(0, 0, 0), params, 0.1)
    _, wrong_heading = update(initial_state(), -0.05, 0.0, 0.2, Goal2D(0, 0, 0), params, 0.1)
    assert int(inside.mode) == Mode.LOCAL
    assert int(outside.mode) == Mode.GLOBAL and int(wrong_heading.mode) == Mode.GLOBAL
    _, global_only = update(
        initial_state(), -0.05, 0.0, 0.02, Goal2D(0, 0, 0), replace(params, controller="global"), 0.1
    )
    assert int(global_only.mode) == Mode.GLOBAL


def test_hysteresis_keeps_the_local_set_until_the_wider_boundary() -> None:
    nav = Navigation(rho=0.11, phi=0.0, alpha=0.0, theta_e=0.0)
    assert not in_local_set(nav, EXP, was_local=False, hysteresis=0.2)
    assert in_local_set(nav, EXP, was_local=True, hysteresis=0.2)
    assert not in_local_set(nav, EXP, was_local=True, hysteresis=0.0)
    far = Navigation(rho=0.13, phi=0.0, alpha=0.0, theta_e=0.0)
    assert not in_local_set(far, EXP, was_local=True, hysteresis=0.2)


def test_settle_holds_zero_speed_and_steering_until_released() -> None:
    options = Options(settle=True, settle_position=0.02, settle_heading=0.01, settle_dwell=0.3)
    params = ControlParams(gains=EXP, options=options)
    goal = Goal2D(0.0, 0.0, 0.0)
    state = initial_state()
    modes = []
    for k in range(6):
        state, cmd = update(state, -0.01, 0.001 * (-1) ** k, 0.005, goal, params, 0.1)
        modes.append(int(cmd.mode))
    assert modes[:2] == [Mode.LOCAL, Mode.LOCAL] and modes[-1] == Mode.SETTLED
    held = float(cmd.delta)
    state, cmd = update(state, -0.015, -0.004, 0.008, goal, params, 0.1)
    assert float(cmd.v) == 0.0 and float(cmd.delta) == held
    state, cmd = update(state, -0.2, 0.0, 0.0, goal, params, 0.1)
    assert int(cmd.mode) != Mode.SETTLED and float(cmd.v) > 0


def test_settle_is_off_by_default() -> None:
    state = initial_state()
    for _ in range(50):
        state, cmd = update(state, -0.001, 0.0, 0.001, Goal2D(0, 0, 0), ControlParams(gains=EXP), 0.1)
    assert int(cmd.mode) == Mode.LOCAL


def test_thresholds_from_noise_follow_the_inequalities() -> None:
    noise = NoiseBounds(position=0.01, heading=0.01, speed=0.01, steer=0.01, bearing_distance=1.0)
    derived = thresholds_from_noise(noise, SIM)
    assert derived.eps_rho == pytest.approx(math.sqrt(2) * 0.01)
    assert derived.eps_p == pytest.approx(derived.eps_rho + 0.01 / SIM.k_v)
    assert derived.eps_alpha == pytest.approx(math.asin(derived.eps_rho) + 0.01)
    assert derived.eps_theta == pytest.approx(((SIM.k_phi + 1) * derived.eps_alpha + derived.eps_p * 0.01) / SIM.k_phi)
    zero = thresholds_from_noise(NoiseBounds(0.0, 0.0, 0.0, 0.0), SIM)
    assert zero.eps_p == 0.0 and zero.eps_theta == 0.0
    with pytest.raises(ValueError, match="position"):
        thresholds_from_noise(NoiseBounds(-1.0, 0.0, 0.0, 0.0), SIM)


def test_bad_gains_are_refused() -> None:
    with pytest.raises(ValueError, match="k_v"):
        Gains(k_v=0.0)
    with pytest.raises(ValueError, match="delta_max"):
        Gains(delta_max=2.0)
    with pytest.raises(ValueError, match="unknown gain set"):
        gain_set("fast")
    with pytest.raises(ValueError, match="hysteresis"):
        Options(hysteresis=-1.0)


@settings(max_examples=400, deadline=None)
@given(
    x=coordinate,
    y=coordinate,
    theta=angle,
    gx=coordinate,
    gy=coordinate,
    gt=angle,
    controller=st.sampled_from(["hybrid", "global"]),
    gains=st.sampled_from([SIM, EXP]),
    form=st.sampled_from(["derived", "printed"]),
)
def test_law_returns_finite_saturated_commands_for_any_finite_input(
    x: float,
    y: float,
    theta: float,
    gx: float,
    gy: float,
    gt: float,
    controller: str,
    gains: Gains,
    form: str,
) -> None:
    params = ControlParams(controller=controller, gains=replace(gains, steering_form=form))  # type: ignore[arg-type]
    _, cmd = update(initial_state(), x, y, theta, Goal2D(gx, gy, gt), params, 0.1)
    v, delta = float(cmd.v), float(cmd.delta)
    assert math.isfinite(v) and abs(v) <= gains.v_max
    assert math.isfinite(delta) and abs(delta) <= gains.delta_max
    for value in (cmd.nav.rho, cmd.nav.phi, cmd.nav.alpha, cmd.nav.theta_e, cmd.V_g, cmd.V_l):
        assert math.isfinite(float(value))
    for value in (cmd.nav.phi, cmd.nav.alpha, cmd.nav.theta_e):
        assert -math.pi < float(value) <= math.pi


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(-100, 100),
    y=st.floats(-100, 100),
    theta=st.floats(-math.pi, math.pi),
    turns=st.integers(-3, 3).filter(lambda n: n != 0),
)
def test_navigation_is_invariant_to_adding_2pi_to_theta(x: float, y: float, theta: float, turns: int) -> None:
    a = navigation(x, y, theta, 0.5, -0.3, 0.2)
    b = navigation(x, y, theta + 2 * math.pi * turns, 0.5, -0.3, 0.2)
    assert float(a.rho) == float(b.rho)
    for u, w in ((a.theta_e, b.theta_e), (a.alpha, b.alpha)):
        diff = float(wrap_angle(float(u) - float(w)))
        assert abs(diff) < 1e-9


@pytest.mark.parametrize(
    "params",
    [
        ControlParams(gains=EXP),
        ControlParams(controller="global", gains=EXP),
        ControlParams(gains=EXP, options=Options(hysteresis=0.5, settle=True, settle_dwell=0.2)),
    ],
    ids=["hybrid", "global", "hybrid-settle"],
)
def test_float_backend_equals_array_backend(params: ControlParams) -> None:
    """The controller service runs the law on floats (``math``), the simulator on arrays (numpy): the same law.

    Each truck drives 60 samples towards the goal (so Ω_l, its hysteresis and the settle memory are crossed);
    the two backends agree to rounding (the libm and numpy may differ in the last bit), and floats stay floats.
    """
    rng = np.random.default_rng(5)
    n = 40
    xs, ys = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    ths = rng.uniform(-math.pi, math.pi, n)
    xs[:3], ys[:3] = 0.0, 0.0  # at the goal's position: ρ = 0
    xs[3:6], ys[3:6], ths[3:6] = 0.01, 0.005, 0.004  # inside Ω_l from the start
    goal = Goal2D(0.0, 0.0, 0.0)
    batch_state = initial_state((n,))
    one_states = [initial_state() for _ in range(n)]
    modes_seen = set()
    for _ in range(60):
        batch_state, batch = update(batch_state, xs, ys, ths, goal, params, 0.1)
        for i in range(n):
            one_states[i], one = update(one_states[i], float(xs[i]), float(ys[i]), float(ths[i]), goal, params, 0.1)
            assert type(one.v) is float and type(one.delta) is float
            assert one.v == pytest.approx(batch.v[i], rel=1e-12, abs=1e-12)  # type: ignore[index]
            assert one.delta == pytest.approx(batch.delta[i], rel=1e-12, abs=1e-12)  # type: ignore[index]
            assert one.V_g == pytest.approx(batch.V_g[i], rel=1e-12, abs=1e-12)  # type: ignore[index]
            assert int(one.mode) == batch.mode[i]  # type: ignore[index]
            modes_seen.add(int(one.mode))
        # A crude step of the kinematics (same for both), so the memory sees a trajectory.
        v, delta = np.asarray(batch.v), np.asarray(batch.delta)
        xs = xs + 0.1 * v * np.cos(ths)
        ys = ys + 0.1 * v * np.sin(ths)
        ths = ths + 0.1 * v * np.tan(delta) / EXP.l
    assert (Mode.LOCAL in modes_seen) == (params.controller == "hybrid")
    assert (Mode.SETTLED in modes_seen) == params.options.settle
