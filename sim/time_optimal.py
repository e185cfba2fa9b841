"""The fastest arrival the truck can physically make, with everything T* leaves out.

``sim.time_limit``'s T* is the bang–bang time over the drive wheel's shortest path: it lets the truck slide
sideways and turn its wheel in no time. This module solves the real problem: the paper's kinematics (the front
axle moves only along the heading), the drive's acceleration, braking and speed limit, the steering stop, rate and
acceleration, from rest with the wheel straight to rest at the goal pose. It is a minimum-time optimal control
problem, solved by direct multiple shooting (RK4 over piecewise-constant controls) with IPOPT through CasADi.

The problem has many local optima (which way round, forwards or in reverse, with or without a shunt), so 16 to 32
initial guesses are solved on a coarse grid and the quickest few again on the fine one. Noise-free, open loop and
with perfect knowledge, the answer is a floor no controller can beat, up to the solver missing a quicker optimum:
it is the least time the solver found, an upper bound on the true least time.

CasADi is an optional dependency (``pip install 'forkfleet[floor]'``); nothing else in the project needs it.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from schemas.vehicle import PAPER_TRUCK
from services.common.numeric import wrap_angle
from sim.motors import MotorLimits

Pose = tuple[float, float, float]
SMOOTH_SPEED = 1e-3
"""m/s: the acceleration limit applies to speeding up (a·v > 0) and braking to slowing down, at both ends of each
interval; |v| is smoothed by this much so the solver sees a differentiable constraint. An interval in which the
wheel reverses is held to the acceleration limit throughout (a few hundredths of a second per reversal)."""
MAX_ITER = 1000
"""IPOPT iterations a solve may take before its guess counts as not converging."""
COARSE_INTERVALS = 20
"""Intervals every initial guess is first solved on (fast, and enough to rank them)."""
REFINED = 3
"""How many of the quickest coarse solutions are solved again on the fine grid."""
END_POSE_CHECK = (0.002, 0.002)
"""(m, rad): a solution's controls, integrated again ten times finer, must end this close to the goal."""


@dataclass(frozen=True)
class TruckLimits:
    """What the time-optimal truck may do, SI units."""

    wheelbase: float = PAPER_TRUCK.geometry.wheelbase
    accel: float = PAPER_TRUCK.drive.accel
    braking: float = PAPER_TRUCK.drive.braking
    v_max: float = PAPER_TRUCK.drive.v_max
    steer_max: float = PAPER_TRUCK.steering.delta_max
    steer_rate: float = PAPER_TRUCK.steering.rate
    steer_accel: float = PAPER_TRUCK.steering.accel

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if self.steer_max >= math.pi / 2:
            raise ValueError(f"steer_max must be below pi/2, got {self.steer_max!r}")

    @classmethod
    def for_motors(cls, wheelbase: float, v_max: float, motors: MotorLimits | None) -> TruckLimits:
        """A simulated truck's limits: its motor model's (the paper's truck's without one), the speed it is allowed
        capped at the motor's top speed, as T* takes them."""
        limits = motors or MotorLimits()
        return cls(
            wheelbase=wheelbase,
            accel=limits.drive_accel,
            braking=limits.drive_decel,
            v_max=min(v_max, limits.drive_speed_max),
            steer_max=limits.steer_max,
            steer_rate=limits.steer_rate,
            steer_accel=limits.steer_accel,
        )


@dataclass(frozen=True)
class Arrival:
    """A time-optimal arrival in the goal's frame (the goal at the origin, heading 0)."""

    time: float
    """s from rest at the start to rest at the goal."""
    states: NDArray[np.float64]
    """(6, n + 1): x, y, θ, wheel speed v, steering δ, steering rate, at each interval's ends."""
    controls: NDArray[np.float64]
    """(2, n): the wheel's acceleration and the steering's, held over each interval."""

    @property
    def reverses(self) -> int:
        """How often the wheel's direction of travel changes."""
        v = self.states[3]
        signs = np.sign(v[np.abs(v) > 0.02])
        return int(np.count_nonzero(np.diff(signs)))


def in_goal_frame(start: Pose, goal: Pose) -> Pose:
    """``start`` seen from ``goal`` (the problem is the same wherever the goal is)."""
    dx, dy = start[0] - goal[0], start[1] - goal[1]
    c, s = math.cos(goal[2]), math.sin(goal[2])
    return (c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(start[2] - goal[2])))


