"""The VDA 5050 gateway: each truck appears on MQTT as a VDA 5050 vehicle (serialNumber = its id), and the
gateway drives it through the dispatcher: an order's released edges become goals, one after the other; instant
actions cancel, pause, resume and report; state goes out at 1 Hz and on every event, visualization at 10 Hz.

Every MQTT message in and out is mirrored onto ``<root>/<v>/vda5050/<topic>`` so the recorder keeps it.
Nothing a master sends is trusted beyond its schema and the order rules; every refusal is a VDA 5050 error in
the truck's state, never a silent drop.
"""

from __future__ import annotations

import itertools
import json
import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Literal

from pydantic import ValidationError

from schemas import (
    ActuatorFeedback,
    DispatchReply,
    DispatchRequest,
    Goal,
    GoalStatus,
    Message,
    MessageRejected,
    Pose2D,
    decode,
    now_ns,
)
from schemas.keys import ALIVE, DISPATCH_GOAL, DISPATCH_REQUEST, FEEDBACK, GOAL_STATUS, POSE, VDA5050, match_key
from schemas.vda5050 import (
    MAX_FRAME,
    PROTOCOL_VERSION,
    Action,
    ActionStatus,
    Connection,
    InstantActions,
    Order,
    Vda5050Frame,
    VdaError,
    error,
    iso_now,
    topic,
)
from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.runtime import ServiceRuntime
from services.vda5050.mqtt_link import QOS, BrokerSettings, MqttLink
from services.vda5050.orders import OrderBook, Site, Target, instant_action_state
from services.vda5050.report import TruckView, build_factsheet, build_state, build_visualization

log = logging.getLogger(__name__)
TICK = 0.05
STATE_PERIOD = 1.0
VISUALIZATION_PERIOD = 0.1
QUERY_TIMEOUT = 5.0
MAX_ORDER_ERRORS = 20
SOURCE = "vda5050"


@dataclass(frozen=True)
class GatewaySettings:
    broker: BrokerSettings
    interface: str = "uagv"
    manufacturer: str = "forkfleet"
    vehicles: tuple[str, ...] = ()
    """The trucks to serve; empty: every truck whose services appear on the bus."""
    map_id: str = "site"
    profiles: dict[str, VehicleProfile] = field(default_factory=dict)
    default_profile: VehicleProfile = PAPER_TRUCK


@dataclass
class DrivenGoal:
    goal_id: str
    target: Target
    cancelling: bool = False


@dataclass
class Truck:
    """Everything the gateway keeps for one truck."""

    vehicle: str
    profile: VehicleProfile
    site: Site
    link: MqttLink | None = None
    book: OrderBook = field(default_factory=OrderBook)
    view: TruckView = field(default_factory=TruckView)
    headers: dict[str, itertools.count[int]] = field(default_factory=dict)
    order_errors: list[VdaError] = field(default_factory=list)
    goal: DrivenGoal | None = None
    sending: bool = False
    waiting_actions: list[Action] = field(default_factory=list)
    """cancelOrder and startPause, finished once the truck has no goal left."""
    next_state: float = 0.0
    next_visualization: float = 0.0
    signature: tuple[object, ...] = ()

    def header(self, name: str, manufacturer: str) -> dict[str, object]:
        counter = self.headers.setdefault(name, itertools.count())
        return {
            "headerId": next(counter),
            "timestamp": iso_now(),
            "version": PROTOCOL_VERSION,
            "manufacturer": manufacturer,
            "serialNumber": self.vehicle,
        }

    def add_errors(self, errors: list[VdaError]) -> None:
        self.order_errors = (self.order_errors + errors)[-MAX_ORDER_ERRORS:]


