"""What the gateway tells a master control about one truck: its state, visualization and factsheet, built from
what the bus said (pure logic; the gateway keeps ``TruckView`` up to date and publishes what these return).

Freshness is judged by the gateway's own clock when a message arrives, never by the message's stamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from schemas.vda5050 import (
    MAX_ACTIONS,
    MAX_NODES,
    AgvPosition,
    BatteryState,
    Factsheet,
    Information,
    SafetyState,
    State,
    VdaError,
    Velocity,
    Visualization,
    error,
)
from schemas.vehicle import VehicleProfile
from services.vda5050.orders import OrderBook

EStopState = Literal["AUTOACK", "MANUAL", "REMOTE", "NONE"]
POSE_FRESH = 1.0
"""s: a pose older than this (by the gateway's clock) leaves ``positionInitialized`` false."""
FEEDBACK_FRESH = 1.0
MOVING = 0.01
"""m/s: a measured wheel speed above this is ``driving``."""
SERVICES = ("localisation", "controller", "plc")
INSTANT_ACTIONS = ("cancelOrder", "startPause", "stopPause", "stateRequest", "factsheetRequest")
NO_BATTERY = BatteryState(batteryCharge=100.0, charging=False)
BATTERY_NOT_MEASURED = Information(
    infoType="batteryNotMeasured", infoDescription="this truck reports no battery: batteryCharge is not a measurement"
)


@dataclass
class TruckView:
    """The latest of what the bus said about one truck, each with the gateway's monotonic time of arrival."""

    pose: tuple[float, float, float] | None = None
    quality: int = 0
    pose_time: float = -math.inf
    v: float = 0.0
    delta: float = 0.0
    feedback_time: float = -math.inf
    estop_holds: tuple[str, ...] = ()
    estop_button: bool = False
    plc_faults: tuple[str, ...] = ()
    battery: float | None = None
    """State of charge (%) from the plc's feedback, where its PLC reports one."""
    alive: set[str] = field(default_factory=set)
    field_violated: bool = False
    """The safety scanner's protective field (the plc's status)."""
    traffic: str = ""
    """Why traffic control holds the truck (``waiting for forklift-2 at N7``), from the dispatcher's view."""

    def position_known(self, now: float) -> bool:
        return self.pose is not None and now - self.pose_time <= POSE_FRESH

    def driving(self, now: float) -> bool:
        return now - self.feedback_time <= FEEDBACK_FRESH and abs(self.v) > MOVING

    def estop(self, now: float) -> EStopState:
        """``safetyState.eStop``: REMOTE for a hold set over the bus, MANUAL for the truck's own button."""
        if self.estop_holds:
            return "REMOTE"
        if self.estop_button:
            return "MANUAL"
        return "NONE"


def position(view: TruckView, map_id: str, now: float) -> AgvPosition | None:
    if view.pose is None:
        return None
    x, y, theta = view.pose
    return AgvPosition.model_construct(
        x=x,
        y=y,
        theta=theta,
        mapId=map_id,
        positionInitialized=view.position_known(now),
        localizationScore=max(0.0, min(1.0, view.quality / 100.0)),
    )


def velocity(view: TruckView, profile: VehicleProfile, now: float) -> Velocity | None:
    """The truck's velocity in its own frame from the drive wheel's speed and angle (the paper's kinematics)."""
    if now - view.feedback_time > FEEDBACK_FRESH:
        return None
    v, delta = view.v, view.delta
    omega = -(v / profile.geometry.wheelbase) * math.sin(delta)
    return Velocity.model_construct(vx=v * math.cos(delta), vy=0.0, omega=omega)


def live_errors(view: TruckView, now: float) -> list[VdaError]:
    """Errors that last as long as their cause: services gone, the e-stop, plc faults, a lost position."""
    out = []
    missing = [s for s in SERVICES if s not in view.alive]
    if missing:
        out.append(error("vehicleOffline", f"not alive on the bus: {', '.join(missing)}", "FATAL"))
    stop = view.estop(now)
    if stop != "NONE":
        holds = ", ".join(view.estop_holds) or "the truck's button"
        out.append(error("eStop", f"e-stop engaged by {holds}"))
    if view.plc_faults:
        out.append(error("plcFault", "plc reports: " + ", ".join(view.plc_faults), "FATAL"))
    if view.pose is not None and not view.position_known(now):
        out.append(error("positionLost", f"no pose for {now - view.pose_time:.1f} s"))
    return out


def information(view: TruckView) -> list[Information]:
    out = [BATTERY_NOT_MEASURED] if view.battery is None else []
    if view.traffic:
        out.append(Information.model_construct(infoType="trafficWait", infoReferences=[],
                                               infoDescription=view.traffic[:256], infoLevel="INFO"))  # fmt: skip
    return out


def build_state(
    book: OrderBook,
    view: TruckView,
    profile: VehicleProfile,
    map_id: str,
    now: float,
    header: dict[str, object],
    order_errors: list[VdaError],
) -> State:
    """The truck's state. Built without validating it again (on every event, and 1 Hz per truck: validating the
    whole state cost the event path more than the MQTT hop did): every part is made here or validated where it
    was made, and the tests check the result against the standard's schema."""
    values: dict[str, Any] = {
        **header,
        "orderId": book.order_id,
        "orderUpdateId": book.order_update_id,
        "zoneSetId": book.zone_set_id,
        "lastNodeId": book.last_node_id,
        "lastNodeSequenceId": book.last_node_sequence_id,
        "nodeStates": book.node_states(),
        "edgeStates": book.edge_states(),
        "agvPosition": position(view, map_id, now),
        "velocity": velocity(view, profile, now),
        "driving": view.driving(now),
        "paused": book.paused,
        "newBaseRequest": False,
        "actionStates": list(book.action_states.values()),
        "batteryState": NO_BATTERY
        if view.battery is None
        else BatteryState.model_construct(batteryCharge=view.battery, charging=False),
        "operatingMode": "AUTOMATIC",
        "errors": [*order_errors, *live_errors(view, now)],
        "information": information(view),
        "safetyState": SafetyState.model_construct(eStop=view.estop(now), fieldViolation=view.field_violated),
    }
    return State.model_construct(**values)


def build_visualization(
    view: TruckView, profile: VehicleProfile, map_id: str, now: float, header: dict[str, object]
) -> Visualization:
    values: dict[str, Any] = {**header, "agvPosition": position(view, map_id, now)}
    return Visualization.model_construct(**values, velocity=velocity(view, profile, now))


def build_factsheet(profile: VehicleProfile, header: dict[str, object]) -> Factsheet:
    """The vehicle's factsheet from its profile: kinematics, limits, size, what it can do."""
    g, drive = profile.geometry, profile.drive
    length = g.rear_overhang + g.wheelbase + g.front_overhang + g.fork_length
    rear, front = -(g.wheelbase + g.rear_overhang), g.front_overhang + g.fork_length
    half = g.width / 2
    return Factsheet.model_validate(
        {
            **header,
            "typeSpecification": {
                "seriesName": profile.name,
                "seriesDescription": profile.description[:200],
                "agvKinematic": "THREEWHEEL",
                "agvClass": "FORKLIFT",
                "maxLoadMass": 0.0,
                "localizationTypes": ["REFLECTOR"],
                "navigationTypes": ["AUTONOMOUS"],
            },
            "physicalParameters": {
                "speedMin": drive.deadband,
                "speedMax": drive.v_max,
                "accelerationMax": drive.accel,
                "decelerationMax": drive.braking,
                "heightMax": 0.0,
                "width": g.width,
                "length": length,
            },
            "protocolLimits": {
                "maxStringLens": {"idLen": 256, "msgLen": 4_000_000},
                "maxArrayLens": {
                    "order.nodes": MAX_NODES,
                    "order.edges": MAX_NODES,
                    "instantActions": MAX_ACTIONS,
                    "node.actions": 0,
                    "edge.actions": 0,
                },
                "timing": {
                    "minOrderInterval": 0.1,
                    "minStateInterval": 0.05,
                    "defaultStateInterval": 1.0,
                    "visualizationInterval": 0.1,
                },
            },
            "protocolFeatures": {
                "optionalParameters": [
                    {"parameter": name, "support": "SUPPORTED"}
                    for name in (
                        "order.nodes.nodePosition.theta",
                        "order.nodes.nodePosition.allowedDeviationXY",
                        "order.nodes.nodePosition.allowedDeviationTheta",
                        "order.edges.maxSpeed",
                    )
                ],
                "agvActions": [
                    {"actionType": name, "actionScopes": ["INSTANT"], "actionParameters": []}
                    for name in INSTANT_ACTIONS
                ],
            },
            "agvGeometry": {
                "wheelDefinitions": [
                    {
                        "type": "DRIVE",
                        "isActiveDriven": True,
                        "isActiveSteered": True,
                        "position": {"x": -g.wheelbase, "y": 0.0, "theta": 0.0},
                        "diameter": g.wheel_length,
                        "width": g.wheel_width,
                    }
                ],
                "envelopes2d": [
                    {
                        "set": "body",
                        "polygonPoints": [
                            {"x": rear, "y": -half},
                            {"x": front, "y": -half},
                            {"x": front, "y": half},
                            {"x": rear, "y": half},
                        ],
                        "description": "the body and forks seen from above, truck frame (origin: front axle)",
                    }
                ],
            },
            "loadSpecification": {"loadPositions": [], "loadSets": []},
        }
    )