def _rate(state: Any, control: Any, wheelbase: float, symbolic: bool) -> Any:
    """The state's rate of change: the paper's kinematics, the drive's and the steering's integrators. On CasADi
    symbols for the solver, or on numpy floats for the check that does without it."""
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    stack: Callable[..., Any]
    if symbolic:
        import casadi as ca

        cos, sin, stack = ca.cos, ca.sin, ca.vertcat
    else:
        cos, sin, stack = math.cos, math.sin, lambda *rows: np.array(rows)
    theta, v, delta, delta_rate = state[2], state[3], state[4], state[5]
    return stack(
        v * cos(theta) * cos(delta),
        v * sin(theta) * cos(delta),
        -(v / wheelbase) * sin(delta),
        control[0],
        delta_rate,
        control[1],
    )


def _rk4(state: Any, control: Any, dt: Any, wheelbase: float, symbolic: bool = True) -> Any:
    """One RK4 step with the control held."""
    k1 = _rate(state, control, wheelbase, symbolic)
    k2 = _rate(state + dt / 2 * k1, control, wheelbase, symbolic)
    k3 = _rate(state + dt / 2 * k2, control, wheelbase, symbolic)
    k4 = _rate(state + dt * k3, control, wheelbase, symbolic)
    return state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass(frozen=True)
class _Problem:
    """The NLP for one truck and one number of intervals, built once: decision vector [states, controls, time],
    parameters [x0, y0, θ0, θ_end]."""

    solver: Any
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    g_lower: NDArray[np.float64]
    g_upper: NDArray[np.float64]
    n: int


@functools.lru_cache(maxsize=8)
def _problem(limits: TruckLimits, n: int) -> _Problem:
    import casadi as ca

    states, controls, duration = ca.SX.sym("x", 6, n + 1), ca.SX.sym("u", 2, n), ca.SX.sym("t")
    start = ca.SX.sym("p", 4)
    dt = duration / n
    dynamics, accel = [], []
    for k in range(n):
        dynamics.append(states[:, k + 1] - _rk4(states[:, k], controls[:, k], dt, limits.wheelbase))
        a = controls[0, k]
        for v in (states[3, k], states[3, k + 1]):  # both ends: from rest, v is 0 at the first
            magnitude = ca.sqrt(v * v + SMOOTH_SPEED**2)
            accel += [a * v - limits.accel * magnitude, a * v + limits.braking * magnitude]
    ends = [states[:3, 0] - start[:3], states[3:, 0], states[:2, n], states[2, n] - start[3], states[3, n]]
    g = ca.vertcat(*dynamics, *accel, *ends)
    w = ca.vertcat(ca.vec(states), ca.vec(controls), duration)
    solver = ca.nlpsol(
        "arrival",
        "ipopt",
        {"x": w, "p": start, "f": duration, "g": g},
        {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "max_iter": MAX_ITER, "tol": 1e-6}},
    )
    state_low = np.array([-np.inf, -np.inf, -np.inf, -limits.v_max, -limits.steer_max, -limits.steer_rate])
    drive = max(limits.accel, limits.braking)
    control_low = np.array([-drive, -limits.steer_accel])
    lower = np.concatenate([np.tile(state_low, n + 1), np.tile(control_low, n), [0.1]])
    upper = np.concatenate([np.tile(-state_low, n + 1), np.tile(-control_low, n), [600.0]])
    g_lower = np.concatenate([np.zeros(6 * n), np.tile([-np.inf, 0.0], 2 * n), np.zeros(10)])
    g_upper = np.concatenate([np.zeros(6 * n), np.tile([0.0, np.inf], 2 * n), np.zeros(10)])
    return _Problem(solver, lower, upper, g_lower, g_upper, n)


def _guess(
    start: Pose, heading_end: float, forwards: bool, head_for_goal: bool, n: int, shunt: bool = False
) -> NDArray[np.float64]:
    """States along the straight line from the start, the heading turned evenly (or towards the goal on the way,
    facing it forwards or backing to it in reverse), the wheel at half speed one way (or, ``shunt``, one way and
    then the other)."""
    along = np.linspace(0.0, 1.0, n + 1)
    headings = start[2] + (heading_end - start[2]) * along
    if head_for_goal:
        bearing = math.atan2(-start[1], -start[0]) + (0.0 if forwards else math.pi)
        bearing = heading_end + float(wrap_angle(bearing - heading_end))
        middle = np.minimum(1.0, 3.0 * np.minimum(along, 1.0 - along))
        headings = headings + (bearing - headings) * middle
    states = np.zeros((6, n + 1))
    states[0], states[1], states[2] = start[0] * (1 - along), start[1] * (1 - along), headings
    states[3] = (0.5 if forwards else -0.5) * np.sin((2.0 if shunt else 1.0) * np.pi * along)
    return states


