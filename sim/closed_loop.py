"""The offline closed loop: controller sampled every ``control_period`` with zero-order hold, the plant (and,
when present, the PLC's motor loops) integrated every ``plant_step``.

One loop body serves a single run (Python floats, with a recorded trajectory) and a batch (numpy arrays, one
element per run); both call the same controller step (``services.controller.controllers``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from services.common.numeric import Real, wrap_angle
from services.controller.command import Command, Goal2D
from services.controller.controllers import controller
from services.controller.modes import Mode
from services.controller.params import ControlParams
from sim.disturbances import InputDisturbance, MeasurementNoise, NoiseDraw, draw_noise
from sim.motors import MotorLimits, MotorState, motors_step
from sim.plant import kinematics_step

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a run except its seed."""

    name: str
    start: Pose
    goal: Pose = (0.0, 0.0, 0.0)
    params: ControlParams = field(default_factory=ControlParams)
    duration: float = 30.0
    control_period: float = 0.1
    plant_step: float = 0.01
    measurement: MeasurementNoise = field(default_factory=MeasurementNoise)
    disturbance: InputDisturbance = field(default_factory=InputDisturbance)
    motors: MotorLimits | None = None
    """``None``: ideal actuators (the paper's simulation)."""
    tolerance: tuple[float, float] = (0.05, 0.05)
    """(m, rad) within which the true pose counts as at the goal."""
    tail_window: float = 10.0
    """Seconds at the end over which steering variation is summed."""
    starts: tuple[Pose, ...] = ()
    """Start poses of a Monte Carlo batch (run i takes starts[i % len]); empty: every run uses ``start``."""
    description: str = ""

    def __post_init__(self) -> None:
        if self.control_period <= 0 or self.plant_step <= 0 or self.duration <= 0:
            raise ValueError("duration, control_period and plant_step must be > 0")
        if self.plant_step > 0.01 + 1e-12:
            raise ValueError("plant_step must be <= 10 ms")
        ratio = self.control_period / self.plant_step
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError("control_period must be a whole number of plant steps")
        if self.motors is not None and abs(self.motors.cycle - self.plant_step) > 1e-12:
            raise ValueError("the motor model runs at the plant step: motors.cycle must equal plant_step")

    @property
    def steps(self) -> int:
        return round(self.duration / self.control_period)

    @property
    def substeps(self) -> int:
        return round(self.control_period / self.plant_step)


class Metrics:
    """Online run metrics, updated once per control step (floats or arrays)."""

    def __init__(self, scenario: Scenario, shape: tuple[int, ...]) -> None:
        self.scenario = scenario
        self.tail_start = scenario.steps - round(scenario.tail_window / scenario.control_period)
        zeros: Callable[[], Any] = (lambda: np.zeros(shape)) if shape else (lambda: 0.0)
        self.tail_variation: Any = zeros()
        self.tail_speed: Any = zeros()
        self.local_steps: Any = zeros()
        self.switches: Any = zeros()
        self.last_outside: Any = zeros()
        self.previous_delta: Any = None
        self.previous_local: Any = None

    def sample(self, k: int, t: float, x: Real, y: Real, theta: Real, command: Command) -> None:
        local = np.equal(command.mode, Mode.LOCAL)
        if self.previous_delta is not None and k >= self.tail_start:
            self.tail_variation = self.tail_variation + np.abs(command.delta - self.previous_delta)
        if k >= self.tail_start:
            self.tail_speed = np.maximum(self.tail_speed, np.abs(command.v))
        if self.previous_local is not None:
            self.switches = self.switches + (local != self.previous_local)
        self.local_steps = self.local_steps + local
        self.previous_delta, self.previous_local = command.delta, local
        err_p, err_h = goal_error(self.scenario.goal, x, y, theta)
        inside = (err_p <= self.scenario.tolerance[0]) & (err_h <= self.scenario.tolerance[1])
        self.last_outside = np.where(inside, self.last_outside, t + self.scenario.control_period)

    def result(self, x: Real, y: Real, theta: Real) -> dict[str, Any]:
        err_p, err_h = goal_error(self.scenario.goal, x, y, theta)
        tol_p, tol_h = self.scenario.tolerance
        converged = (err_p <= tol_p) & (err_h <= tol_h)
        return {
            "final_x": x,
            "final_y": y,
            "final_theta": theta,
            "error_position": err_p,
            "error_orientation": err_h,
            "steering_variation_tail": self.tail_variation,
            "speed_tail_max": self.tail_speed,
            "local_fraction": self.local_steps / self.scenario.steps,
            "switches": self.switches,
            "converged": converged,
            "time_to_goal": np.where(converged, self.last_outside, np.nan),
        }


