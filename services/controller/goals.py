"""The goal lifecycle of one vehicle, as pure logic: validation, queue, accepted → active → succeeded | aborted |
canceled, success by dwell inside tolerance, pose loss and e-stop. The service feeds it poses and requests and
publishes what it returns.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

from schemas import EStop, Goal, GoalReply, GoalStatus, Grant, Pose2D
from services.common.estop import EStopHolds, EStopResult
from services.common.numeric import wrap_angle
from services.controller.command import Goal2D
from services.controller.config import ControllerConfig, validate_goal
from services.controller.controllers import controller
from services.controller.modes import Mode, Reason
from services.controller.params import ControlParams
from services.controller.progress import ProgressCheck
from services.controller.route import FollowParams
from services.controller.route_goal import RouteRun, path_of, route_sample

MAX_QUEUED = 100
"""Goals a controller queues at most (a bus-facing state: bounded)."""


@dataclass
class ActiveGoal:
    goal: Goal
    accepted_at: int
    started_at: int
    params: ControlParams
    state: Any
    """The controller's memory (each controller has its own type)."""
    inside_since: int | None = None
    succeeded: bool = False
    reason_code: Reason = Reason.NONE
    """The controller's last reported phase-change reason."""
    progress: ProgressCheck | None = None
    route: RouteRun | None = None
    """A route goal's route and grant (``None``: a free-space goal)."""
    phase: str = ""
    """A route goal's phase (``waiting``, ``route``, ``arrival``, ``overrun``)."""
    grant_reason: str = ""
    """Why the dispatcher grants no further (from its last grant)."""

    @property
    def arrival_heading(self) -> float:
        """The heading to arrive in: the route's last, or the goal's own (free space, or a route of no edge)."""
        path = self.route.path if self.route is not None else None
        return path.final_heading if path is not None and path.n else self.goal.theta


@dataclass(frozen=True)
class Output:
    """What one pose produces: the command and the signals behind it (SI units)."""

    v: float
    delta: float
    mode: str
    rho: float = 0.0
    phi: float = 0.0
    alpha: float = 0.0
    theta_e: float = 0.0
    V_g: float = 0.0
    V_l: float = 0.0
    goal_id: str | None = None
    reason: str = ""


