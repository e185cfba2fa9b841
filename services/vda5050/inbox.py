"""What a master control sends, taken in: orders into the truck's order book, instant actions done or refused.
Every refusal is a VDA 5050 error in the truck's state (with the references a master needs), never a drop."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from typing import Literal

from pydantic import ValidationError

from schemas.vda5050 import MAX_FRAME, PROTOCOL_VERSION, Action, ActionStatus, InstantActions, Order, VdaError, error
from services.common.runtime import ServiceRuntime
from services.vda5050.orders import instant_action_state, order_refs
from services.vda5050.truck import GatewaySettings, Truck

log = logging.getLogger(__name__)


class Inbox:
    """The MQTT-in half of the gateway (it calls the gateway's publishing and driving)."""

    runtime: ServiceRuntime
    settings: GatewaySettings
    clock: Callable[[], float]
    _lock: threading.RLock
    # the gateway's own, and Driving's (annotations only, so that nothing here shadows them)
    publish_state: Callable[[Truck], None]
    publish_factsheet: Callable[[Truck], None]
    _mirror: Callable[[Truck, str, Literal["in", "out"], str, bytes], None]
    _drive: Callable[[Truck], None]
    _stop_goal: Callable[[Truck, str], None]

    def on_mqtt(self, truck: Truck, mqtt_topic: str, payload: bytes) -> None:
        name = mqtt_topic.rsplit("/", 1)[-1]
        if name not in ("order", "instantActions"):
            self.runtime.health.reject("mqtt_unexpected_topic", mqtt_topic[:200])
            return
        self.runtime.health.count(f"mqtt_in_{name}")
        self._mirror(truck, name, "in", mqtt_topic, payload)
        if len(payload) > MAX_FRAME:
            self._refused(
                truck, [error("validationError", f"{name} of {len(payload)} bytes is too large", topic=name)], name
            )
            return
        with self._lock:
            if name == "order":
                self._on_order(truck, payload)
            elif name == "instantActions":
                self._on_instant_actions(truck, payload)

    def _refused(self, truck: Truck, errors: list[VdaError], what: str) -> None:
        for item in errors:
            self.runtime.health.reject(f"{what}_{item.errorType}", item.errorDescription or "")
        truck.add_errors(errors)
        self.publish_state(truck)

    def _header_problem(self, truck: Truck, message: Order | InstantActions) -> str | None:
        if message.serialNumber != truck.vehicle or message.manufacturer != self.settings.manufacturer:
            return (
                f"the message is for {message.manufacturer}/{message.serialNumber}, sent on the topic of "
                f"{self.settings.manufacturer}/{truck.vehicle}"
            )
        if not message.version.startswith("2."):
            return f"protocol version {message.version!r} is not supported (expected {PROTOCOL_VERSION})"
        return None

    def _on_order(self, truck: Truck, payload: bytes) -> None:
        try:
            order = Order.model_validate_json(payload)
        except ValidationError as problem:
            refs = _ids(payload)
            self._refused(
                truck, [error("validationError", f"invalid order: {_first(problem)}", topic="order", **refs)], "order"
            )
            return
        header = self._header_problem(truck, order)
        if header is not None:
            self._refused(truck, [error("validationError", header, **order_refs(order))], "order")
            return
        outcome, errors = truck.book.receive(order, truck.site, truck.view.pose, truck.view.estop(self.clock()))
        if outcome == "rejected":
            self._refused(truck, errors, "order")
            return
        if outcome == "accepted":
            truck.order_errors = []  # the errors of earlier orders are resolved by this one
            log.info("%s: order %s/%d accepted", truck.vehicle, order.orderId, order.orderUpdateId)
        self._drive(truck)
        self.publish_state(truck)

    def _on_instant_actions(self, truck: Truck, payload: bytes) -> None:
        try:
            message = InstantActions.model_validate_json(payload)
        except ValidationError as problem:
            self._refused(
                truck,
                [error("validationError", f"invalid instantActions: {_first(problem)}", topic="instantActions")],
                "actions",
            )
            return
        header = self._header_problem(truck, message)
        if header is not None:
            self._refused(
                truck, [error("validationError", header, topic="instantActions", headerId=message.headerId)], "actions"
            )
            return
        for action in message.actions:
            self._instant(truck, action)
        self.publish_state(truck)

    def _instant(self, truck: Truck, action: Action) -> None:
        kind, book = action.actionType, truck.book

        def record(status: ActionStatus, result: str = "") -> None:
            book.record_action(instant_action_state(action.actionId, kind, status, result))

        if kind == "stateRequest":
            record(ActionStatus.FINISHED)
        elif kind == "factsheetRequest":
            self.publish_factsheet(truck)
            record(ActionStatus.FINISHED)
        elif kind == "cancelOrder":
            if not book.active and truck.goal is None:
                record(ActionStatus.FAILED, "no order to cancel")
                text = "there is no active order"
                refs = {"topic": "instantActions", "actionId": action.actionId, "orderId": book.order_id or None}
                truck.add_errors([error("noOrderToCancel", text, **refs)])
                return
            book.cancelling = True  # cleared, with the action FINISHED, once the truck has stopped
            record(ActionStatus.RUNNING)
            truck.waiting_actions.append(action)
            self._stop_goal(truck, "cancelOrder from the master control")
        elif kind == "startPause":
            book.paused = True
            record(ActionStatus.RUNNING)
            truck.waiting_actions.append(action)
            self._stop_goal(truck, "paused by the master control")
        elif kind == "stopPause":
            book.paused = False
            record(ActionStatus.FINISHED)
            self._drive(truck)
        else:
            record(ActionStatus.FAILED, f"{kind!r} is not an action this truck can do")
            refs = {"topic": "instantActions", "actionId": action.actionId, "actionType": kind}
            truck.add_errors([error("instantActionError", f"unsupported instant action {kind!r}", **refs)])


def _first(problem: ValidationError) -> str:
    item = problem.errors()[0]
    where = ".".join(str(p) for p in item["loc"]) or "message"
    return f"{where}: {item['msg']}"[:300]


def _ids(payload: bytes) -> dict[str, object]:
    """The orderId and orderUpdateId of a payload that failed validation, where they can be read."""
    try:
        data = json.loads(payload)
    except (ValueError, RecursionError):
        return {}
    if not isinstance(data, dict):
        return {}
    out: dict[str, object] = {}
    for name in ("orderId", "orderUpdateId"):
        value = data.get(name)
        if isinstance(value, str | int) and not isinstance(value, bool) and len(str(value)) <= 256:
            out[name] = value
    return out
