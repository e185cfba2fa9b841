"""The one table from key expression to message model (``docs/design.md`` §2).

Keys are ``<root>/<vehicle>/<suffix>``; the root is ``fleet`` unless configured, the vehicle is a vehicle id or
``_`` for fleet-wide services. Services, the recorder, replay and tests all look models up here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from schemas.common import FLEET_WIDE, VEHICLE_ID_PATTERN, Message
from schemas.fleet import ControllerParams, DispatchRequest, FleetStatus, GoalCancel, Mission
from schemas.messages import (
    ActuatorFeedback,
    ControllerState,
    DriveCommand,
    EStop,
    FleetHeartbeat,
    Goal,
    GoalStatus,
    Health,
    Pose2D,
)
from schemas.traffic import Collision, Grant, PlaceGoal, SiteLayout, TrafficEvent, TrafficView
from schemas.vda5050 import Vda5050Frame

DEFAULT_ROOT = "fleet"
KeyKind = Literal["publication", "query", "liveliness"]
Scope = Literal["vehicle", "both", "fleet"]
"""Whose key: one vehicle's, a vehicle's or a fleet-wide service's (``_``), or fleet-wide only."""
_SEGMENT = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_VEHICLE = re.compile(VEHICLE_ID_PATTERN)


@dataclass(frozen=True)
class KeySpec:
    """One row of the table: a key template under ``<root>/<vehicle>/`` and the model it carries.

    ``{service}`` in a suffix stands for one key segment (a service name).
    """

    name: str
    suffix: str
    model: type[Message] | None
    kind: KeyKind
    scope: Scope = "vehicle"

    def key(self, vehicle: str, service: str | None = None, root: str = DEFAULT_ROOT) -> str:
        """The concrete key for one vehicle (and service, for ``{service}`` templates)."""
        check_vehicle(vehicle, allow_fleet=True)
        suffix = self.suffix
        if "{service}" in suffix:
            if service is None or not _SEGMENT.match(service):
                raise ValueError(f"key {self.name!r} needs a service name, got {service!r}")
            suffix = suffix.replace("{service}", service)
        return f"{root}/{vehicle}/{suffix}"

    def pattern(self, vehicle: str = "*", root: str = DEFAULT_ROOT) -> str:
        """A Zenoh key expression matching this key for one vehicle or, with ``*``, all of them."""
        return f"{root}/{vehicle}/{self.suffix.replace('{service}', '*')}"


POSE = KeySpec("pose", "pose", Pose2D, "publication")
CMD = KeySpec("cmd", "cmd", DriveCommand, "publication")
STATE = KeySpec("state", "state", ControllerState, "publication")
GOAL = KeySpec("goal", "goal", Goal, "query")
GOAL_STATUS = KeySpec("goal_status", "goal/status", GoalStatus, "publication")
FEEDBACK = KeySpec("feedback", "feedback", ActuatorFeedback, "publication")
ESTOP = KeySpec("estop", "estop", EStop, "publication")
TRUTH = KeySpec("truth", "truth", Pose2D, "publication")
HEALTH = KeySpec("health", "health/{service}", Health, "publication", scope="both")
ALIVE = KeySpec("alive", "alive/{service}", None, "liveliness", scope="both")
GOAL_CANCEL = KeySpec("goal_cancel", "goal/cancel", GoalCancel, "query")
PARAMS = KeySpec("params", "params", ControllerParams, "publication")
# Fleet-wide queryables of the dispatcher, under <root>/_/dispatcher/ (requests in, DispatchReply out).
DISPATCH_GOAL = KeySpec("dispatch_goal", "dispatcher/goal", Goal, "query", scope="fleet")
DISPATCH_MISSION = KeySpec("dispatch_mission", "dispatcher/mission", Mission, "query", scope="fleet")
DISPATCH_REQUEST = KeySpec("dispatch_request", "dispatcher/request", DispatchRequest, "query", scope="fleet")
DISPATCH_STATUS = KeySpec("dispatch_status", "dispatcher/status", FleetStatus, "query", scope="fleet")
HEARTBEAT = KeySpec("heartbeat", "heartbeat", FleetHeartbeat, "publication", scope="fleet")
GRANT = KeySpec("grant", "grant", Grant, "publication")
"""The dispatcher's grant to one truck: its route and how far it may drive it."""
COLLISION = KeySpec("collision", "collision", Collision, "publication")
"""The simulator's bumper and protective field of one truck."""
DISPATCH_PLACE = KeySpec("dispatch_place", "dispatcher/place", PlaceGoal, "query", scope="fleet")
TRAFFIC = KeySpec("traffic", "traffic", TrafficView, "publication", scope="fleet")
TRAFFIC_EVENT = KeySpec("traffic_event", "traffic/event", TrafficEvent, "publication", scope="fleet")
SITE = KeySpec("site", "site", SiteLayout, "publication", scope="fleet")
VDA5050 = KeySpec("vda5050", "vda5050/{service}", Vda5050Frame, "publication")
"""The gateway's MQTT traffic of one truck, one key per VDA 5050 topic (``vda5050/order``, ``vda5050/state``…)."""

KEY_TABLE: tuple[KeySpec, ...] = (
    POSE, CMD, STATE, GOAL, GOAL_STATUS, FEEDBACK, ESTOP, TRUTH, HEALTH, ALIVE, GOAL_CANCEL, PARAMS,
    DISPATCH_GOAL, DISPATCH_MISSION, DISPATCH_REQUEST, DISPATCH_STATUS, HEARTBEAT, VDA5050,
    GRANT, COLLISION, DISPATCH_PLACE, TRAFFIC, TRAFFIC_EVENT, SITE,
)  # fmt: skip


@dataclass(frozen=True)
class KeyMatch:
    """A concrete key resolved against the table."""

    spec: KeySpec
    vehicle: str
    service: str | None = None


def check_vehicle(vehicle: str, allow_fleet: bool = False) -> str:
    """Return ``vehicle`` if it is a valid id (or ``_`` when allowed), else raise ``ValueError``."""
    if allow_fleet and vehicle == FLEET_WIDE:
        return vehicle
    if not _VEHICLE.match(vehicle):
        raise ValueError(f"invalid vehicle id {vehicle!r}: expected {VEHICLE_ID_PATTERN}")
    return vehicle


def match_key(key: str, root: str = DEFAULT_ROOT) -> KeyMatch | None:
    """Resolve a concrete key to its table row, vehicle and service; ``None`` if no row matches."""
    prefix = root + "/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    if len(parts) < 2:
        return None
    vehicle, rest = parts[0], parts[1:]
    is_fleet = vehicle == FLEET_WIDE
    if not is_fleet and not _VEHICLE.match(vehicle):
        return None
    for spec in KEY_TABLE:
        if spec.scope != "both" and is_fleet != (spec.scope == "fleet"):
            continue
        template = spec.suffix.split("/")
        if len(template) != len(rest):
            continue
        service = None
        for want, got in zip(template, rest, strict=True):
            if want == "{service}":
                if not _SEGMENT.match(got):
                    break
                service = got
            elif want != got:
                break
        else:
            return KeyMatch(spec, vehicle, service)
    return None


def model_for_key(key: str, root: str = DEFAULT_ROOT) -> type[Message] | None:
    """The model carried on a concrete key, or ``None`` for unknown keys and liveliness tokens."""
    found = match_key(key, root)
    return found.spec.model if found else None