@dataclass
class GoalTracker:
    config: ControllerConfig
    queue: deque[tuple[Goal, int]] = field(default_factory=deque)
    active: ActiveGoal | None = None
    held_delta: float = 0.0
    estop: EStopHolds = field(default_factory=EStopHolds)
    last_mode: str = "stopped"
    last_pose: Pose2D | None = None

    # -- requests ------------------------------------------------------------------------------------------------
    def active_goal_id(self) -> str | None:
        """The goal being driven (not one already reached and holding), or ``None``."""
        return self.active.goal.goal_id if self.active is not None and not self.active.succeeded else None

    def busy_ids(self) -> set[str]:
        ids = {g.goal_id for g, _ in self.queue}
        if self.active is not None and not self.active.succeeded:
            ids.add(self.active.goal.goal_id)
        return ids

    def submit(self, goal: Goal, now: int) -> tuple[GoalReply, list[GoalStatus]]:
        if self.estop.engaged:
            held = f"e-stop held by {', '.join(self.estop.names())}"
            return GoalReply(stamp=now, goal_id=goal.goal_id, accepted=False, reason=held), []
        reason = validate_goal(goal, self.config, self.busy_ids())
        if reason is None and goal.queue == "enqueue" and len(self.queue) >= MAX_QUEUED:
            reason = f"{MAX_QUEUED} goals queued already"
        if reason is not None:
            return GoalReply(stamp=now, goal_id=goal.goal_id, accepted=False, reason=reason), []
        statuses = [self._status(goal, "accepted", now, accepted_at=now)]
        if goal.queue == "replace":
            statuses += self._cancel_all("replaced by goal " + goal.goal_id, now)
        self.queue.append((goal, now))
        if self.active is None or self.active.succeeded:
            statuses += self._start_next(now)
        return GoalReply(
            stamp=now,
            goal_id=goal.goal_id,
            accepted=True,
            reason="started" if self.active and self.active.goal is goal else "queued",
        ), statuses

    def cancel(self, goal_id: str | None, reason: str, now: int) -> tuple[GoalReply, list[GoalStatus]]:
        if goal_id is None or (
            self.active is not None and self.active.goal.goal_id == goal_id and not self.active.succeeded
        ):
            if self.active is None or self.active.succeeded:
                return GoalReply(stamp=now, goal_id=goal_id or "none", accepted=False, reason="no active goal"), []
            gid = self.active.goal.goal_id
            statuses = [self._end("canceled", reason, now)]
            statuses += self._start_next(now)
            return GoalReply(stamp=now, goal_id=gid, accepted=True, reason=reason), statuses
        for item in list(self.queue):
            if item[0].goal_id == goal_id:
                self.queue.remove(item)
                status = self._status(item[0], "canceled", now, reason=reason, accepted_at=item[1], ended_at=now)
                return GoalReply(stamp=now, goal_id=goal_id, accepted=True, reason=reason), [status]
        return GoalReply(stamp=now, goal_id=goal_id, accepted=False, reason=f"no goal {goal_id!r}"), []

    def on_grant(self, grant: Grant) -> str | None:
        """The dispatcher's grant for the route goal being driven; the reason it is not taken, or ``None``."""
        active = self.active
        if active is None or active.succeeded or active.route is None:
            return "no route goal is being driven"
        if grant.goal_id != active.goal.goal_id:
            return f"grant for goal {grant.goal_id}, not {active.goal.goal_id}"
        refused = active.route.grant(grant.revision, path_of(grant), grant.granted)
        if refused is None:
            active.grant_reason = grant.reason
        return refused

    def apply_estop(self, message: EStop, clock: float, now: int) -> tuple[EStopResult, list[GoalStatus]]:
        """One e-stop message against the holds (``clock``: monotonic s); the first hold aborts every goal."""
        result = self.estop.apply(message, clock, now)
        if result.outcome == "engaged":
            return result, self._cancel_all(f"e-stop engaged by {message.source}", now, state="aborted")
        return result, []

    def abort(self, reason: str, now: int) -> list[GoalStatus]:
        """Abort the active goal and every queued one (the truck cannot be trusted to drive: bad poses, a plc
        fault)."""
        return self._cancel_all(reason, now, state="aborted")

    # -- poses -----------------------------------------------------------------------------------------------
    def on_pose(
        self, pose: Pose2D, now: int, odometry: tuple[float, float] | None = None
    ) -> tuple[Output, list[GoalStatus]]:
        """The command for this pose; ``odometry`` (wheel speed, steering angle) feeds the robust pose filter."""
        self.last_pose = pose
        if self.estop.engaged:
            return self._hold("stopped", "e-stop engaged"), []
        active = self.active
        if active is None or active.succeeded:
            return self._hold("settled" if active else "stopped", "idle"), []
        goal = active.goal
        if (now - active.started_at) / 1e9 > (goal.timeout or self.config.goal_timeout):
            statuses = [self._end("aborted", f"timeout after {(now - active.started_at) / 1e9:.0f} s", now, pose)]
            return self._hold("stopped", "goal timed out"), statuses + self._start_next(now)
        target = Goal2D(goal.x, goal.y, goal.theta, (goal.tolerance_position, goal.tolerance_heading))
        law = controller(active.params.controller)
        if active.route is not None:
            sample = route_sample(
                active.route, (pose.x, pose.y, pose.theta), odometry, target, active.params,
                self._follow_params(), self.config.control_period, self.held_delta,
            )  # fmt: skip
            if sample.command is None:
                return self._following(active, pose, sample.v, sample.delta, sample.phase, now)
            active.phase, cmd = sample.phase, sample.command
        else:
            active.state, cmd = law.step(
                active.state, (pose.x, pose.y, pose.theta), target, active.params, self.config.control_period, odometry
            )
        nav = cmd.nav
        mode = Mode(int(cmd.mode)).label
        reason = ""
        if law.gives_reasons:
            code = Reason(int(cmd.reason))
            if code != active.reason_code:
                active.reason_code = code
                reason = f"{self.last_mode} → {mode}: {code.text}"
        elif self.last_mode not in (mode, Mode.STOPPED.label):
            change = {"local": "entered Ω_l", "settled": "inside the settle tolerance: zero speed"}
            reason = f"{self.last_mode} → {mode}: " + change.get(mode, "left Ω_l")
        self.last_mode = mode
        v = float(cmd.v)
        if goal.max_speed is not None:  # this goal's own limit (a VDA 5050 edge's maxSpeed, say), below the truck's
            v = max(-goal.max_speed, min(goal.max_speed, v))
        out = Output(
            v=v,
            delta=float(cmd.delta),
            mode=mode,
            rho=float(nav.rho),
            phi=float(nav.phi),
            alpha=float(nav.alpha),
            theta_e=float(nav.theta_e),
            V_g=float(cmd.V_g),
            V_l=float(cmd.V_l),
            goal_id=goal.goal_id,
            reason=reason,
        )
        self.held_delta = out.delta
        inside = out.rho <= goal.tolerance_position and abs(out.theta_e) <= goal.tolerance_heading
        if not inside:
            active.inside_since = None
            stalled = self._progress(active, now).update(out.rho, abs(out.theta_e), (mode, active.reason_code), now)
            if stalled is not None:
                statuses = [self._end("aborted", stalled, now, pose)]
                return self._hold("stopped", stalled), statuses + self._start_next(now)
            return out, []
        if active.inside_since is None:
            active.inside_since = now
        if (now - active.inside_since) / 1e9 < self.config.success_dwell:
            return out, []
        statuses = [self._end("succeeded", "within tolerance", now, pose, keep=True)]
        statuses += self._start_next(now)
        return self._hold("settled", "goal reached"), statuses

    def on_pose_lost(self, silent_for: float, now: int) -> list[GoalStatus]:
        """Called while no valid pose arrives; aborts the goal after ``abort_after``."""
        if self.active is None or self.active.succeeded:
            return []
        silent_for = min(silent_for, (now - self.active.started_at) / 1e9)  # the grace starts with the goal
        if silent_for < self.config.abort_after:
            return []
        statuses = [self._end("aborted", f"no valid pose for {silent_for:.1f} s", now)]
        return statuses + self._start_next(now)

    def zero(self, reason: str) -> Output:
        return self._hold("stopped", reason)

    def pause(self, reason: str) -> Output:
        """Zero speed without ending the goal (the fleet heartbeat is missing): the time held does not count as
        a stall, so the goal's progress check starts afresh when it drives on."""
        if self.active is not None:
            self.active.progress = None
        return self._hold("stopped", reason)

    # -- route goals -------------------------------------------------------------------------------------------
    def _follow_params(self) -> FollowParams:
        return FollowParams(wheelbase=self.config.gains.l, delta_max=self.config.drive_limits.delta_max)

    def _following(
        self, active: ActiveGoal, pose: Pose2D, v: float, delta: float, phase: str, now: int
    ) -> tuple[Output, list[GoalStatus]]:
        """A route goal's command before its arrival: following the route, or standing at the grant's end."""
        goal = active.goal
        if goal.max_speed is not None:
            v = max(-goal.max_speed, min(goal.max_speed, v))
        reason = ""
        if phase != active.phase:
            text = {"waiting": "at the end of its grant" + (f": {active.grant_reason}" if active.grant_reason else ""),
                    "route": "following its route", "overrun": "past the end of its grant: stopped"}  # fmt: skip
            reason = f"{active.phase or 'start'} → {phase}: {text.get(phase, phase)}"
            active.phase = phase
        self.held_delta = delta
        self.last_mode = Mode.ROUTE.label
        heading = active.arrival_heading
        rho = math.hypot(goal.x - pose.x, goal.y - pose.y)
        out = Output(v=v, delta=delta, mode=Mode.ROUTE.label, rho=rho, theta_e=float(wrap_angle(pose.theta - heading)),
                     goal_id=goal.goal_id, reason=reason)  # fmt: skip
        if phase in ("waiting", "overrun"):
            active.progress = None  # waiting for a grant is not a stall: the check starts afresh when it drives
            return out, []
        route = active.route
        ahead = rho
        if route is not None and route.path is not None and route.follow.step <= route.path.n:
            x, y = route.path.points[route.follow.step]
            ahead = math.hypot(x - pose.x, y - pose.y)  # to the end of the step being driven
        step = route.follow.step if route is not None else 0
        stalled = self._progress(active, now).update(
            ahead, 0.0, (phase, step, route.follow.phase if route else ""), now
        )
        if stalled is not None:
            statuses = [self._end("aborted", stalled, now, pose)]
            return self._hold("stopped", stalled), statuses + self._start_next(now)
        return out, []

    # -- internals ---------------------------------------------------------------------------------------------
    def _progress(self, active: ActiveGoal, now: int) -> ProgressCheck:
        if active.progress is None:
            active.progress = ProgressCheck(self.config.progress, since=now)
        return active.progress

    def _hold(self, mode: str, reason: str) -> Output:
        self.last_mode = mode
        gid = self.active.goal.goal_id if self.active is not None else None
        return Output(v=0.0, delta=self.held_delta, mode=mode, goal_id=gid, reason=reason)

    def _start_next(self, now: int) -> list[GoalStatus]:
        if not self.queue:
            return []
        goal, accepted_at = self.queue.popleft()
        params = ControlParams(
            goal.controller or self.config.controller,
            self.config.gains,
            self.config.options,
            self.config.robust,
        )
        self.active = ActiveGoal(goal, accepted_at, now, params, controller(params.controller).initial_state(()))
        if goal.node is not None:
            self.active.route = RouteRun()
        self.last_mode = "stopped"
        return [self._status(goal, "active", now, accepted_at=accepted_at, started_at=now)]

    def _cancel_all(
        self, reason: str, now: int, state: Literal["canceled", "aborted"] = "canceled"
    ) -> list[GoalStatus]:
        statuses = []
        if self.active is not None and not self.active.succeeded:
            statuses.append(self._end(state, reason, now))
        while self.queue:
            goal, accepted_at = self.queue.popleft()
            statuses.append(self._status(goal, state, now, reason=reason, accepted_at=accepted_at, ended_at=now))
        return statuses

    def _end(
        self,
        state: Literal["succeeded", "aborted", "canceled"],
        reason: str,
        now: int,
        pose: Pose2D | None = None,
        keep: bool = False,
    ) -> GoalStatus:
        active = self.active
        assert active is not None
        error_p = error_h = None
        pose = pose or self.last_pose
        if pose is not None:
            heading = active.arrival_heading
            error_p = math.hypot(pose.x - active.goal.x, pose.y - active.goal.y)
            error_h = float(wrap_angle(pose.theta - heading))
        status = self._status(
            active.goal,
            state,
            now,
            reason=reason,
            error_position=error_p,
            error_heading=error_h,
            accepted_at=active.accepted_at,
            started_at=active.started_at,
            ended_at=now,
        )
        if keep:
            active.succeeded = True
        else:
            self.active = None
        return status

    def _status(
        self,
        goal: Goal,
        state: Literal["accepted", "active", "succeeded", "aborted", "canceled"],
        now: int,
        **fields: Any,
    ) -> GoalStatus:
        return GoalStatus(
            stamp=now,
            vehicle=self.config.vehicle,
            goal_id=goal.goal_id,
            state=state,
            goal_x=goal.x,
            goal_y=goal.y,
            goal_theta=goal.theta,
            tolerance_position=goal.tolerance_position,
            tolerance_heading=goal.tolerance_heading,
            **fields,
        )
