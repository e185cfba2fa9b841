"""Controller parameters: the paper's gain sets, the options beyond the paper, and noise-derived thresholds."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from schemas import ControllerKind
from schemas.vehicle import PAPER_TRUCK

SteeringForm = Literal["derived", "printed"]
"""``derived``: δ_g from eq. (13), k_α α / v. ``printed``: eq. (18) as printed, k_α α / (k_v v)."""


@dataclass(frozen=True)
class Gains:
    """Gains, thresholds and limits of the hybrid law (28). SI units."""

    l: float = PAPER_TRUCK.geometry.wheelbase
    """Distance from the rear drive wheel to the front axle, m."""
    k_v: float = 0.5
    k_alpha: float = 5.0
    k_phi: float = 5.0
    k_theta: float = 1.0
    eps_p: float = 0.1
    """Ω_l radius in position, m."""
    eps_theta: float = 0.08
    """Ω_l half-width in heading, rad."""
    delta_max: float = 1.48
    v_max: float = 1.0
    steering_form: SteeringForm = "derived"

    def __post_init__(self) -> None:
        for name in ("l", "k_v", "k_alpha", "k_phi", "k_theta", "eps_p", "eps_theta", "delta_max", "v_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"gain {name} must be finite and > 0, got {value!r}")
        if self.delta_max >= math.pi / 2:
            raise ValueError(f"delta_max must be < pi/2 rad, got {self.delta_max}")
        if self.steering_form not in ("derived", "printed"):
            raise ValueError(f"steering_form must be 'derived' or 'printed', got {self.steering_form!r}")


@dataclass(frozen=True)
class Options:
    """Behaviour beyond the paper; every option is off by default so the paper stays reproducible."""

    hysteresis: float = 0.0
    """Ω_l is left only when ρ > ε_p (1 + h) or |θ_e| > ε_θe (1 + h); 0 disables it."""
    settle: bool = False
    """Hold zero speed and the last steering once inside the settle tolerance for ``settle_dwell``."""
    settle_position: float = 0.02
    settle_heading: float = 0.01
    settle_dwell: float = 1.0
    settle_release: float = 3.0
    """A settled truck resumes when its error exceeds ``settle_release`` × the settle tolerance."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.hysteresis <= 10.0):
            raise ValueError(f"hysteresis must be in [0, 10], got {self.hysteresis}")
        for name in ("settle_position", "settle_heading", "settle_dwell"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if self.settle_release < 1.0:
            raise ValueError("settle_release must be >= 1")


@dataclass(frozen=True)
class RobustOptions:
    """Settings of the ``robust`` controller (see ``services.controller.robust``). SI units; every factor the
    controller uses is one of them."""

    filter_gain_moving: float = 0.05
    """Least share of the position innovation taken per sample while the wheel turns ..."""
    filter_gain_still: float = 0.03
    """... and at rest, where the estimate is the running mean of the measurements until then."""
    filter_heading_gain_moving: float = 0.1
    filter_heading_gain_still: float = 0.05
    filter_reset: float = 0.5
    """An innovation beyond this (m or rad) restarts the estimate at the measurement."""
    still_speed: float = 1e-6
    """The filter treats the truck as at rest below this wheel speed, m/s."""
    direction_hysteresis: float = 0.6
    """Switch the direction of travel only when the other frame's cost is below this share of the current one's
    ..."""
    direction_hold: float = 2.0
    """... and never within this many ε_p of the target."""
    speed_gain: float = 1.69
    """Outside Ω_l, v = this gain × ρ cos α in place of k_v (the law's steering is unchanged), 1/s."""
    staging_speed_gain: float = 2.25
    """On the straight leg to the staging pose, |v| ≤ this gain × the distance left, 1/s."""
    braking: float = 0.5
    """Deceleration the speed profile plans with: |v| ≤ √(2 a ρ), m/s² (the truck brakes at 1.0)."""
    pivot_enter: float = 2.0
    """|α| beyond which the truck pivots at full lock towards its target, rad ..."""
    pivot_exit: float = 0.8
    """... until |α| is below this, rad."""
    pivot_enter_staging: float = 0.36
    """On the way to the staging pose, the truck pivots to face it when it is further off than this, rad ..."""
    pivot_exit_staging: float = 0.1
    """... until within this, rad; and within ``staging_align_radius`` of it, pivots to the goal's heading when
    further off than ``staging_heading``."""
    staging_align_radius: float = 0.25
    staging_heading: float = 0.3
    pivot_lock: float = 0.54
    """The pivot drives once the wheel is past this share of the steering stop."""
    pivot_speed: float = 1.0
    """Wheel speed while pivoting, m/s ..."""
    pivot_gain: float = 3.0
    """... and at most this × the heading still to turn, m/s per rad."""
    unwind_tolerance: float = 1.2
    """After a pivot the truck stands until its wheel is this close to the angle the next leg asks for, rad."""
    carrot_distance: float = 2.0
    """The global law steers to the point this far ahead on the target's axis (0: to the target itself), m."""
    abeam_share: float = 0.3
    """Outside Ω_l, |v| ≥ k_v ρ × this share: the way out of the α = ±π/2 stall."""
    creep_speed: float = 0.02
    """The least speed commanded while moving, above the drive deadband, m/s."""
    local_speed_gain: float = 0.5
    """Inside Ω_l, |v| = this gain × the distance along the heading (above ``creep_speed``), 1/s."""
    approach_cone: float = 0.3
    """A truck whose bearing to the goal is further than this off the goal's axis goes via the staging pose, rad."""
    final_braking: float = 0.1
    """Inside Ω_l, |v| ≥ √(2 a d) with this a at distance d from the goal along the heading, m/s² (0: off)."""
    turning_speed_max: float = 0.1
    """... the speed floor that lets the local law turn the heading is at most this, m/s."""
    drive_deadband: float = 0.005
    """Speeds below this do not move the truck (the PLC's drive deadband): commanded as exactly zero, m/s."""
    stop_distance: float = 0.002
    """Inside Ω_l, zero speed once the goal is this close along the heading, m."""
    steer_gap_band: float = 0.9
    """The speed is scaled by 1 − |δ_wanted − δ_wheel| / this band, rad ..."""
    steer_gap_floor: float = 0.25
    """... but not below this share."""
    steer_rate: float = 1.2
    """Steering command slew limit, rad/s (the steering motor's rate)."""
    reapproach_radius: float = 0.3
    """Closer than this to the goal outside Ω_l (heading off): re-approach, m."""
    off_axis_distance: float = 0.0
    """A start further than this from the goal and off its approach cone goes via the staging pose, m."""
    stop_wait: float = 0.3
    """Stopped this long at the goal outside the settle tolerance: re-approach, s."""
    staging_distance: float = 1.5
    corridor_length: float = 1.2
    """The local law also runs in a corridor this long on the goal's axis, m ..."""
    corridor_lateral: float = 0.09
    """... this wide either side, m ..."""
    corridor_heading: float = 0.18
    """... for a truck heading within this of the goal's heading × min(1, ρ / 1 m), rad ..."""
    corridor_heading_min: float = 0.02
    """... but at least this (the local law has too little travel left to turn out more near the goal), rad.
    Once inside, the truck leaves the corridor only beyond ``corridor_stay_length`` × its length or
    ``corridor_stay_width`` × its width and heading room."""
    corridor_stay_length: float = 1.2
    corridor_stay_width: float = 2.0
    corridor_speed_share: float = 0.5
    """The corridor's speed gain is at most this share of the lateral rate below (the offset shrinks faster than
    the distance)."""
    axis_rate_share: float = 0.3
    """The corridor's heading reference −atan(k_y y) towards the axis uses k_y = r / |v|, the lateral offset
    decaying at r = this share of the local law's heading rate k_θ / k_v ..."""
    axis_gain_max: float = 8.0
    """... at most this k_y, 1/m; the reference fades out from ε_p down to ``axis_fade_start`` × ε_p (inside,
    the paper's (25) exactly)."""
    axis_fade_start: float = 0.5
    trim_distance: float = 0.3
    """A truck stopped on the axis with only a small heading error backs off this far and comes in again, m."""
    trim_lateral: float = 0.004
    """... if its lateral offset is below this (else it re-approaches from the staging pose), m."""
    staging_exit: float = 0.3
    """On the way to the staging pose, the goal is approached once inside this share of its corridor (and
    further from it than ``staging_skip_share`` × the staging distance)."""
    staging_skip_share: float = 0.3
    curve_curvature_max: float = 4.5
    """The curved approach (``robust.curve``) drives a curve to the staging pose only if its curvature stays
    within this, 1/m (0: never) ..."""
    curve_turn_max: float = 3.75
    """... and it turns by at most this in all, rad ..."""
    curve_tangent: float = 1.0
    """... its end tangents this many chords long; the truck steers to the point this far along it, m: ..."""
    curve_lookahead: float = 0.5
    curve_acceleration: float = 0.5
    """The drive's acceleration the curves are priced with, m/s²."""
    pursuit_min_distance: float = 0.05
    """The staging leg's pure pursuit steers for at least this distance (no infinite curvature on arrival), m."""
    direction_margin: float = 0.3
    """The staging leg drives in reverse when the staging pose is behind by more than π/2 + this, rad."""
    staging_timeout: float = 40.0
    max_reapproaches: int = 20
    settle_position: float = 0.005
    settle_heading: float = 0.003
    """The settle band when the goal gives no tolerance (m, rad) ..."""
    settle_share: float = 0.5
    """... else this share of the goal's tolerance."""
    dwell: float = 1.0
    release: float = 3.0
    hold_deadband_factor: float = 2.0
    """Settled, the hold speed is exactly zero below this × ``drive_deadband`` (the estimate's wander at rest
    never starts the drive)."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"robust option {name} must be finite and >= 0, got {value!r}")
        for name in (
            "filter_gain_moving",
            "filter_gain_still",
            "filter_heading_gain_moving",
            "filter_heading_gain_still",
        ):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"robust option {name} must be in (0, 1]")
        if self.release < 1.0:
            raise ValueError("release must be >= 1")


@dataclass(frozen=True)
class ControlParams:
    """Everything the control law needs: the controller kind, gains and options."""

    controller: ControllerKind = ControllerKind.HYBRID
    gains: Gains = field(default_factory=Gains)
    options: Options = field(default_factory=Options)
    robust: RobustOptions = field(default_factory=RobustOptions)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "controller", ControllerKind(self.controller))
        except ValueError:
            known = ", ".join(kind.value for kind in ControllerKind)
            raise ValueError(f"unknown controller {self.controller!r}; known: {known}") from None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


GAIN_SETS: dict[str, Gains] = {
    # Section 4.1: k_v = 1, k_α = k_φ = 10, k_θ = 1, ε_p = ε_θe = 0.02. The paper gives no wheelbase or limits
    # for its simulation; we use the truck's (l = 1.2 m, |δ| ≤ 1.48 rad, |v| ≤ 1 m/s).
    "paper-sim": Gains(k_v=1.0, k_alpha=10.0, k_phi=10.0, k_theta=1.0, eps_p=0.02, eps_theta=0.02),
    # Section 4.2: l = 1.2 m, k_v = 0.5, k_α = k_φ = 5, k_θ = 1, ε_p = 0.1, ε_θe = 0.08.
    "paper-experiment": Gains(k_v=0.5, k_alpha=5.0, k_phi=5.0, k_theta=1.0, eps_p=0.1, eps_theta=0.08),
}


def gain_set(name: str) -> Gains:
    """A named gain set; ``ValueError`` listing the known names otherwise."""
    try:
        return GAIN_SETS[name]
    except KeyError:
        raise ValueError(f"unknown gain set {name!r}; known: {', '.join(GAIN_SETS)}") from None


@dataclass(frozen=True)
class NoiseBounds:
    """Absolute bounds of measurement noise (per axis) and input disturbances."""

    position: float
    """|ε_x|, |ε_y| ≤ position, m."""
    heading: float
    """|ε_θ| ≤ heading, rad."""
    speed: float
    """|ε_v| ≤ speed, m/s."""
    steer: float
    """|ε_δ| ≤ steer, rad."""
    bearing_distance: float = 1.0
    """Distance at which the bearing error ε_φ is evaluated, m."""


@dataclass(frozen=True)
class DerivedThresholds:
    eps_rho: float
    eps_phi: float
    eps_alpha: float
    eps_p: float
    eps_theta: float


def thresholds_from_noise(noise: NoiseBounds, gains: Gains) -> DerivedThresholds:
    """ε_p and ε_θe from the paper's inequalities (section 3.2–3.3), taken with equality.

    ε_p ≥ |ε_ρ| + |ε_v| / k_v and ε_θe ≥ ((k_φ + 1)|ε_α| + ε_p |ε_δ|) / k_φ, with
    |ε_ρ| ≤ √2 ε_pos (the triangle inequality on the position error), |ε_α| ≤ |ε_φ| + |ε_θ| and
    |ε_φ| ≤ asin(|ε_ρ| / d) for the bearing seen from distance d (``bearing_distance``).
    """
    for name in ("position", "heading", "speed", "steer"):
        value = getattr(noise, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"noise bound {name} must be finite and >= 0, got {value!r}")
    if not noise.bearing_distance > 0:
        raise ValueError("bearing_distance must be > 0")
    eps_rho = math.sqrt(2.0) * noise.position
    eps_phi = math.asin(min(1.0, eps_rho / noise.bearing_distance))
    eps_alpha = eps_phi + noise.heading
    eps_p = eps_rho + noise.speed / gains.k_v
    eps_theta = ((gains.k_phi + 1.0) * eps_alpha + eps_p * noise.steer) / gains.k_phi
    return DerivedThresholds(eps_rho, eps_phi, eps_alpha, eps_p, eps_theta)
