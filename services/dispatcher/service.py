"""The dispatcher: knows the fleet from liveliness tokens and status topics, assigns goals (``any`` → the nearest
idle truck), queues them per vehicle, runs missions, re-plans when a truck goes offline, holds e-stops (and
republishes them every 0.25 s, ``estops``), and answers the CLI on ``<root>/_/dispatcher/*``.

Every request carries its age (``max_age``): one the CLI has stopped waiting for is refused, never acted on late.
Every refusal is counted in ``Health``; every state it keeps per truck is bounded.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from schemas import (
    ActuatorFeedback,
    ControllerState,
    DispatchRequest,
    FleetStatus,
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
from schemas.common import FLEET_WIDE
from schemas.keys import (
    ALIVE,
    DISPATCH_GOAL,
    DISPATCH_MISSION,
    DISPATCH_PLACE,
    DISPATCH_REQUEST,
    DISPATCH_STATUS,
    ESTOP,
    FEEDBACK,
    GOAL,
    GOAL_CANCEL,
    GOAL_STATUS,
    HEARTBEAT,
    POSE,
    STATE,
    match_key,
)
from services.common.requests import request_age_refusal
from services.common.runtime import ServiceRuntime
from services.dispatcher.estops import HOLD, HeldEStops
from services.dispatcher.fleet import MAX_QUEUED, TERMINAL, FleetState, VehicleInfo
from services.dispatcher.heartbeat import HEARTBEAT_PERIOD, Heartbeat
from services.dispatcher.missions import FORWARD_TIMEOUT, REPLY_MARGIN, MissionDesk, answer_wait, reply
from services.dispatcher.site_desk import SiteDesk
from services.dispatcher.traffic_dispatch import TrafficDispatch

log = logging.getLogger(__name__)
TICK = 0.1


class DispatcherService(TrafficDispatch, MissionDesk):
    def __init__(
        self,
        runtime: ServiceRuntime,
        clock: Callable[[], float] = time.monotonic,
        desk: SiteDesk | None = None,
        estop_keys: Path | None = None,
    ) -> None:
        self.runtime = runtime
        self.clock = clock
        self.desk = desk
        """The site's layout and traffic control (``None``: free space)."""
        self._traffic_init()
        self.fleet = FleetState()
        self.estops = HeldEStops(
            lambda vehicle, message: self.runtime.publish(ESTOP, message, vehicle=vehicle), keys=estop_keys
        )
        self.heartbeat = Heartbeat(lambda message: self.runtime.publish(HEARTBEAT, message, vehicle=FLEET_WIDE))
        self._lock = threading.RLock()
        self._outbox: queue.Queue[Callable[[], object]] | None = None
        """Goals and cancels to send, by the sender thread (``later``): waiting for a truck's answer (up to
        ``FORWARD_TIMEOUT``) must hold up neither the heartbeat nor a Zenoh callback."""

    # -- wiring ------------------------------------------------------------------------------------------------
    def run(self) -> None:
        rt = self.runtime
        rt.declare(rt.session.liveliness().declare_subscriber(ALIVE.pattern("*", rt.root), self.on_alive, history=True))
        rt.subscribe(POSE, self.on_pose, vehicle="*")
        rt.subscribe(GOAL_STATUS, self.on_goal_status, vehicle="*")
        rt.subscribe(STATE, self.on_state, vehicle="*")
        rt.subscribe(FEEDBACK, self.on_feedback, vehicle="*")
        rt.serve_queries(rt.key(DISPATCH_GOAL, "_"), self.handle_goal)
        rt.serve_queries(rt.key(DISPATCH_MISSION, "_"), self.handle_mission)
        rt.serve_queries(rt.key(DISPATCH_PLACE, "_"), self.handle_place)
        rt.serve_queries(rt.key(DISPATCH_REQUEST, "_"), self.handle_request)
        rt.serve_queries(rt.key(DISPATCH_STATUS, "_"), self.handle_status)
        self._outbox = queue.Queue()
        rt.run_sends(self._outbox, "dispatcher-sender")
        rt.announce()  # alive once its queries are served
        log.info("dispatcher ready on %s/_/dispatcher/*", rt.root)
        while not rt.stop_event.wait(min(TICK, HEARTBEAT_PERIOD)):
            try:
                self.heartbeat.beat(self.clock())
                self.tick()
            except Exception:  # one bad step must not end the dispatcher (and the e-stops it holds)
                self.runtime.health.reject("tick_error", "see the log")
                log.exception("dispatcher: periodic work failed")

    def _send_queued(self, goal: Goal) -> None:
        try:
            self._send_goal(goal)
        finally:
            with self._lock:
                self.fleet.get(goal.vehicle).sending = False

    def later(self, send: Callable[[], object]) -> None:
        """Send on the sender thread, in order (at once, on the caller's thread, before ``run``: in tests)."""
        if self._outbox is None:
            send()
        else:
            self._outbox.put(send)

    def _refuse(self, counter: str, text: str, **fields: Any) -> bytes:
        """A refusal: counted by ``counter`` in Health, the reason in the reply."""
        self.runtime.health.reject(counter, text)
        return reply(False, text, **fields)

    # -- what the fleet tells us -----------------------------------------------------------------------------
    def on_alive(self, sample: Any) -> None:
        found = match_key(str(sample.key_expr), self.runtime.root)
        if found is None or found.vehicle == "_" or found.service is None:
            return
        alive = str(sample.kind).endswith("PUT")
        with self._lock:
            went_offline = self.fleet.on_alive(found.vehicle, found.service, alive)
        if went_offline is None:
            self.runtime.health.reject("too_many_tokens", str(sample.key_expr))
            return
        log.info("%s/%s %s", found.vehicle, found.service, "alive" if alive else "gone")
        if went_offline:
            self._offline(found.vehicle, found.service)
        elif alive:
            self._back(found.vehicle)

    def _vehicle(self, key: str, vehicle: str | None = None) -> VehicleInfo | None:
        """The known truck a key belongs to; None (counted) for another's message or an unknown truck."""
        found = match_key(key, self.runtime.root)
        if found is None or found.vehicle == "_":
            return None
        if vehicle is not None and vehicle != found.vehicle:
            self.runtime.health.reject("wrong_vehicle", key)
            return None
        info = self.fleet.known(found.vehicle)
        if info is None:
            self.runtime.health.reject("unknown_vehicle", key)
        return info

    def on_pose(self, message: Message, key: str) -> None:
        assert isinstance(message, Pose2D)
        with self._lock:
            if (info := self._vehicle(key)) is not None:
                info.pose, info.pose_time = (message.x, message.y, message.theta), self.clock()
                info.pose_stamp = message.stamp

    def on_state(self, message: Message, key: str) -> None:
        assert isinstance(message, ControllerState)
        with self._lock:
            if (info := self._vehicle(key, message.vehicle)) is not None:
                info.mode = message.mode
                info.state_goal_id, info.state_time = message.goal_id, self.clock()
                if info.goal_state in ("accepted", "active") and message.goal_id == info.goal_id:
                    info.error_position, info.error_heading = message.rho, message.theta_e

    def on_feedback(self, message: Message, key: str) -> None:
        assert isinstance(message, ActuatorFeedback)
        with self._lock:
            if (info := self._vehicle(key, message.vehicle)) is not None:
                info.estop_holds = list(message.estop_holds)
                info.plc_faults = tuple(
                    f for f in message.faults if f in ("drive_fault", "steer_fault", "watchdog_tripped")
                )
                if message.faults:
                    info.last_fault = "plc: " + ", ".join(message.faults)

    def on_goal_status(self, message: Message, key: str) -> None:
        assert isinstance(message, GoalStatus)
        with self._lock:
            info = self._vehicle(key, message.vehicle)
            if info is None:
                return
            if message.state in TERMINAL:
                self.traffic_ended(info.vehicle, message.goal_id)
            if info.goal_id not in (None, message.goal_id) and message.state in TERMINAL:
                return  # an old goal ending after a newer one took over
            info.goal_id, info.goal_state = message.goal_id, message.state
            if message.state in TERMINAL:
                info.goal_pose = None
            if message.error_position is not None:
                info.error_position, info.error_heading = message.error_position, message.error_heading
            if message.state in ("aborted", "canceled"):
                info.last_fault = f"goal {message.goal_id} {message.state}: {message.reason}"
            run = info.mission
            if run is not None and message.goal_id == run.goal_id():
                run.reconcile_at = None  # the truck said what became of the step
            if run is not None and message.goal_id == run.goal_id() and message.state in TERMINAL:
                if message.state == "succeeded":
                    if run.dwell_until is None:  # (a status repeated after a silence starts no second dwell)
                        run.dwell_until = self.clock() + run.mission.steps[run.step].dwell
                else:
                    log.warning("mission %s failed at step %d: %s", run.mission.mission_id, run.step, message.reason)
                    info.mission = None

    # -- requests --------------------------------------------------------------------------------------------
    def _decode(self, model: type[Message], payload: bytes, waited: float, what: str) -> Message | bytes:
        """The request, or the refusal's reply (malformed, or too old to act on)."""
        try:
            request = decode(model, payload)
        except MessageRejected as error:
            return self._refuse(error.reason, f"malformed {what}: {error.detail}")
        refusal = request_age_refusal(request, now_ns(), waited)
        if refusal is not None:
            return self._refuse("stale_request", refusal)
        return request

    def handle_goal(self, payload: bytes, waited: float = 0.0) -> bytes:
        goal = self._decode(Goal, payload, waited, "goal")
        if isinstance(goal, bytes):
            return goal
        assert isinstance(goal, Goal)
        if self.desk is not None and goal.vehicle == "any":
            return self._refuse("invalid_request", "with a site layout, send 'any' truck to a station (--station)")
        if goal.node is not None and self.desk is None:
            goal = goal.model_copy(update={"node": None})  # free space: a node's name means nothing here
        with self._lock:
            vehicle = self._choose(goal.vehicle, goal.x, goal.y)
            if isinstance(vehicle, bytes):
                return vehicle
            if self.desk is None and (clash := self.footprint_refusal(goal, vehicle)) is not None:
                return self._refuse("goal_footprint", f"goal {goal.goal_id} refused: {clash}")
            info = self.fleet.get(vehicle)
            if goal.queue == "enqueue" and not info.idle:
                if len(info.queue) >= MAX_QUEUED:
                    return self._refuse("queue_full", f"{vehicle} has {MAX_QUEUED} goals queued already")
                info.queue.append(goal.model_copy(update={"vehicle": vehicle}))
                return reply(
                    True, f"queued behind {len(info.queue) - 1} goal(s)", vehicle=vehicle, goal_id=goal.goal_id
                )
            if goal.queue == "replace":
                info.queue.clear()
                info.mission = None
        return self._send_goal(goal.model_copy(update={"vehicle": vehicle}))

    def _send_goal(self, goal: Goal) -> bytes:
        """To its truck: straight (free space), or with a site layout routed to the node it is on."""
        routed = self.route_pose_goal(goal)
        return routed if routed is not None else self._forward(goal)

    def _choose(self, target: str, x: float, y: float) -> str | bytes:
        held = self.estops.held()
        if target == "any":
            vehicle = self.fleet.nearest_idle(x, y, exclude=held)
            if vehicle is None:
                online = [v for v, i in self.fleet.vehicles.items() if i.online]
                text = "no idle truck" + (f" (online: {', '.join(online)})" if online else " online")
                return self._refuse("no_idle_truck", text)
            return vehicle
        info = self.fleet.known(target)
        if info is None or not info.services:
            return self._refuse("unknown_vehicle", f"unknown vehicle {target!r}: no service of it is alive")
        if not info.online:
            missing = sorted({"localisation", "controller", "plc"} - info.services)
            return self._refuse("vehicle_offline", f"vehicle {target} is offline: {', '.join(missing)} not alive")
        if target in held:
            return self._refuse("estop_held", f"vehicle {target} is e-stopped by the dispatcher: release it first")
        return target

    def _forward(self, goal: Goal) -> bytes:
        """Send a goal to its truck's controller, within what is left of the goal's own ``max_age``."""
        left = goal.max_age - (now_ns() - goal.stamp) / 1e9
        if left <= REPLY_MARGIN + 0.05:
            return self._refuse("stale_request", f"goal {goal.goal_id} is out of time before it could be sent")
        key = GOAL.key(goal.vehicle, root=self.runtime.root)
        # The truck may act on it only while this dispatcher still waits for the answer: a goal held up on the
        # way (a Wi-Fi dropout shorter than the link's lease) and delivered after the operator was told it failed
        # is refused by the controller as too old.
        wait = answer_wait(left)
        goal = goal.model_copy(update={"max_age": goal.max_age - left + wait})
        answer = self._query(key, goal.to_json(), GoalReply, wait)
        if answer is None:
            return self._refuse(
                "controller_silent",
                f"controller of {goal.vehicle} did not answer within {wait:.1f} s (it will not act on it later)",
                vehicle=goal.vehicle,
                goal_id=goal.goal_id,
            )
        if answer.accepted:
            with self._lock:
                info = self.fleet.get(goal.vehicle)
                info.goal_id, info.goal_state = goal.goal_id, "accepted"
                info.goal_pose = (goal.x, goal.y, goal.theta)
                info.error_position = info.error_heading = None
        else:
            self.runtime.health.reject("goal_refused", answer.reason)
        return reply(answer.accepted, answer.reason, vehicle=goal.vehicle, goal_id=goal.goal_id)

    def _query(self, key: str, payload: bytes, model: type[GoalReply], timeout: float) -> GoalReply | None:
        return self.runtime.ask(key, payload, model, timeout)

    def handle_request(self, payload: bytes, waited: float = 0.0) -> bytes:
        request = self._decode(DispatchRequest, payload, waited, "request")
        if isinstance(request, bytes):
            return request
        assert isinstance(request, DispatchRequest)
        with self._lock:
            known = sorted(v for v, i in self.fleet.vehicles.items() if i.services)
        targets = known if request.vehicle == "any" else [request.vehicle]
        if request.vehicle != "any" and request.vehicle not in known:
            return self._refuse("unknown_vehicle", f"unknown vehicle {request.vehicle!r}: no service of it is alive")
        if request.action == "cancel":
            if request.vehicle == "any":
                return self._refuse("invalid_request", "cancel needs one vehicle, not 'any'")
            return self._cancel(request)
        engaged = request.action == "estop"
        keyless: list[str] = []
        held = self.estops.held()
        with self._lock:
            for vehicle in targets:
                info = self.fleet.get(vehicle)
                if engaged:
                    info.queue.clear()
                    info.mission = None
                elif vehicle not in held and HOLD in info.estop_holds:
                    keyless.append(vehicle)
        self.estops.set(targets, engaged, request.reason or f"{request.action} by {request.source}")
        said = f"e-stop {'engaged' if engaged else 'released'}"
        if keyless:
            # Held by a dispatcher before this one, whose key this one was not given (no --estop-keys).
            said += (
                f"; {', '.join(keyless)} still held by a hold this dispatcher has no key for (engaged before it"
                " started, without --estop-keys): restart that truck's plc and controller to clear it"
            )
        return reply(True, said, vehicles=targets)

    def _cancel(self, request: DispatchRequest) -> bytes:
        with self._lock:
            info = self.fleet.get(request.vehicle)
            info.queue.clear()
            info.mission = None
        key = GOAL_CANCEL.key(request.vehicle, root=self.runtime.root)
        left = request.max_age - (now_ns() - request.stamp) / 1e9
        cancel = GoalCancel(
            stamp=request.stamp,
            reason=request.reason or f"canceled by {request.source}",
            max_age=request.max_age,
        )
        answer = self._query(key, cancel.to_json(), GoalReply, max(0.1, answer_wait(left)))
        if answer is None:
            return self._refuse(
                "controller_silent", f"controller of {request.vehicle} did not answer", vehicle=request.vehicle
            )
        return reply(answer.accepted, answer.reason, vehicle=request.vehicle, goal_id=answer.goal_id)

    def handle_status(self, payload: bytes, waited: float = 0.0) -> bytes:
        now = self.clock()
        with self._lock:
            for vehicle, info in self.fleet.vehicles.items():
                info.traffic = self.traffic_status(vehicle)
            vehicles = [info.status(now) for _, info in sorted(self.fleet.vehicles.items())]
        return FleetStatus(stamp=now_ns(), vehicles=vehicles).to_json()

    # -- periodic work ---------------------------------------------------------------------------------------
    def tick(self) -> None:
        now = self.clock()
        to_step, to_send, to_revoke = [], [], []
        with self._lock:
            for vehicle, info in self.fleet.vehicles.items():
                run = info.mission
                if not info.online:
                    continue  # its mission and queue wait for it
                resend, revoke = self._reconcile(info, now)
                if resend:
                    to_step.append(vehicle)
                if revoke is not None:
                    to_revoke.append((vehicle, revoke))
                if run is not None and run.dwell_until is not None and now >= run.dwell_until:
                    if run.step + 1 < len(run.mission.steps):
                        run.step += 1
                        to_step.append(vehicle)
                    else:
                        log.info("mission %s done on %s", run.mission.mission_id, vehicle)
                        info.mission = None
                free = info.goal_state in (None, *TERMINAL) and not info.sending
                if info.mission is None and info.queue and info.online and free:
                    goal = info.queue.popleft()  # sent now, on the dispatcher's own clock
                    info.sending = True  # one at a time: the next waits for this one's answer
                    to_send.append(goal.model_copy(update={"stamp": now_ns(), "max_age": FORWARD_TIMEOUT + 1.0}))
        for vehicle, goal_id in to_revoke:
            self.later(partial(self._revoke, vehicle, goal_id))
        for vehicle in to_step:
            self.later(partial(self._send_step, vehicle))
        for goal in to_send:
            self.later(partial(self._send_queued, goal))
        self.estops.repeat(now)
        self.traffic_tick()
