"""The VDA 5050 gateway: each truck appears on MQTT as a VDA 5050 vehicle (serialNumber = its id), and the
gateway drives it through the dispatcher: an order's released edges become goals, one after the other; instant
actions cancel, pause, resume and report; state goes out at 1 Hz and on every event, visualization at 10 Hz.

Every MQTT message in and out is mirrored onto ``<root>/<v>/vda5050/<topic>`` so the recorder keeps it.
Nothing a master sends is trusted beyond its schema and the order rules; every refusal is a VDA 5050 error in
the truck's state, never a silent drop.
"""

from __future__ import annotations

import itertools
import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable
from functools import partial
from typing import Any, Literal

from schemas import (
    ActuatorFeedback,
    Message,
    Pose2D,
    now_ns,
)
from schemas.keys import ALIVE, FEEDBACK, GOAL_STATUS, POSE, TRAFFIC, VDA5050, match_key
from schemas.traffic import TrafficView
from schemas.vda5050 import (
    MAX_FRAME,
    Connection,
    Vda5050Frame,
    topic,
)
from services.common.runtime import ServiceRuntime
from services.vda5050.driving import Driving
from services.vda5050.inbox import Inbox
from services.vda5050.mqtt_link import QOS, MqttLink
from services.vda5050.orders import Site
from services.vda5050.report import build_factsheet, build_state, build_visualization
from services.vda5050.truck import GatewaySettings, Truck

log = logging.getLogger(__name__)
TICK = 0.05
STATE_PERIOD = 1.0
VISUALIZATION_PERIOD = 0.1


class Gateway(Inbox, Driving):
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
        rt.subscribe(TRAFFIC, self.on_traffic, vehicle="_")
        rt.run_sends(self._outbox, "vda5050-sender")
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
            self._event(truck, self.clock())

    def on_pose(self, message: Message, key: str) -> None:
        assert isinstance(message, Pose2D)
        if (truck := self._known(key)) is not None:
            with self._lock:
                truck.view.pose, truck.view.quality = (message.x, message.y, message.theta), message.quality
                truck.view.pose_time = now = self.clock()
                self._event(truck, now)
                self._pass_through(truck, truck.view.pose)

    def on_feedback(self, message: Message, key: str) -> None:
        assert isinstance(message, ActuatorFeedback)
        if (truck := self._known(key, message.vehicle)) is not None:
            with self._lock:
                view = truck.view
                view.v, view.delta, view.feedback_time = message.v, message.delta, self.clock()
                view.estop_holds = tuple(message.estop_holds)
                view.estop_button = message.status.estop
                view.plc_faults = tuple(message.faults)
                view.battery = message.battery
                view.field_violated = message.status.field_violated
                self._event(truck, view.feedback_time)

    def on_traffic(self, message: Message, key: str) -> None:
        """What traffic control says of each truck: its state tells the master why it waits."""
        assert isinstance(message, TrafficView)
        with self._lock:
            for row in message.trucks:
                truck = self.trucks.get(row.vehicle)
                if truck is not None:
                    truck.view.traffic = row.state if row.waiting_for or row.state.startswith("waiting") else ""

    # -- periodic work -------------------------------------------------------------------------------------
    def tick(self) -> None:
        now = self.clock()
        with self._lock:
            trucks = list(self.trucks.values())
        for truck in trucks:
            with self._lock:
                self._finish_waiting(truck, now)
                self._drive(truck)
                if not self._event(truck, now) and now >= truck.next_state:
                    due = _next(truck.next_state, STATE_PERIOD, now)
                    self.publish_state(truck)
                    truck.next_state = due
                if now >= truck.next_visualization:
                    truck.next_visualization = _next(truck.next_visualization, VISUALIZATION_PERIOD, now)
                    header = truck.header("visualization", self.settings.manufacturer)
                    vis = build_visualization(truck.view, truck.profile, self.settings.map_id, now, header)
                    self._send(truck, "visualization", vis.to_json())

    def _event(self, truck: Truck, now: float) -> bool:
        """Publish the state at once when what the master sees of the truck changed (driving, e-stop, position
        known, services alive, plc faults); True if it did. Called on every bus message that can change it, and
        on each tick for the changes time makes (a pose gone stale)."""
        view = truck.view
        signature = (view.driving(now), view.estop(now), view.position_known(now), tuple(sorted(view.alive)),
                     view.plc_faults)  # fmt: skip
        if signature == truck.signature:
            return False
        truck.signature = signature
        self.publish_state(truck)
        return True


def _next(due: float, period: float, now: float) -> float:
    """The next time on a ``period`` cadence after ``due`` (not ``period`` after the tick that was late for it),
    or ``period`` from now when the cadence has fallen behind."""
    following = due + period
    return following if following > now else now + period
