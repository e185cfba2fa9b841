"""The robust controller's memory between samples: floats for one truck, numpy arrays (one element each) for a
batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.common.numeric import Flag, Real
from services.controller.modes import Mode, Reason

Count = int | np.ndarray
"""An integer, or an integer array (one element per truck)."""


@dataclass(frozen=True)
class RobustState:
    """What the robust controller remembers from one sample to the next."""

    phase: Count = Mode.GLOBAL
    """``Mode.GLOBAL`` (approach), ``LOCAL`` (corridor), ``STAGING`` or ``SETTLED``."""
    reason: Count = Reason.NONE
    """The reason of the last phase change."""
    reverse: Flag = False
    est_x: Real = 0.0
    est_y: Real = 0.0
    est_theta: Real = 0.0
    est_ok: Flag = False
    est_samples: Real = 0.0
    last_v: Real = 0.0
    last_delta: Real = 0.0
    odometry_v: Real = 0.0
    odometry_delta: Real = 0.0
    """The odometry of the previous sample (the prediction uses the mean over the interval)."""
    settle_time: Real = 0.0
    stopped_time: Real = 0.0
    phase_time: Real = 0.0
    staging_side: Real = 1.0
    """+1: staging pose behind the goal (approach forwards); −1: in front (approach in reverse)."""
    staging_distance: Real = 0.0
    """How far from the goal the current staging pose is, m."""
    reapproaches: Count = 0
    pivot: Flag = False
    unwind: Flag = False
    curve: Flag = False
    """Staging along the curved approach (``robust.curve``) ..."""
    curve_reverse: Flag = False
    """... in reverse."""


def robust_initial_state(shape: tuple[int, ...] = ()) -> RobustState:
    """A fresh memory: approaching, no estimate yet."""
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
        curve=false,
        curve_reverse=false,
    )
