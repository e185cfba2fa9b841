"""The controller service: runs the control law on every pose, publishes ``cmd`` and ``state``, serves the goal
and cancel queryables and publishes ``goal/status``. A missing or stale pose means a zero command at once and,
after a grace period, the goal aborted with the reason.
"""

from __future__ import annotations

import logging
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
    Message,
    MessageRejected,
    Pose2D,
    decode,
    now_ns,
)
from schemas.keys import CMD, ESTOP, FEEDBACK, GOAL, GOAL_CANCEL, GOAL_STATUS, PARAMS, POSE, STATE
from services.common.runtime import ServiceRuntime
from services.controller.goals import ControllerConfig, GoalTracker, Output

log = logging.getLogger(__name__)
WATCH_PERIOD = 0.05
PARAMS_PERIOD = 10.0


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def controller_params(config: ControllerConfig, now: int) -> ControllerParams:
    """Every setting the controller runs with, flattened (``gains.k_v``, ``robust.creep_speed``, ...)."""
    settings: dict[str, float | str | bool] = {f"gains.{k}": v for k, v in asdict(config.gains).items()}
    settings |= {f"options.{k}": v for k, v in asdict(config.options).items()}
    settings |= {f"robust.{k}": v for k, v in asdict(config.robust).items()}
    for name in ("pose_timeout", "abort_after", "success_dwell", "goal_timeout", "control_period"):
        settings[name] = getattr(config, name)
    return ControllerParams(stamp=now, vehicle=config.vehicle, controller=config.controller, settings=settings)


class ControllerService:
    def __init__(
        self, config: ControllerConfig, runtime: ServiceRuntime, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self.runtime = runtime
        self.clock = clock
        self.tracker = GoalTracker(config)
        self.seq = 0
        self.last_pose_time = clock()
        self.last_pose_stamp = 0
        self.stale_sent = False
        self.odometry: tuple[float, float, int] | None = None
        """The PLC's last wheel speed and steering angle, and when they came (the robust mode's pose filter)."""
        self._lock = threading.Lock()

    def run(self) -> None:
        rt = self.runtime
        rt.subscribe(POSE, self.on_pose)
        rt.subscribe(ESTOP, self.on_estop)
        rt.subscribe(FEEDBACK, self.on_feedback)
        rt.declare(rt.session.declare_queryable(rt.key(GOAL), self.on_goal_query))
        rt.declare(rt.session.declare_queryable(rt.key(GOAL_CANCEL), self.on_cancel_query))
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
        while not rt.stop_event.wait(WATCH_PERIOD):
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
        with self._lock:
            self.last_pose_time = self.clock()
            self.last_pose_stamp = message.stamp
            self.stale_sent = False
            odometry = None
            if self.odometry is not None and (now - self.odometry[2]) / 1e9 <= self.config.pose_timeout:
                odometry = self.odometry[:2]
            out, statuses = self.tracker.on_pose(message, now, odometry)
            self._emit(out, statuses, now)

    def on_feedback(self, message: Message, key: str) -> None:
        assert isinstance(message, ActuatorFeedback)
        if message.vehicle == self.config.vehicle:
            with self._lock:
                self.odometry = (message.v, message.delta, message.stamp)

    def watch(self) -> None:
        """Zero command at once when poses stop; abort the goal after the grace period."""
        with self._lock:
            silent = self.clock() - self.last_pose_time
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
            return
        with self._lock:
            statuses = self.tracker.set_estop(message.engaged, message.source, now_ns())
            if statuses or message.engaged:
                self._emit(self.tracker.zero("e-stop engaged"), statuses, now_ns())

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
        return reply

    # -- output ----------------------------------------------------------------------------------------------
    def _emit(self, out: Output, statuses: list[GoalStatus], now: int) -> None:
        gains = self.config.gains
        self.seq += 1
        mode = out.mode if out.mode in ("global", "local", "settled", "staging", "stopped") else "stopped"
        cmd = DriveCommand(
            stamp=now,
            vehicle=self.config.vehicle,
            seq=self.seq,
            v=_clip(out.v, gains.v_max),
            delta=_clip(out.delta, gains.delta_max),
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
            reason=out.reason,
        )
        self.runtime.publish(STATE, state)
        self._publish_statuses(statuses)

    def _publish_statuses(self, statuses: list[GoalStatus]) -> None:
        for status in statuses:
            log.info("%s: goal %s %s %s", self.config.vehicle, status.goal_id, status.state, status.reason)
            self.runtime.publish(GOAL_STATUS, status)