def _solve(
    start: Pose,
    heading_end: float,
    guess: NDArray[np.float64],
    time_guess: float,
    problem: _Problem,
    controls_guess: NDArray[np.float64] | None = None,
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]] | None:
    """One solve from one initial guess: (time, states, controls), or None when IPOPT does not converge."""
    n = problem.n
    controls_w0 = np.zeros(2 * n) if controls_guess is None else controls_guess.T.ravel()
    w0 = np.concatenate([guess.T.ravel(), controls_w0, [time_guess]])
    found = problem.solver(
        x0=w0,
        p=[start[0], start[1], start[2], heading_end],
        lbx=problem.lower,
        ubx=problem.upper,
        lbg=problem.g_lower,
        ubg=problem.g_upper,
    )
    if not problem.solver.stats()["success"]:
        return None
    w = np.asarray(found["x"], dtype=float).ravel()
    states = w[: 6 * (n + 1)].reshape(n + 1, 6).T
    controls = w[6 * (n + 1) : 6 * (n + 1) + 2 * n].reshape(n, 2).T
    return float(w[-1]), states, controls


def integrate(start: Pose, arrival: Arrival, limits: TruckLimits, finer: int = 10) -> NDArray[np.float64]:
    """The arrival's controls integrated again from ``start`` (numpy floats, ``finer`` RK4 steps per interval, not
    the solver's graph): the state at the end, to check that the solution stands on its own."""
    n = arrival.controls.shape[1]
    dt = arrival.time / n / finer
    state = np.array([*start, 0.0, 0.0, 0.0])
    for k in range(n):
        control = arrival.controls[:, k]
        for _ in range(finer):
            state = _rk4(state, control, dt, limits.wheelbase, symbolic=False)
    return state


def _resample(values: NDArray[np.float64], n: int, nodes: bool) -> NDArray[np.float64]:
    """A coarse solution's states (at ``nodes``) or controls (held over intervals) on ``n`` intervals."""
    if nodes:
        old = np.linspace(0.0, 1.0, values.shape[1])
        new = np.linspace(0.0, 1.0, n + 1)
        return np.array([np.interp(new, old, row) for row in values])
    index = np.minimum((np.arange(n) + 0.5) / n * values.shape[1], values.shape[1] - 1).astype(int)
    return values[:, index]


def fastest_arrival(
    start: Pose, goal: Pose = (0.0, 0.0, 0.0), limits: TruckLimits | None = None, intervals: int = 60
) -> Arrival | None:
    """The quickest arrival the solver finds from ``start`` to ``goal`` (in the goal's frame), or None when no
    guess converges. Every guess is solved on ``COARSE_INTERVALS``; the quickest ``REFINED`` are solved again on
    ``intervals``, and each of those must still end at the goal when its controls are integrated ten times finer."""
    if intervals < 4:
        raise ValueError(f"intervals must be >= 4, got {intervals}")
    limits = limits or TruckLimits()
    local = in_goal_frame(start, goal)
    turn = float(wrap_angle(-local[2]))
    ends = {local[2] + turn}
    if abs(turn) > 0.5:  # the long way round can be quicker when the short way needs a detour
        ends.add(local[2] + turn - math.copysign(2 * math.pi, turn))
    coarse, fine = _problem(limits, COARSE_INTERVALS), _problem(limits, intervals)
    guess = 2.0 * (math.hypot(local[0], local[1]) + limits.wheelbase * abs(turn)) / limits.v_max + 3.0
    candidates = []
    for heading_end in sorted(ends):
        for forwards, head_for_goal, shunt, stretch in itertools.product(
            (True, False), (False, True), (False, True), (0.5, 1.0)
        ):
            initial = _guess(local, heading_end, forwards, head_for_goal, COARSE_INTERVALS, shunt)
            solved = _solve(local, heading_end, initial, stretch * guess, coarse)
            if solved is not None:
                candidates.append((solved[0], heading_end, solved[1], solved[2]))
    best: Arrival | None = None
    for time_guess, heading_end, states, controls in sorted(candidates, key=lambda c: c[0])[:REFINED]:
        initial = _resample(states, intervals, nodes=True)
        solved = _solve(local, heading_end, initial, time_guess, fine, _resample(controls, intervals, nodes=False))
        if solved is None:
            continue
        arrival = Arrival(*solved)
        end = integrate(local, arrival, limits)
        off = math.hypot(end[0], end[1]), abs(float(wrap_angle(end[2])))
        if off[0] <= END_POSE_CHECK[0] and off[1] <= END_POSE_CHECK[1] and (best is None or arrival.time < best.time):
            best = arrival
    return best
