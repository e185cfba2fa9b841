"""The paper's two controllers as step functions: ``hybrid`` (28), switching between the global (13) and local
(25) steering laws on Ω_l, and ``global`` (13) alone. Both run on the measurement (no filter) and, with the
``settle`` option, hold zero speed and their steering once inside a settle band for a dwell time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.common.numeric import SCALAR, Flag, Real, backend
from services.controller.command import Command, Goal2D, Odometry, Pose
from services.controller.law import (
    drive_speed,
    in_local_set,
    lyapunov_global,
    lyapunov_local,
    navigation,
    steer_global,
    steer_local,
)
from services.controller.modes import Mode
from services.controller.params import ControlParams


@dataclass(frozen=True)
class PaperState:
    """The paper's controllers' memory: inside Ω_l (for the hysteresis), and the settle state."""

    local: Flag = False
    settled: Flag = False
    settle_time: Real = 0.0
    delta_hold: Real = 0.0


def paper_initial_state(shape: tuple[int, ...] = ()) -> PaperState:
    """A fresh memory: global mode, not settled."""
    if shape == ():
        return PaperState()
    return PaperState(
        local=np.zeros(shape, dtype=bool),
        settled=np.zeros(shape, dtype=bool),
        settle_time=np.zeros(shape),
        delta_hold=np.zeros(shape),
    )


def hybrid_step(
    state: PaperState, pose: Pose, goal: Goal2D, params: ControlParams, dt: float, odometry: Odometry | None = None
) -> tuple[PaperState, Command]:
    """The hybrid law (28): δ_l inside Ω_l (with the hysteresis option), δ_g elsewhere. ``odometry`` is unused."""
    return _paper_step(state, pose, goal, params, dt, hybrid=True)


def global_step(
    state: PaperState, pose: Pose, goal: Goal2D, params: ControlParams, dt: float, odometry: Odometry | None = None
) -> tuple[PaperState, Command]:
    """The global law (13) everywhere. ``odometry`` is unused."""
    return _paper_step(state, pose, goal, params, dt, hybrid=False)


def _paper_step(
    state: PaperState, pose: Pose, goal: Goal2D, params: ControlParams, dt: float, hybrid: bool
) -> tuple[PaperState, Command]:
    gains, options = params.gains, params.options
    nav = navigation(*pose, goal.x, goal.y, goal.theta)
    xp = backend(nav.rho)
    v = drive_speed(nav, gains)
    local: Flag
    delta_raw: Real
    if hybrid:
        local = in_local_set(nav, gains, state.local, options.hysteresis)
        if xp is SCALAR:  # one truck: only the law in force (``where`` evaluates both)
            delta_raw = steer_local(nav, v, gains) if local else steer_global(nav, v, gains)
        else:
            delta_raw = xp.where(local, steer_local(nav, v, gains), steer_global(nav, v, gains))
    else:
        local = np.zeros(np.shape(nav.rho), dtype=bool) if np.ndim(nav.rho) else False
        delta_raw = steer_global(nav, v, gains)
    delta = xp.clip(delta_raw, -gains.delta_max, gains.delta_max)
    mode = xp.where(local, Mode.LOCAL, Mode.GLOBAL)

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
        mode = xp.where(settled, Mode.SETTLED, mode)

    new_state = PaperState(local=local, settled=settled, settle_time=settle_time, delta_hold=delta)
    command = Command(v=v, delta=delta, mode=mode, nav=nav, V_g=lyapunov_global(nav, gains), V_l=lyapunov_local(nav))
    return new_state, command
