"""What every controller takes and gives: the goal, the command, and the shape of a controller (its initial
state and its step). Floats for one truck, numpy arrays (one element per truck) for a batch."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray

from services.common.numeric import Real
from services.controller.law import Navigation
from services.controller.modes import ControllerKind, Reason
from services.controller.params import ControlParams

Pose = tuple[Real, Real, Real]
"""x, y (m) and θ (rad) in the map frame."""
Odometry = tuple[Real, Real]
"""The wheel's measured speed (m/s) and steering angle (rad)."""
Code = int | NDArray[np.int64]
"""An enum's value, or an array of them (one per truck)."""


@dataclass(frozen=True)
class Goal2D:
    x: Real
    y: Real
    theta: Real
    tolerance: tuple[float, float] | None = None
    """(m, rad) the goal asks for; ``robust`` settles inside a share of it (else inside its own settle band)."""


class Command(NamedTuple):
    """One sample's output: the saturated command and the signals behind it."""

    v: Real
    delta: Real
    mode: Code
    """A ``Mode``."""
    nav: Navigation
    V_g: Real
    V_l: Real
    reason: Code = Reason.NONE
    """The ``Reason`` of the last phase change (``robust``; the paper's laws give none)."""
    estimate: Pose | None = None
    """The pose the law ran on, when it is not the measurement (``robust``'s filter)."""


State = TypeVar("State")
Step = Callable[[State, Pose, Goal2D, ControlParams, float, "Odometry | None"], tuple[State, Command]]
"""``step(state, pose, goal, params, dt, odometry) -> (state, command)``: one sample, no I/O, no clock."""


@dataclass(frozen=True)
class Controller(Generic[State]):
    """A controller: how its memory starts (for a shape of trucks, () for one) and one sample of it."""

    kind: ControllerKind
    initial_state: Callable[[tuple[int, ...]], State]
    step: Step[State]
    summary: str
    gives_reasons: bool = False
    """Its commands carry the ``Reason`` of each phase change (else the mode change is the reason)."""
