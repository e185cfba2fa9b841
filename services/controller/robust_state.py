"""The robust controller's phases, the reasons it gives for changing them, and its memory between samples."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Array = Any
"""A float or a numpy array (one element per truck)."""

PHASE_APPROACH = 0
PHASE_LOCAL = 1
PHASE_SETTLED = 2
PHASE_STAGING = 3

REASON_NONE = 0
REASON_ENTERED_LOCAL = 1
REASON_LEFT_LOCAL = 2
REASON_ARRIVED = 3
REASON_DISTURBED = 4
REASON_HEADING_AT_GOAL = 5
REASON_STOPPED_OFF_TOLERANCE = 6
REASON_ON_STAGING = 7
REASON_STAGING_TIMEOUT = 8
REASON_OFF_AXIS = 9
REASON_TRIM = 10
REASONS = (
    "",
    "entered Ω_l",
    "left Ω_l",
    "inside the settle tolerance for the dwell time: zero speed, steering held",
    "pushed outside the release band: approaching again",
    "at the goal position with the heading outside Ω_l: re-approach from the staging pose",
    "stopped at the goal outside the tolerance: re-approach from the staging pose",
    "on the staging pose: approaching the goal along its axis",
    "staging pose not reached in time: approaching the goal",
    "off the goal's approach cone: going via the staging pose on its axis",
    "stopped at the goal with a small heading error: trimming it over a short move along the axis",
)


@dataclass(frozen=True)
class RobustState:
    """The robust controller's memory between samples."""

    phase: Array = PHASE_APPROACH
    reason: Array = REASON_NONE
    """The reason of the last phase change (index into ``REASONS``)."""
    reverse: Array = False
    est_x: Array = 0.0
    est_y: Array = 0.0
    est_theta: Array = 0.0
    est_ok: Array = False
    est_samples: Array = 0.0
    last_v: Array = 0.0
    last_delta: Array = 0.0
    odometry_v: Array = 0.0
    odometry_delta: Array = 0.0
    """The odometry of the previous sample (the prediction uses the mean over the interval)."""
    settle_time: Array = 0.0
    stopped_time: Array = 0.0
    phase_time: Array = 0.0
    staging_side: Array = 1.0
    """+1: staging pose behind the goal (approach forwards); −1: in front (approach in reverse)."""
    staging_distance: Array = 0.0
    """How far from the goal the current staging pose is, m."""
    reapproaches: Array = 0
    pivot: Array = False
    unwind: Array = False


def robust_initial_state(shape: tuple[int, ...] = ()) -> RobustState:
    if shape == ():
        return RobustState()
    zeros, false = np.zeros(shape), np.zeros(shape, dtype=bool)
    return RobustState(
        phase=np.zeros(shape, dtype=np.int64),
        reason=np.zeros(shape, dtype=np.int64),
        reverse=false,
        est_x=zeros,
        est_y=zeros,
        est_theta=zeros,
        est_ok=false,
        est_samples=zeros,
        last_v=zeros,
        last_delta=zeros,
        odometry_v=zeros,
        odometry_delta=zeros,
        settle_time=zeros,
        stopped_time=zeros,
        phase_time=zeros,
        staging_side=np.ones(shape),
        staging_distance=zeros,
        reapproaches=np.zeros(shape, dtype=np.int64),
        pivot=false,
        unwind=false,
    )


def where(condition: Array, a: Array, b: Array) -> Array:
    """``np.where``, typed loosely (the batch and the scalar paths share every line)."""
    return np.where(condition, a, b)


@dataclass(frozen=True)
class RobustOutput:
    v: Array
    delta: Array
    phase: Array
    rho: Array
    phi: Array
    alpha: Array
    theta_e: Array
    estimate: tuple[Array, Array, Array]