def goal_error(goal: Pose, x: Real, y: Real, theta: Real) -> tuple[Real, Real]:
    """Distance to the goal position and |heading error|."""
    return np.hypot(np.subtract(x, goal[0]), np.subtract(y, goal[1])), np.abs(wrap_angle(np.subtract(theta, goal[2])))


SampleHook = Callable[[int, float, tuple[Real, Real, Real], tuple[Real, Real, Real], Command, MotorState], None]


def _loop(
    scenario: Scenario,
    start: tuple[Real, Real, Real],
    noise: NoiseDraw,
    shape: tuple[int, ...],
    on_sample: SampleHook | None = None,
) -> dict[str, Any]:
    """The closed loop shared by single runs and batches. ``noise`` rows are control steps (last axis: runs)."""
    params, motors = scenario.params, scenario.motors
    goal = Goal2D(*scenario.goal, tolerance=scenario.tolerance)
    x, y, theta = start
    law = controller(params.controller)
    law_state = law.initial_state(shape)
    motor_state = MotorState() if not shape else MotorState(*(np.zeros(shape) for _ in range(4)))
    metrics = Metrics(scenario, shape)
    dt, substeps = scenario.plant_step, scenario.substeps
    wheelbase = params.gains.l
    for k in range(scenario.steps):
        t = k * scenario.control_period
        meas = noise.measurement[k]
        measured = (x + meas[0], y + meas[1], wrap_angle(theta + meas[2]))
        odometry = (motor_state.v, motor_state.delta) if motors is not None else None
        law_state, command = law.step(law_state, measured, goal, params, scenario.control_period, odometry)
        metrics.sample(k, t, x, y, theta, command)
        if on_sample is not None:
            on_sample(k, t, (x, y, theta), measured, command, motor_state)
        eps_v, eps_delta, slip = noise.inputs[k]
        for _ in range(substeps):
            if motors is None:
                v_wheel, delta_wheel, speed_error = command.v, command.delta, eps_v
            else:
                motor_state = motors_step(motor_state, command.v, command.delta, motors)
                v_wheel, delta_wheel = motor_state.v, motor_state.delta
                # A wheel held by the brake does not move under a speed disturbance (as in ``sim.fleet``).
                speed_error = np.where(np.equal(v_wheel, 0.0), 0.0, eps_v)
            x, y, theta = kinematics_step(
                x, y, theta, v_wheel * (1.0 - slip) + speed_error, delta_wheel + eps_delta, dt, wheelbase
            )
    return metrics.result(x, y, theta)


TRAJECTORY_COLUMNS = (
    "t", "x", "y", "theta", "x_meas", "y_meas", "theta_meas", "v_cmd", "delta_cmd", "v_wheel", "delta_wheel",
    "mode", "rho", "phi", "alpha", "theta_e", "V_g", "V_l",
)  # fmt: skip


@dataclass
class RunResult:
    scenario: Scenario
    seed: int
    metrics: dict[str, Any]
    trajectory: dict[str, NDArray[np.float64]]

    def summary(self) -> dict[str, Any]:
        """The ``forkfleet sim --json`` object."""
        m = self.metrics
        tol_p, tol_h = self.scenario.tolerance
        ttg = float(m["time_to_goal"])
        return {
            "scenario": self.scenario.name,
            "controller": self.scenario.params.controller,
            "seed": self.seed,
            "start": dict(zip(("x", "y", "theta"), self.scenario.start, strict=True)),
            "goal": dict(zip(("x", "y", "theta"), self.scenario.goal, strict=True)),
            "final": {"x": float(m["final_x"]), "y": float(m["final_y"]), "theta": float(m["final_theta"])},
            "error": {"position": float(m["error_position"]), "orientation": float(m["error_orientation"])},
            "steering_variation_tail": float(m["steering_variation_tail"]),
            "speed_tail_max": float(m["speed_tail_max"]),
            "local_fraction": float(m["local_fraction"]),
            "switches": int(m["switches"]),
            "duration": self.scenario.duration,
            "converged": bool(m["converged"]),
            "tolerance": {"position": tol_p, "orientation": tol_h},
            "time_to_goal": None if math.isnan(ttg) else round(ttg, 6),
        }


