"""The ``robust`` controller: the paper's hybrid law wrapped in what a truck needs to arrive from any start pose.

Pure functions of the measurement and the controller's memory (``state.RobustState``), on floats or on numpy
arrays (a batch of trucks); ``step.robust_step`` is one sample:

1. **Pose estimate** (``estimator``): odometry prediction corrected by the measurement; the law runs on it.
2. **Target and direction** (``direction``). The goal, or the staging pose on its axis. A reversing truck is the
   same kinematics with θ + π, −v and −δ; the law runs on the frame that makes the target cheaper (k_φ φ² + α²),
   with hysteresis, never switching close to the target.
3. **Approach.** The global law (13) steering to a carrot on the goal's axis, with the speed (11) floored at k ρ
   ``abeam_share`` (no stall at α = ±π/2), at most √(2 a ρ), and a pivot when the target is behind.
4. **Corridor** (``manoeuvres.corridor``): on the goal's axis, the local law (25) on the heading error towards the
   axis; inside the paper's Ω_l, (25) exactly. The speed stays above the motor deadband until the goal is within
   ``stop_distance`` along the heading, where it is exactly zero.
5. **Staging** via a pose on the goal's axis, then the corridor: taken when the start is off the goal's approach
   cone, when the truck reaches the goal's position with its heading off, or stops at the goal outside the
   tolerance (a short ``trim`` move when only a small heading error is left). The way there is the quickest
   gentle curve (``curve``: either side of the goal, either way of travel, driven while the heading turns), or,
   when no curve is gentle and near the staging pose, the staging leg (``manoeuvres.staging_leg``: rotate,
   translate, rotate).
6. **Settled** after ``dwell`` inside half the goal's tolerance: the drive law (11), exactly zero below twice the
   motor deadband (a truck on its brake stands; one pushed by a constant speed error is held against it, as the
   paper's hybrid holds it), steering held; it resumes only beyond ``release`` × that band.
7. **Actuators**: slower while the wheel is far from the angle asked for, the steering command slew-limited, the
   steering held whenever the truck stands (except to turn the wheel for a pivot).

Phases 5–6 are ``phases``; every phase change carries its ``Reason``, published in ``ControllerState``.
"""

from services.controller.robust.state import RobustState, robust_initial_state
from services.controller.robust.step import robust_step

__all__ = ["RobustState", "robust_initial_state", "robust_step"]
