"""Kinematics, the motor model and the noise draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.disturbances import (
    NAV200_NOISE,
    PAPER_CONSTANT_DISTURBANCE,
    PAPER_RANDOM_NOISE,
    InputDisturbance,
    MeasurementNoise,
    draw_noise,
)
from sim.motors import MotorLimits, MotorState, motors_step
from sim.plant import kinematics_step


def test_straight_line_at_zero_steering() -> None:
    x, y, th = 0.0, 0.0, math.pi / 4
    for _ in range(100):
        x, y, th = kinematics_step(x, y, th, 1.0, 0.0, 0.01)
    assert (float(x), float(y)) == pytest.approx((math.cos(math.pi / 4), math.sin(math.pi / 4)))
    assert float(th) == pytest.approx(math.pi / 4)


def test_constant_steering_drives_a_circle_of_the_kinematic_radius() -> None:
    # θ̇ = −v sin δ / l and the speed along the path is v cos δ, so the radius is l cos δ / sin δ.
    delta, l = 0.3, 1.2
    radius = l / math.tan(delta)
    period = 2 * math.pi * l / (1.0 * math.sin(delta))
    steps = round(period / 0.001)
    x, y, th = 0.0, 0.0, 0.0
    ys = []
    for _ in range(steps):
        x, y, th = kinematics_step(x, y, th, 1.0, delta, 0.001, l)
        ys.append(float(y))
    assert min(ys) == pytest.approx(-2 * radius, rel=1e-3)  # positive δ turns clockwise
    assert float(np.hypot(x, y)) < 1e-3


def test_drive_motor_respects_acceleration_and_braking_limits() -> None:
    limits = MotorLimits()
    state = MotorState()
    speeds = []
    for _ in range(400):
        state = motors_step(state, 1.0, 0.0, limits)
        speeds.append(float(state.v))
    steps = np.diff([0.0, *speeds]) / limits.cycle
    assert steps.max() <= limits.drive_accel + 1e-9
    assert speeds[-1] == pytest.approx(1.0, abs=2e-3)
    assert max(speeds) < 1.02, "the PI loop may overshoot a little, not more"
    distance, braking = 0.0, []
    for _ in range(300):
        state = motors_step(state, 0.0, 0.0, limits)
        braking.append(float(state.v))
        distance += float(state.v) * limits.cycle
    assert np.diff(braking).min() / limits.cycle >= -limits.drive_decel - 1e-9
    assert braking[-1] == 0.0
    assert distance == pytest.approx(limits.stopping_distance(1.0), rel=0.05)


def test_drive_deadband_keeps_the_truck_still() -> None:
    limits = MotorLimits(drive_deadband=0.01)
    state = MotorState()
    for _ in range(100):
        state = motors_step(state, 0.009, 0.0, limits)
    assert float(state.v) == 0.0
    for _ in range(100):
        state = motors_step(state, 0.02, 0.0, limits)
    assert float(state.v) == pytest.approx(0.02, abs=1e-3)


def test_steering_motor_respects_rate_acceleration_and_stop() -> None:
    limits = MotorLimits()
    state = MotorState()
    angles, rates = [], []
    for _ in range(400):
        state = motors_step(state, 0.0, 1.57, limits)
        angles.append(float(state.delta))
        rates.append(float(state.delta_rate))
    assert max(abs(r) for r in rates) <= limits.steer_rate + 1e-9
    changes = np.abs(np.diff([0.0, *rates]))
    # Every cycle but the one that lands on the target keeps to the acceleration limit.
    assert np.sort(changes)[-2] <= limits.steer_accel * limits.cycle + 1e-9
    assert changes.max() <= 1.5 * limits.steer_accel * limits.cycle
    assert angles[-1] == pytest.approx(limits.steer_max)
    assert max(angles) <= limits.steer_max


def test_motors_on_floats_equal_the_motors_on_arrays() -> None:
    """A PLC emulator steps one truck's motors on floats (``math``), the batch simulator on arrays (numpy)."""
    limits = MotorLimits()
    rng = np.random.default_rng(3)
    n = 6
    floats = [MotorState() for _ in range(n)]
    many = MotorState(*(np.zeros(n) for _ in range(4)))
    for k in range(400):  # through the deadband, the acceleration caps, the brake and the steering stop
        speed = rng.uniform(-1.6, 1.6, n) * (k % 50 < 35) + rng.uniform(-0.004, 0.004, n)
        steer = rng.uniform(-1.7, 1.7, n) * (k % 80 < 60)
        many = motors_step(many, speed, steer, limits)
        for i in range(n):
            floats[i] = motors_step(floats[i], float(speed[i]), float(steer[i]), limits)
            assert type(floats[i].v) is float and type(floats[i].delta) is float
    for i, one in enumerate(floats):
        for name in ("v", "v_integral", "delta", "delta_rate"):
            assert getattr(one, name) == pytest.approx(getattr(many, name)[i], rel=1e-9, abs=1e-12), name


def test_bad_limits_are_refused() -> None:
    with pytest.raises(ValueError, match="drive_accel"):
        MotorLimits(drive_accel=-1.0)


def test_noise_is_seeded_and_independent_of_the_batch() -> None:
    a = draw_noise(7, 3, 50, NAV200_NOISE, PAPER_CONSTANT_DISTURBANCE)
    b = draw_noise(7, 3, 50, NAV200_NOISE, PAPER_CONSTANT_DISTURBANCE)
    c = draw_noise(7, 4, 50, NAV200_NOISE, PAPER_CONSTANT_DISTURBANCE)
    assert np.array_equal(a.measurement, b.measurement)
    assert not np.array_equal(a.measurement, c.measurement)
    assert np.all(a.inputs[:, 0] == 0.01) and np.all(a.inputs[:, 1] == 0.01)


def test_noise_levels_and_kinds() -> None:
    uniform = draw_noise(0, 0, 5000, PAPER_RANDOM_NOISE, InputDisturbance("uniform", 0.01, 0.02))
    assert np.abs(uniform.measurement).max() <= 0.01
    assert np.abs(uniform.inputs[:, 1]).max() <= 0.02 and np.abs(uniform.inputs[:, 1]).max() > 0.015
    gauss = draw_noise(0, 0, 20000, NAV200_NOISE, InputDisturbance())
    assert np.std(gauss.measurement[:, 0]) == pytest.approx(0.008, rel=0.05)
    assert np.std(gauss.measurement[:, 2]) == pytest.approx(math.radians(0.1), rel=0.05)
    slip = draw_noise(0, 0, 1000, MeasurementNoise(), InputDisturbance("slip", 0.0, 0.0, 0.1))
    assert slip.inputs[:, 2].min() >= 0 and slip.inputs[:, 2].max() <= 0.1
    none = draw_noise(0, 0, 10, MeasurementNoise(), InputDisturbance())
    assert not none.measurement.any() and not none.inputs.any()
