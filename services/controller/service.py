"""The controller service: runs the control law on every plausible pose, publishes ``cmd`` and ``state``, serves
the goal and cancel queryables and publishes ``goal/status``.

A missing, stale or implausible pose means a zero command at once and, after a grace period (or a run of
implausible ones), the goal aborted with the reason; so does a plc that falls silent or reports a fault. Its
commands carry a random *epoch* drawn at start (``DriveCommand``): the plc takes a new epoch only while it holds
the truck at zero, so a restarted controller drives again on its next goal.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

from schemas import (
    ActuatorFeedback,
    ControllerParams,
    ControllerState,
    DriveCommand,
    EStop,
    Goal,
    GoalCancel,
    GoalReply,
    GoalStatus,
    Grant,
    Message,
    MessageRejected,
    Pose2D,
    decode,
    now_ns,
)
from schemas.common import FLEET_WIDE
from schemas.keys import CMD, ESTOP, FEEDBACK, GOAL, GOAL_CANCEL, GOAL_STATUS, GRANT, HEARTBEAT, PARAMS, POSE, STATE
from services.common.limits import DriveLimits
from services.common.requests import request_age_refusal
from services.common.runtime import ServiceRuntime
from services.controller.config import ControllerConfig
from services.controller.fleet_link import FleetLink
from services.controller.goals import GoalTracker, Output
from services.controller.modes import Mode
from services.controller.plausibility import PlausibilityLimits, PoseCheck
from services.controller.plc_watch import PlcWatch

log = logging.getLogger(__name__)
WATCH_PERIOD = 0.05
PARAMS_PERIOD = 10.0
MODES = frozenset(mode.label for mode in Mode)


def command_limits(config: ControllerConfig) -> DriveLimits:
    """The truck's limits, tightened to the law's own where the gains ask for less."""
    gains = config.gains
    return DriveLimits(min(gains.v_max, config.drive_limits.v_max), min(gains.delta_max, config.drive_limits.delta_max))


def plausibility_limits(config: ControllerConfig) -> PlausibilityLimits:
    import math

    lim = config.drive_limits
    return PlausibilityLimits(
        speed=lim.v_max,
        yaw_rate=lim.v_max * math.sin(lim.delta_max) / config.gains.l,
        workspace=config.bounds,
    )


def controller_params(config: ControllerConfig, now: int) -> ControllerParams:
    """Every setting the controller runs with, flattened (``gains.k_v``, ``robust.creep_speed``, ...)."""
    settings: dict[str, float | str | bool] = {f"gains.{k}": v for k, v in asdict(config.gains).items()}
    settings |= {f"options.{k}": v for k, v in asdict(config.options).items()}
    settings |= {f"robust.{k}": v for k, v in asdict(config.robust).items()}
    for name in ("pose_timeout", "abort_after", "success_dwell", "goal_timeout", "control_period"):
        settings[name] = getattr(config, name)
    return ControllerParams(stamp=now, vehicle=config.vehicle, controller=config.controller.value, settings=settings)


class ControllerService:
    def __init__(
        self, config: ControllerConfig, runtime: ServiceRuntime, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self.runtime = runtime
        self.clock = clock
        self.tracker = GoalTracker(config)
        self.epoch = secrets.randbits(62) + 1
        self.seq = 0
        self.limits = command_limits(config)
        self.pose_check = PoseCheck(plausibility_limits(config))
        self.plc = PlcWatch(self.epoch, silent_after=config.abort_after, fault_after=config.abort_after)
        self.notice: str | None = f"command epoch {self.epoch} opened (controller started)"
        """Said once in the next state's reason: what an operator must know (a new epoch, a foreign one)."""
        self.last_pose_time = clock()
        self.last_pose_stamp = 0
        self.stale_sent = False
        self.odometry: tuple[float, float, int] | None = None
        """The PLC's last wheel speed and steering angle, and when they came (the robust mode's pose filter)."""
        self.fleet_link = FleetLink(config.comms_loss, started=clock())
        self.last_status: GoalStatus | None = None
        """The last goal status published: repeated when the fleet is heard again after a silence."""
        self._lock = threading.Lock()

    def run(self) -> None:
        rt = self.runtime
        rt.subscribe(POSE, self.on_pose)
        rt.subscribe(ESTOP, self.on_estop)
        rt.subscribe(FEEDBACK, self.on_feedback)
        rt.subscribe(HEARTBEAT, self.on_heartbeat, vehicle=FLEET_WIDE)
        rt.subscribe(GRANT, self.on_grant)
        rt.declare(rt.session.declare_queryable(rt.key(GOAL), self.on_goal_query))
        rt.declare(rt.session.declare_queryable(rt.key(GOAL_CANCEL), self.on_cancel_query))
        rt.announce()  # alive once a goal can be answered: whoever waits for the token may send one at once
        g = self.config.gains
        log.info(
            "%s: controller ready (%s; k_v %g, k_α %g, k_φ %g, k_θ %g, ε_p %g m, ε_θe %g rad); goals on %s",
            self.config.vehicle,
            self.config.controller,
            g.k_v,
            g.k_alpha,
            g.k_phi,
            g.k_theta,
            g.eps_p,
            g.eps_theta,
            rt.key(GOAL),
        )
        self.publish_params()
        last_params = self.clock()
        while not rt.stop_event.wait(self._until_due()):
            self.watch()
            if self.clock() - last_params >= PARAMS_PERIOD:
                self.publish_params()
                last_params = self.clock()

    def publish_params(self) -> None:
        """The controller's settings, so every recording carries the parameters it ran with."""
        self.runtime.publish(PARAMS, controller_params(self.config, now_ns()))

    # -- poses -----------------------------------------------------------------------------------------------
    def on_pose(self, message: Message, key: str) -> None:
        assert isinstance(message, Pose2D)
        now = now_ns()
        age = (now - message.stamp) / 1e9
        if age > self.config.pose_timeout:
            self.runtime.health.reject("stale_pose", f"{age:.3f} s old")
            return
        clock = self.clock()
        with self._lock:
            reason = self.pose_check.check(message.x, message.y, message.theta, message.stamp, clock, now)
            if reason is not None:
                self._implausible(reason, message, now)
                return
            self.last_pose_time = clock
            self.last_pose_stamp = message.stamp
            self.stale_sent = False
            odometry = None
            if self.odometry is not None and (now - self.odometry[2]) / 1e9 <= self.config.pose_timeout:
                odometry = self.odometry[:2]
            held, _ = self._fleet_hold(clock)
            if held is not None:
                self._emit(self.tracker.pause(held), [], now)
                return
            out, statuses = self.tracker.on_pose(message, now, odometry)
            self._emit(out, statuses, now)

    def _implausible(self, reason: str, pose: Pose2D, now: int) -> None:
        """A pose the truck cannot be at: dropped and counted, and the drive set to zero at once (the controller
        no longer knows where the truck is; the next plausible pose drives again); a run of them aborts the goal."""
        self.runtime.health.reject(reason, f"({pose.x:.3f}, {pose.y:.3f}, {pose.theta:.3f}) refused")
        if not self.pose_check.run_reached:
            self._emit(self.tracker.zero(f"implausible pose ({reason}): holding still"), [], now)
            return
        run = self.pose_check.run
        self.pose_check.restart()
        self.runtime.health.count("implausible_runs")
        text = f"{run} implausible poses in a row ({reason})"
        log.warning("%s: %s: stopping", self.config.vehicle, text)
        self._emit(self.tracker.zero(text), self.tracker.abort(text, now), now)

    def on_grant(self, message: Message, key: str) -> None:
        """The dispatcher's grant for a route goal: how far the truck may drive (never further)."""
        assert isinstance(message, Grant)
        if message.vehicle != self.config.vehicle:
            self.runtime.health.reject("wrong_vehicle", key)
            return
        with self._lock:
            refused = self.tracker.on_grant(message)
        if refused is not None and not refused.startswith(("no route goal", "grant for goal")):
            self.runtime.health.reject("grant_refused", refused)
            log.warning("%s: %s", self.config.vehicle, refused)

    def on_feedback(self, message: Message, key: str) -> None:
        assert isinstance(message, ActuatorFeedback)
        if message.vehicle != self.config.vehicle:
            self.runtime.health.reject("wrong_vehicle", key)
            return
        with self._lock:
            self.odometry = (message.v, message.delta, message.stamp)
            notice = self.plc.on_feedback(message, self.clock())
            if notice is not None:
                self.notice = notice
                self.runtime.health.count("plc_foreign_epoch")
                log.warning("%s: %s", self.config.vehicle, notice)

    def _fleet_hold(self, clock: float) -> tuple[str | None, bool]:
        """The comms-loss policy's reason to hold the truck (None: drive on), and whether the hold begins now."""
        was_holding = self.fleet_link.holding
        held = self.fleet_link.hold(clock)
        began = held is not None and not was_holding
        if began:
            self.runtime.health.count("comms_loss_holds")
            log.warning("%s: %s", self.config.vehicle, held)
        return held, began

    def on_heartbeat(self, message: Message, key: str) -> None:
        with self._lock:
            back = self.fleet_link.on_heartbeat(self.clock())
            if back is not None:
                log.warning("%s: %s", self.config.vehicle, back)
                self.notice = back
                # What the fleet may have missed meanwhile: the goal's last status, said again.
                if self.last_status is not None:
                    self.runtime.publish(GOAL_STATUS, self.last_status)
                    self.runtime.health.count("statuses_repeated")

    def _until_due(self) -> float:
        """Seconds to the next watch: the moment the last pose goes stale, at most ``WATCH_PERIOD``."""
        with self._lock:
            due = self.last_pose_time + self.config.pose_timeout - self.clock()
        return max(0.002, min(WATCH_PERIOD, due + 0.001)) if not self.stale_sent else WATCH_PERIOD

    def watch(self) -> None:
        """Zero command at once when poses stop; abort the goal after the grace period, or when the plc cannot
        drive it."""
        with self._lock:
            clock = self.clock()
            if (verdict := self.plc.verdict(clock)) is not None and self.tracker.active_goal_id() is not None:
                log.warning("%s: %s: aborting the goal", self.config.vehicle, verdict)
                self._emit(self.tracker.zero(verdict), self.tracker.abort(verdict, now_ns()), now_ns())
            held, began = self._fleet_hold(clock)
            if held is not None and began:
                # Zero at once, not at the next pose: the dead-man acts within its timeout and one watch period.
                self._emit(self.tracker.pause(held), [], now_ns())
            silent = clock - self.last_pose_time
            if silent <= self.config.pose_timeout:
                return
            now = now_ns()
            statuses = self.tracker.on_pose_lost(silent, now)
            if not self.stale_sent:
                self.stale_sent = True
                self.runtime.health.count("pose_timeouts")
                log.warning("%s: no valid pose for %.2f s: zero command", self.config.vehicle, silent)
                self._emit(self.tracker.zero(f"no valid pose for {silent:.2f} s"), statuses, now)
            elif statuses:
                self._publish_statuses(statuses)

    # -- e-stop and queries ----------------------------------------------------------------------------------
    def on_estop(self, message: Message, key: str) -> None:
        assert isinstance(message, EStop)
        if message.vehicle != self.config.vehicle:
            self.runtime.health.reject("wrong_vehicle", key)
            return
        with self._lock:
            now = now_ns()
            result, statuses = self.tracker.apply_estop(message, self.clock(), now)
            if result.outcome == "refused":
                self.runtime.health.reject(result.reason, result.detail)
                return
            if self.tracker.estop.engaged:
                self._emit(self.tracker.zero(f"e-stop held by {', '.join(self.tracker.estop.names())}"), statuses, now)
            elif result.changed:
                log.warning("%s: e-stop released by %s", self.config.vehicle, message.source)

    def on_goal_query(self, query: Any) -> None:
        reply = self._answer(query, Goal, self._submit)
        query.reply(query.key_expr, reply.to_json())

    def on_cancel_query(self, query: Any) -> None:
        reply = self._answer(query, GoalCancel, self._cancel)
        query.reply(query.key_expr, reply.to_json())

    def _answer(self, query: Any, model: type[Message], handle: Callable[[Any, int], GoalReply]) -> GoalReply:
        now = now_ns()
        payload = query.payload.to_bytes() if query.payload is not None else b""
        self.runtime.health.received()
        try:
            message = decode(model, payload)
        except MessageRejected as error:
            self.runtime.health.reject(error.reason, error.detail)
            return GoalReply(stamp=now, goal_id="invalid", accepted=False, reason=f"malformed request: {error.detail}")
        refusal = request_age_refusal(message, now)
        if refusal is not None:
            self.runtime.health.reject("stale_request", refusal)
            goal_id = getattr(message, "goal_id", None) or "stale"
            return GoalReply(stamp=now, goal_id=goal_id, accepted=False, reason=refusal)
        return handle(message, now)

    def _submit(self, goal: Goal, now: int) -> GoalReply:
        with self._lock:
            reply, statuses = self.tracker.submit(goal, now)
            self._publish_statuses(statuses)
        if reply.accepted:
            log.info(
                "%s: goal %s accepted (%s): (%.3f, %.3f, %.3f)",
                self.config.vehicle,
                goal.goal_id,
                reply.reason,
                goal.x,
                goal.y,
                goal.theta,
            )
        else:
            self.runtime.health.reject("goal_rejected", reply.reason)
        return reply

    def _cancel(self, cancel: GoalCancel, now: int) -> GoalReply:
        with self._lock:
            reply, statuses = self.tracker.cancel(cancel.goal_id, cancel.reason, now)
            self._publish_statuses(statuses)
            if reply.accepted:
                self._emit(self.tracker.zero("canceled"), [], now)
        if not reply.accepted:
            self.runtime.health.reject("cancel_refused", reply.reason)
        return reply

    # -- output ----------------------------------------------------------------------------------------------
    def _emit(self, out: Output, statuses: list[GoalStatus], now: int) -> None:
        self.seq += 1
        mode = out.mode if out.mode in MODES else "stopped"
        v, delta, _ = self.limits.clamp(out.v, out.delta)
        cmd = DriveCommand(
            stamp=now,
            vehicle=self.config.vehicle,
            epoch=self.epoch,
            seq=self.seq,
            v=v,
            delta=delta,
            mode=mode,
            pose_stamp=self.last_pose_stamp,
        )
        self.runtime.publish(CMD, cmd)
        state = ControllerState(
            stamp=now,
            vehicle=self.config.vehicle,
            rho=out.rho,
            phi=out.phi,
            alpha=out.alpha,
            theta_e=out.theta_e,
            V_g=out.V_g,
            V_l=out.V_l,
            v=cmd.v,
            delta=cmd.delta,
            mode=cmd.mode,
            goal_id=out.goal_id,
            reason=out.reason if self.notice is None else f"{self.notice}; {out.reason}".strip("; "),
            epoch=self.epoch,
        )
        self.notice = None
        self.runtime.publish(STATE, state)
        self._publish_statuses(statuses)

    def _publish_statuses(self, statuses: list[GoalStatus]) -> None:
        for status in statuses:
            log.info("%s: goal %s %s %s", self.config.vehicle, status.goal_id, status.state, status.reason)
            self.runtime.publish(GOAL_STATUS, status)
            self.last_status = status
