"""The truck driven through the dispatcher: the order's next released edge becomes one goal, sent (and cancelled)
on a sender thread so that waiting for the dispatcher holds up neither MQTT nor the bus; the controller's goal
status moves the order on."""

from __future__ import annotations

import itertools
import logging
import math
import queue
import re
import threading
from collections.abc import Callable
from functools import partial

from schemas import DispatchReply, DispatchRequest, Goal, GoalStatus, Message, now_ns
from schemas.keys import DISPATCH_GOAL, DISPATCH_REQUEST
from schemas.vda5050 import ActionStatus, error
from services.common.runtime import ServiceRuntime
from services.vda5050.orders import Target, instant_action_state
from services.vda5050.truck import DrivenGoal, GatewaySettings, Truck

log = logging.getLogger(__name__)
QUERY_TIMEOUT = 5.0
SOURCE = "vda5050"


_LAYOUT_ID = re.compile(r"^[^\s/]{1,128}$")
"""A node id the dispatcher can check against its layout (with a layout, it must be one of its nodes)."""


class Driving:
    """The goal half of the gateway."""

    runtime: ServiceRuntime
    settings: GatewaySettings
    clock: Callable[[], float]
    _lock: threading.RLock
    _outbox: queue.Queue[Callable[[], object]]
    _run_id: str
    _goals: itertools.count[int]
    # the gateway's (annotations only, so that nothing here shadows them)
    publish_state: Callable[[Truck], None]
    _known: Callable[..., Truck | None]

    def _drive(self, truck: Truck) -> None:
        """Send the next goal of the order, if one is due and none is on its way."""
        if truck.sending or (truck.goal is not None and truck.goal.cancelling):
            return
        target = truck.book.next_target(truck.view.pose)
        if target is None or (truck.goal is not None and truck.goal.target == target):
            return
        goal = DrivenGoal(f"vda.{self._run_id}.{next(self._goals)}", target)
        truck.goal, truck.sending = goal, True
        self.later(partial(self._send_goal, truck, goal))

    def _pass_through(self, truck: Truck, pose: tuple[float, float, float]) -> None:
        """An intermediate node the truck may pass through counts as reached once the truck is within its pass
        radius (and heading): the next goal goes out at once and replaces this one, so the truck drives on."""
        driven = truck.goal
        if driven is None or driven.cancelling or truck.sending:
            return
        t, radius = driven.target, driven.target.pass_radius
        if radius is None or math.hypot(pose[0] - t.x, pose[1] - t.y) > radius:
            return
        if t.pass_heading is not None and abs(math.remainder(pose[2] - t.theta, math.tau)) > t.pass_heading:
            return
        truck.goal = None  # its end (canceled, replaced by the next goal) is no longer ours to follow
        truck.book.reached(t.node_id, t.sequence_id)
        log.info("%s: node %s passed through", truck.vehicle, t.node_id)
        self._drive(truck)
        self.publish_state(truck)

    def _send_goal(self, truck: Truck, driven: DrivenGoal) -> None:
        t = driven.target
        goal = Goal(
            stamp=now_ns(),
            goal_id=driven.goal_id,
            vehicle=truck.vehicle,
            x=t.x,
            y=t.y,
            theta=t.theta,
            tolerance_position=t.tolerance_position,
            tolerance_heading=t.tolerance_heading,
            max_speed=t.max_speed,
            max_age=QUERY_TIMEOUT,
            node=t.node_id if _LAYOUT_ID.match(t.node_id) else None,
        )
        answer = self._query(DISPATCH_GOAL.key("_", root=self.runtime.root), goal.to_json())
        with self._lock:
            truck.sending = False
            if answer is not None and answer.accepted:
                log.info("%s: driving to node %s as goal %s", truck.vehicle, t.node_id, driven.goal_id)
                return
            reason = "the dispatcher did not answer" if answer is None else answer.reason
            if truck.goal is driven:
                truck.goal = None
                self._failed(truck, t, "orderError", reason, f"node {t.node_id!r} could not be driven to: {reason}")
                self.publish_state(truck)

    @staticmethod
    def _failed(truck: Truck, target: Target, kind: str, reason: str, text: str) -> None:
        """The order stops at ``target`` (until the master cancels or updates it), with the error saying why."""
        book = truck.book
        book.failed = reason
        refs = {"nodeId": target.node_id, "orderId": book.order_id, "orderUpdateId": book.order_update_id}
        truck.add_errors([error(kind, text, **refs)])

    def _stop_goal(self, truck: Truck, reason: str) -> None:
        if truck.goal is None:
            return
        truck.goal.cancelling = True
        request = DispatchRequest(stamp=now_ns(), action="cancel", vehicle=truck.vehicle, source=SOURCE, reason=reason)
        self.later(partial(self._cancel, truck, request))

    def _cancel(self, truck: Truck, request: DispatchRequest) -> None:
        answer = self._query(DISPATCH_REQUEST.key("_", root=self.runtime.root), request.to_json())
        if answer is None or not answer.accepted:
            log.warning("%s: cancel refused: %s", truck.vehicle, answer.reason if answer else "no answer")
            with self._lock:  # the controller has no goal of ours left (or cannot be reached): nothing to wait for
                if truck.goal is not None and truck.goal.cancelling:
                    truck.goal = None

    def _query(self, key: str, payload: bytes) -> DispatchReply | None:
        return self.runtime.ask(key, payload, DispatchReply, QUERY_TIMEOUT)

    def later(self, send: Callable[[], object]) -> None:
        self._outbox.put(send)

    def on_goal_status(self, message: Message, key: str) -> None:
        assert isinstance(message, GoalStatus)
        truck = self._known(key, message.vehicle)
        if truck is None:
            return
        with self._lock:
            driven = truck.goal
            if driven is None or message.goal_id != driven.goal_id or message.state in ("accepted", "active"):
                return
            truck.goal = None
            t = driven.target
            if message.state == "succeeded":
                truck.book.reached(t.node_id, t.sequence_id)
                log.info("%s: node %s reached (%s m)", truck.vehicle, t.node_id, message.error_position)
            elif not driven.cancelling:
                text = f"goal to node {t.node_id!r} {message.state}: {message.reason}"
                self._failed(truck, t, "navigationError", message.reason or message.state, text)
            self._drive(truck)
            self.publish_state(truck)

    def _finish_waiting(self, truck: Truck, now: float) -> None:
        """cancelOrder and startPause are done when the truck has no goal left and stands still."""
        if not truck.waiting_actions or truck.goal is not None or truck.sending or truck.view.driving(now):
            return
        for action in truck.waiting_actions:
            if action.actionType == "cancelOrder":
                truck.book.cancel()
            truck.book.record_action(instant_action_state(action.actionId, action.actionType, ActionStatus.FINISHED))
        truck.waiting_actions.clear()
        self.publish_state(truck)
