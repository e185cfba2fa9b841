"""What the gateway keeps: its settings, and per truck its MQTT link, order book, view of the bus and the goal it
is driving."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from schemas.vda5050 import PROTOCOL_VERSION, Action, VdaError, iso_now
from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.vda5050.mqtt_link import BrokerSettings, MqttLink
from services.vda5050.orders import OrderBook, Site, Target
from services.vda5050.report import TruckView

MAX_ORDER_ERRORS = 20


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
