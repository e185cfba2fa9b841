"""Named scenarios: the paper's section 4.1 simulations, its section 4.2 experiment, and the ``ring``."""

from __future__ import annotations

import math
from dataclasses import replace

from services.controller.params import ControlParams, gain_set
from sim.closed_loop import Pose, Scenario
from sim.disturbances import (
    NAV200_NOISE,
    PAPER_CONSTANT_DISTURBANCE,
    PAPER_CONSTANT_NOISE,
    PAPER_RANDOM_DISTURBANCE,
    PAPER_RANDOM_NOISE,
    InputDisturbance,
    MeasurementNoise,
)
from sim.motors import MotorLimits

PAPER_SIM_START: Pose = (-3.0, 2.0, 0.0)
PAPER_EXPERIMENT_START: Pose = (-5.47, 2.19, -1.414)
RING_DISTANCES = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
RING_BEARINGS = 12
RING_HEADINGS = 12
CLOSE_DISTANCES = (0.2, 0.4, 0.6)
"""m: the close-range set's start distances (a truck re-docking after stopping short or turned), plus turns on the
spot at the goal itself."""


def ring_starts(
    distances: tuple[float, ...] = RING_DISTANCES,
    bearings: int = RING_BEARINGS,
    headings: int = RING_HEADINGS,
) -> tuple[Pose, ...]:
    """Start poses around a goal at the origin: every distance × bearing × heading (evenly spaced)."""
    poses = []
    for d in distances:
        for b in range(bearings):
            bearing = 2.0 * math.pi * b / bearings
            for h in range(headings):
                heading = -math.pi + 2.0 * math.pi * (h + 1) / headings
                poses.append((d * math.cos(bearing), d * math.sin(bearing), heading))
    return tuple(poses)


def close_starts() -> tuple[Pose, ...]:
    """Starts within 0.6 m of a goal at the origin: the ring's bearings and headings at ``CLOSE_DISTANCES``, and
    every heading but the goal's own at the goal (a turn on the spot)."""
    on_the_spot = {pose[2] for pose in ring_starts((1.0,), 1)} - {0.0}
    return ring_starts(CLOSE_DISTANCES) + tuple((0.0, 0.0, heading) for heading in sorted(on_the_spot))


def _paper_sim(name: str, noise: MeasurementNoise, disturbance: InputDisturbance, text: str) -> Scenario:
    return Scenario(
        name=name,
        start=PAPER_SIM_START,
        params=ControlParams(gains=gain_set("paper-sim")),
        duration=30.0,
        measurement=noise,
        disturbance=disturbance,
        tolerance=(0.05, 0.05),
        description=f"Section 4.1, start (-3, 2, 0), simulation gains, ideal actuators, {text}.",
    )


EXPERIMENT = Scenario(
    name="paper-experiment",
    start=PAPER_EXPERIMENT_START,
    params=ControlParams(gains=gain_set("paper-experiment")),
    duration=80.0,
    measurement=NAV200_NOISE,
    disturbance=InputDisturbance("uniform", 0.01, 0.01),
    motors=MotorLimits(),
    tolerance=(0.02, 0.01),
    description=(
        "Section 4.2, start (-5.47, 2.19, -1.414), experiment gains and limits, 80 s, NAV200-level noise "
        "(σ 8 mm, 0.1°), input disturbances ±0.01, the PLC motor model."
    ),
)


def _start_set(name: str, starts: tuple[Pose, ...], description: str) -> Scenario:
    """The experiment's truck, noise and motors from a set of start poses: 120 s each, at the goal within 0.01 m
    and 0.005 rad on ground truth."""
    return replace(
        EXPERIMENT,
        name=name,
        duration=120.0,
        starts=starts,
        start=starts[0],
        tolerance=(0.01, 0.005),
        description=description,
    )


SCENARIOS: dict[str, Scenario] = {
    "paper-sim-none": _paper_sim("paper-sim-none", MeasurementNoise(), InputDisturbance(), "no noise"),
    "paper-sim-random": _paper_sim(
        "paper-sim-random",
        PAPER_RANDOM_NOISE,
        PAPER_RANDOM_DISTURBANCE,
        "uniform random noise and disturbances ±0.01",
    ),
    "paper-sim-constant": _paper_sim(
        "paper-sim-constant",
        PAPER_CONSTANT_NOISE,
        PAPER_CONSTANT_DISTURBANCE,
        "constant noise and disturbances 0.01",
    ),
    "paper-experiment": EXPERIMENT,
    "ring": _start_set(
        "ring",
        ring_starts(),
        f"Start poses on a ring around the goal: distances {RING_DISTANCES} m × {RING_BEARINGS} bearings × "
        f"{RING_HEADINGS} headings; experiment gains, limits, noise and motors; 120 s; at the goal within "
        "0.01 m and 0.005 rad on ground truth.",
    ),
    "close-range": _start_set(
        "close-range",
        close_starts(),
        f"Start poses within 0.6 m of the goal: distances {CLOSE_DISTANCES} m × {RING_BEARINGS} bearings × "
        f"{RING_HEADINGS} headings, and every other heading at the goal itself (a turn on the spot); as the ring "
        "otherwise.",
    ),
}


def scenario(name: str) -> Scenario:
    """A named scenario; ``ValueError`` listing the known names otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