class Gateway:
    def __init__(self, runtime: ServiceRuntime, settings: GatewaySettings, clock: Callable[[], float] = time.monotonic):
        self.runtime = runtime
        self.settings = settings
        self.clock = clock
        self.trucks: dict[str, Truck] = {}
        self._lock = threading.RLock()
        self._outbox: queue.Queue[Callable[[], object]] = queue.Queue()
        self._run_id = secrets.token_hex(3)
        self._goals = itertools.count(1)

    # -- wiring ------------------------------------------------------------------------------------------------
    def run(self) -> None:
        rt = self.runtime
        for vehicle in self.settings.vehicles:
            self._truck(vehicle)
        rt.declare(rt.session.liveliness().declare_subscriber(ALIVE.pattern("*", rt.root), self.on_alive, history=True))
        rt.subscribe(POSE, self.on_pose, vehicle="*")
        rt.subscribe(FEEDBACK, self.on_feedback, vehicle="*")
        rt.subscribe(GOAL_STATUS, self.on_goal_status, vehicle="*")
        threading.Thread(target=self._send_later, name="vda5050-sender", daemon=True).start()
        rt.announce()
        log.info("vda5050 gateway on %s, interface %s", self.settings.broker.describe(), self.settings.interface)
        try:
            while not rt.stop_event.wait(TICK):
                try:
                    self.tick()
                except Exception:
                    rt.health.reject("tick_error", "see the log")
                    log.exception("vda5050: periodic work failed")
        finally:
            self.close()

    def close(self) -> None:
        with self._lock:
            trucks = list(self.trucks.values())
        for truck in trucks:
            if truck.link is not None:
                truck.link.stop(last=(self._topic(truck, "connection"), self._connection(truck, "OFFLINE")))

    def _topic(self, truck: Truck, name: str) -> str:
        return topic(self.settings.interface, self.settings.manufacturer, truck.vehicle, name)

    def _truck(self, vehicle: str) -> Truck:
        """The truck, made (and its MQTT client started) when first seen."""
        with self._lock:
            truck = self.trucks.get(vehicle)
            if truck is not None:
                return truck
            profile = self.settings.profiles.get(vehicle, self.settings.default_profile)
            truck = Truck(vehicle, profile, Site(self.settings.map_id, profile.workspace.bounds()))
            self.trucks[vehicle] = truck
        will = (self._topic(truck, "connection"), self._connection(truck, "CONNECTIONBROKEN"))
        truck.link = MqttLink(
            f"forkfleet-{self.settings.manufacturer}-{vehicle}-{self._run_id}",
            self.settings.broker,
            [self._topic(truck, "order"), self._topic(truck, "instantActions")],
            partial(self.on_mqtt, truck),
            partial(self.on_online, truck),
            will,
        )
        truck.link.start()
        return truck

    def _connection(self, truck: Truck, state: str) -> bytes:
        header = truck.header("connection", self.settings.manufacturer)
        return Connection.model_validate({**header, "connectionState": state}).to_json()

    # -- MQTT out ----------------------------------------------------------------------------------------------
    def _send(self, truck: Truck, name: str, payload: bytes, retain: bool = False) -> None:
        mqtt_topic = self._topic(truck, name)
        if truck.link is not None and truck.link.publish(mqtt_topic, payload, QOS[name], retain):
            self.runtime.health.count(f"mqtt_out_{name}")
        else:
            self.runtime.health.count("mqtt_not_connected")
        self._mirror(truck, name, "out", mqtt_topic, payload)

    def _mirror(
        self, truck: Truck, name: str, direction: Literal["in", "out"], mqtt_topic: str, payload: bytes
    ) -> None:
        frame = Vda5050Frame(
            stamp=now_ns(),
            direction=direction,
            topic=mqtt_topic[:1024],
            payload=payload[:MAX_FRAME].decode("utf-8", "replace"),
        )
        self.runtime.put(VDA5050.key(truck.vehicle, name, self.runtime.root), frame)

    def publish_state(self, truck: Truck) -> None:
        now = self.clock()
        header = truck.header("state", self.settings.manufacturer)
        book, view = truck.book, truck.view
        state = build_state(book, view, truck.profile, self.settings.map_id, now, header, truck.order_errors)
        self._send(truck, "state", state.to_json())
        truck.next_state = now + STATE_PERIOD

    def publish_factsheet(self, truck: Truck) -> None:
        """The factsheet, retained: a master that connects later finds it."""
        header = truck.header("factsheet", self.settings.manufacturer)
        self._send(truck, "factsheet", build_factsheet(truck.profile, header).to_json(), retain=True)

    def on_online(self, truck: Truck) -> None:
        """A (re)connection: the truck says it is online, what it is and where it stands."""
        with self._lock:
            self._send(truck, "connection", self._connection(truck, "ONLINE"), retain=True)
            self.publish_factsheet(truck)
            self.publish_state(truck)

    # -- MQTT in -----------------------------------------------------------------------------------------------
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
        refs = {
            "topic": "order",
            "headerId": order.headerId,
            "orderId": order.orderId,
            "orderUpdateId": order.orderUpdateId,
        }
        header = self._header_problem(truck, order)
        if header is not None:
            self._refused(truck, [error("validationError", header, **refs)], "order")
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

    # -- driving -----------------------------------------------------------------------------------------------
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
            max_age=QUERY_TIMEOUT,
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
                truck.book.failed = reason
                truck.add_errors(
                    [error("orderError", f"node {t.node_id!r} could not be driven to: {reason}", nodeId=t.node_id,
                           orderId=truck.book.order_id, orderUpdateId=truck.book.order_update_id)]
                )  # fmt: skip
                self.publish_state(truck)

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
        for response in self.runtime.session.get(key, payload=payload, timeout=QUERY_TIMEOUT):
            if response.ok is None:
                continue
            try:
                return decode(DispatchReply, response.ok.payload.to_bytes())
            except MessageRejected as problem:
                self.runtime.health.reject(problem.reason, key)
        return None

    def later(self, send: Callable[[], object]) -> None:
        self._outbox.put(send)

    def _send_later(self) -> None:
        while not self.runtime.stop_event.is_set():
            try:
                send = self._outbox.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                send()
            except Exception:
                self.runtime.health.reject("send_error", "see the log")
                log.exception("vda5050: sending failed")

    # -- what the bus says ---------------------------------------------------------------------------------
    def _known(self, key: str, vehicle: str | None = None) -> Truck | None:
        found = match_key(key, self.runtime.root)
        if found is None or found.vehicle == "_" or (vehicle is not None and vehicle != found.vehicle):
            return None
        with self._lock:
            return self.trucks.get(found.vehicle)

    def on_alive(self, sample: Any) -> None:
        found = match_key(str(sample.key_expr), self.runtime.root)
        if found is None or found.vehicle == "_" or found.service is None:
            return
        wanted = self.settings.vehicles
        if wanted and found.vehicle not in wanted:
            return
        truck = self._truck(found.vehicle)
        with self._lock:
            if str(sample.kind).endswith("PUT"):
                truck.view.alive.add(found.service)
            else:
                truck.view.alive.discard(found.service)

    def on_pose(self, message: Message, key: str) -> None:
        assert isinstance(message, Pose2D)
        if (truck := self._known(key)) is not None:
            with self._lock:
                truck.view.pose, truck.view.quality = (message.x, message.y, message.theta), message.quality
                truck.view.pose_time = self.clock()

    def on_feedback(self, message: Message, key: str) -> None:
        assert isinstance(message, ActuatorFeedback)
        if (truck := self._known(key, message.vehicle)) is not None:
            with self._lock:
                view = truck.view
                view.v, view.delta, view.feedback_time = message.v, message.delta, self.clock()
                view.estop_holds = tuple(message.estop_holds)
                view.estop_button = message.status.estop and not message.estop_holds
                view.plc_faults = tuple(message.faults)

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
                truck.book.failed = message.reason or message.state
                truck.add_errors(
                    [error("navigationError", f"goal to node {t.node_id!r} {message.state}: {message.reason}",
                           nodeId=t.node_id, orderId=truck.book.order_id, orderUpdateId=truck.book.order_update_id)]
                )  # fmt: skip
            self._drive(truck)
            self.publish_state(truck)

    # -- periodic work -------------------------------------------------------------------------------------
    def tick(self) -> None:
        now = self.clock()
        with self._lock:
            trucks = list(self.trucks.values())
        for truck in trucks:
            with self._lock:
                self._finish_waiting(truck, now)
                self._drive(truck)
                view = truck.view
                signature = (view.driving(now), view.estop(now), view.position_known(now), tuple(sorted(view.alive)),
                             view.plc_faults)  # fmt: skip
                if signature != truck.signature or now >= truck.next_state:
                    truck.signature = signature
                    self.publish_state(truck)
                if now >= truck.next_visualization:
                    truck.next_visualization = max(now, truck.next_visualization + VISUALIZATION_PERIOD)
                    header = truck.header("visualization", self.settings.manufacturer)
                    vis = build_visualization(view, truck.profile, self.settings.map_id, now, header)
                    self._send(truck, "visualization", vis.to_json())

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
