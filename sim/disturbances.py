"""Input disturbances and measurement noise (section 2, 4.1), drawn per run from its own seed.

Every run's noise comes from ``numpy.random.default_rng([seed, index])`` and is drawn for the whole run at
once, so a run gives the same noise alone or inside a batch of any size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

MeasurementKind = Literal["none", "uniform", "gaussian", "constant"]
DisturbanceKind = Literal["none", "uniform", "constant", "slip"]

PAPER_LEVEL = 0.01
"""Section 4.1: |ε_x|, |ε_y|, |ε_θ|, |ε_v|, |ε_δ| ≤ 0.01."""
NAV200_POSITION = 0.008
"""NAV200 datasheet positioning accuracy, m."""
NAV200_HEADING = math.radians(0.1)
"""NAV200 datasheet angular accuracy, rad."""


@dataclass(frozen=True)
class MeasurementNoise:
    """Noise added to the measured pose: ±level (uniform), σ = level (gaussian) or +level (constant)."""

    kind: MeasurementKind = "none"
    position: float = 0.0
    heading: float = 0.0


@dataclass(frozen=True)
class InputDisturbance:
    """Disturbance on the applied inputs, held for one control period.

    ``uniform``: ε_v ∈ ±speed, ε_δ ∈ ±steer; ``constant``: ε_v = speed, ε_δ = steer; ``slip``: the wheel
    loses a share s ∈ [0, slip] of its speed, plus the uniform ε_δ.
    """

    kind: DisturbanceKind = "none"
    speed: float = 0.0
    steer: float = 0.0
    slip: float = 0.0


PAPER_RANDOM_NOISE = MeasurementNoise("uniform", PAPER_LEVEL, PAPER_LEVEL)
PAPER_CONSTANT_NOISE = MeasurementNoise("constant", PAPER_LEVEL, PAPER_LEVEL)
NAV200_NOISE = MeasurementNoise("gaussian", NAV200_POSITION, NAV200_HEADING)
PAPER_RANDOM_DISTURBANCE = InputDisturbance("uniform", PAPER_LEVEL, PAPER_LEVEL)
PAPER_CONSTANT_DISTURBANCE = InputDisturbance("constant", PAPER_LEVEL, PAPER_LEVEL)


@dataclass(frozen=True)
class NoiseDraw:
    """One run's noise, one row per control step."""

    measurement: NDArray[np.float64]
    """(steps, 3): ε_x, ε_y, ε_θ."""
    inputs: NDArray[np.float64]
    """(steps, 3): ε_v, ε_δ, slip share."""


def draw_noise(
    seed: int, index: int, steps: int, measurement: MeasurementNoise, disturbance: InputDisturbance
) -> NoiseDraw:
    """The noise of run ``index`` of a batch seeded with ``seed``."""
    rng = np.random.default_rng([seed, index])
    scale = np.array([measurement.position, measurement.position, measurement.heading])
    if measurement.kind == "uniform":
        meas = rng.uniform(-1.0, 1.0, (steps, 3)) * scale
    elif measurement.kind == "gaussian":
        meas = rng.standard_normal((steps, 3)) * scale
    elif measurement.kind == "constant":
        meas = np.broadcast_to(scale, (steps, 3)).copy()
    else:
        meas = np.zeros((steps, 3))
    inputs = np.zeros((steps, 3))
    if disturbance.kind == "uniform":
        inputs[:, :2] = rng.uniform(-1.0, 1.0, (steps, 2)) * [disturbance.speed, disturbance.steer]
    elif disturbance.kind == "constant":
        inputs[:, 0] = disturbance.speed
        inputs[:, 1] = disturbance.steer
    elif disturbance.kind == "slip":
        inputs[:, 1] = rng.uniform(-1.0, 1.0, steps) * disturbance.steer
        inputs[:, 2] = rng.uniform(0.0, 1.0, steps) * disturbance.slip
    return NoiseDraw(meas, inputs)