def _recorder(scenario: Scenario, columns: dict[str, list[float]]) -> SampleHook:
    """A sample hook appending every control step to ``columns``."""

    def record(
        k: int,
        t: float,
        truth: tuple[Real, Real, Real],
        meas: tuple[Real, Real, Real],
        cmd: Command,
        motor: MotorState,
    ) -> None:
        v_wheel = cmd.v if scenario.motors is None else motor.v
        delta_wheel = cmd.delta if scenario.motors is None else motor.delta
        values = (
            t,
            *truth,
            *meas,
            cmd.v,
            cmd.delta,
            v_wheel,
            delta_wheel,
            cmd.mode,
            cmd.nav.rho,
            cmd.nav.phi,
            cmd.nav.alpha,
            cmd.nav.theta_e,
            cmd.V_g,
            cmd.V_l,
        )
        for name, value in zip(TRAJECTORY_COLUMNS, values, strict=True):
            columns[name].append(float(value))

    return record


def simulate(scenario: Scenario, seed: int = 0, index: int = 0, start: Pose | None = None) -> RunResult:
    """One run (scalar arithmetic), with its trajectory sampled at every control step."""
    noise = draw_noise(seed, index, scenario.steps, scenario.measurement, scenario.disturbance)
    columns: dict[str, list[float]] = {name: [] for name in TRAJECTORY_COLUMNS}
    record = _recorder(scenario, columns)

    initial = start if start is not None else start_pose(scenario, index)
    metrics = _loop(scenario, initial, noise, (), record)
    trajectory = {name: np.asarray(values) for name, values in columns.items()}
    return RunResult(scenario, seed, metrics, trajectory)


def simulate_with_noise(scenario: Scenario, noise: NoiseDraw, start: Pose, seed: int = 0) -> RunResult:
    """One run with the given per-step measurement errors and input disturbances (what-if replay feeds the
    residuals and disturbance estimates of a recording here)."""
    if noise.measurement.shape != (scenario.steps, 3) or noise.inputs.shape != (scenario.steps, 3):
        raise ValueError(f"noise must have {scenario.steps} rows of 3 columns")
    columns: dict[str, list[float]] = {name: [] for name in TRAJECTORY_COLUMNS}
    metrics = _loop(scenario, start, noise, (), _recorder(scenario, columns))
    return RunResult(scenario, seed, metrics, {name: np.asarray(values) for name, values in columns.items()})


def start_pose(scenario: Scenario, index: int) -> Pose:
    """The start pose of run ``index``: from ``starts`` when the scenario has a set, else ``start``."""
    return scenario.starts[index % len(scenario.starts)] if scenario.starts else scenario.start


@dataclass
class BatchResult:
    scenario: Scenario
    seed: int
    starts: NDArray[np.float64]
    metrics: dict[str, NDArray[Any]]

    @property
    def runs(self) -> int:
        return int(self.starts.shape[0])


def _runs_last(per_run: list[NDArray[np.float64]], block: int = 256) -> NDArray[np.float64]:
    """``np.stack(per_run, axis=-1)``, copied a block of runs at a time: one (steps, 3) array per run becomes
    (steps, 3, runs). Stacking straight into the last axis writes every value a chunk's width away from the last
    (5× slower at 8192 runs)."""
    out = np.empty((*per_run[0].shape, len(per_run)))
    for first in range(0, len(per_run), block):
        runs = np.stack(per_run[first : first + block], axis=0)
        out[..., first : first + len(runs)] = np.moveaxis(runs, 0, -1)
    return out


BATCH_CHUNK = 8192
"""Runs per numpy pass in ``simulate_batch``: a few MB of temporaries, and numpy's per-call cost spread over
enough trucks (2048 a chunk was ~12 % slower)."""


def simulate_batch(scenario: Scenario, runs: int, seed: int = 0, chunk: int = BATCH_CHUNK) -> BatchResult:
    """``runs`` runs vectorised over numpy arrays; run i equals ``simulate(scenario, seed, index=i)``."""
    if runs < 1:
        raise ValueError("runs must be >= 1")
    starts = np.array([start_pose(scenario, i) for i in range(runs)], dtype=float)
    parts: list[dict[str, NDArray[Any]]] = []
    for first in range(0, runs, chunk):
        indices = range(first, min(first + chunk, runs))
        draws = [draw_noise(seed, i, scenario.steps, scenario.measurement, scenario.disturbance) for i in indices]
        noise = NoiseDraw(
            measurement=_runs_last([d.measurement for d in draws]),
            inputs=_runs_last([d.inputs for d in draws]),
        )
        block = starts[first : first + len(indices)]
        start = (block[:, 0].copy(), block[:, 1].copy(), block[:, 2].copy())
        result = _loop(scenario, start, noise, (len(indices),))
        parts.append({name: np.asarray(value) for name, value in result.items()})
    metrics = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    return BatchResult(scenario, seed, starts, metrics)
