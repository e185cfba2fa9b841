"""The dispatcher's traffic half: goals to nodes and stations routed on the site's layout, the fleet's poses and
stops fed to traffic control every tick, grants published to the trucks (on every change and once a second),
the fleet's traffic view, events and layout published, idle trucks in another's way sent to park. Without a
layout (free space): a goal whose footprint meets another truck's goal or standing footprint is refused.
Mixed into ``DispatcherService``."""

from __future__ import annotations

import logging
from functools import partial
from typing import Any

from shapely.geometry import Polygon

from schemas import DispatchReply, Goal, Message, PlaceGoal, decode, now_ns
from schemas.common import FLEET_WIDE
from schemas.keys import GRANT, SITE, TRAFFIC, TRAFFIC_EVENT
from schemas.vehicle import PAPER_TRUCK
from services.common.site.geometry import footprint, outline
from services.dispatcher.missions import reply
from services.dispatcher.parts import DispatcherParts
from services.dispatcher.site_desk import SiteDesk
from services.dispatcher.traffic.scheduler import POSE_FRESH

log = logging.getLogger(__name__)
GRANT_REPEAT = 1.0
"""s between repeats of every grant (a truck that missed one, or came back, has it again within this)."""
VIEW_PERIOD = 1.0
LAYOUT_PERIOD = 30.0
ROUTE_TIMEOUT = 3600.0
"""s a route goal may take on its truck (waiting for others included; the dispatcher sees every wait)."""


class TrafficDispatch(DispatcherParts):
    desk: SiteDesk | None

    def _traffic_init(self) -> None:
        self._grants_at = -1e9
        self._view_at = -1e9
        self._layout_at = -1e9

    # -- requests ------------------------------------------------------------------------------------------------
    def handle_place(self, payload: bytes, waited: float = 0.0) -> bytes:
        request = self._decode(PlaceGoal, payload, waited, "place goal")
        if isinstance(request, bytes):
            return request
        assert isinstance(request, PlaceGoal)
        desk = self.desk
        if desk is None:
            return self._refuse("no_layout", "the dispatcher runs without a site layout: start it with --site")
        with self._lock:
            try:
                node = desk.node_of(request)
            except KeyError as error:
                return self._refuse("unknown_place", str(error.args[0]))
            vehicle = self._place_vehicle(request.vehicle, node)
            if isinstance(vehicle, bytes):
                return vehicle
        goal = Goal(
            stamp=request.stamp,
            goal_id=request.goal_id,
            vehicle=vehicle,
            x=0.0,
            y=0.0,
            theta=0.0,
            tolerance_position=request.tolerance_position,
            tolerance_heading=request.tolerance_heading,
            controller=request.controller,
            max_speed=request.max_speed,
            timeout=ROUTE_TIMEOUT,
            max_age=request.max_age,
            node=node,
        )
        return self._send_route(goal, request.heading)

    def _route_step(self, goal: Goal, node: str | None, station: str | None) -> bytes:
        """A mission's step to a node or a station of the layout."""
        desk = self.desk
        if desk is None:
            return self._refuse("no_layout", "a mission step to a node or a station needs a site layout (--site)")
        try:
            place = PlaceGoal(stamp=goal.stamp, goal_id=goal.goal_id, vehicle=goal.vehicle, node=node, station=station)
            target = desk.node_of(place)
        except (KeyError, ValueError) as error:
            return self._refuse("unknown_place", str(error.args[0]))
        return self._send_route(goal.model_copy(update={"node": target, "timeout": ROUTE_TIMEOUT}), None)

    def _place_vehicle(self, target: str, node: str) -> str | bytes:
        desk = self.desk
        assert desk is not None
        if target != "any":
            return self._choose(target, 0.0, 0.0)
        held = self.estops.held()
        free = [v for v, i in self.fleet.vehicles.items() if i.idle and v not in held and not i.estop_holds]
        vehicle = desk.choose(node, free)
        if vehicle is None:
            return self._refuse("no_idle_truck", f"no free truck can reach {node} (free: {', '.join(free) or 'none'})")
        return vehicle

    def _send_route(self, goal: Goal, heading: float | None) -> bytes:
        """Admit the goal to traffic control, then send it to the truck (dropped again if the truck refuses)."""
        desk = self.desk
        assert desk is not None and goal.node is not None
        with self._lock:
            answer = desk.request(goal.vehicle, goal.node, heading, goal.goal_id, self.clock())
            if not answer.accepted:
                return self._refuse("route_refused", answer.reason, vehicle=goal.vehicle, goal_id=goal.goal_id)
            n = desk.map.nodes[goal.node]
            goal = goal.model_copy(update={"x": n.x, "y": n.y, "theta": desk.arrival_heading(goal.node, heading)})
        sent = self._forward(goal)
        answered = decode(DispatchReply, sent)
        with self._lock:
            if not answered.accepted:
                desk.cancel(goal.vehicle)
                return sent
            self._grants_at = -1e9  # its first grant at once
        return reply(True, f"to {goal.node}: {answer.reason}", vehicle=goal.vehicle, goal_id=goal.goal_id)

    def route_pose_goal(self, goal: Goal) -> bytes | None:
        """With a layout, a pose goal is to the node it is on (``None`` without one: free space)."""
        desk = self.desk
        if desk is None:
            return None
        with self._lock:
            try:
                node = desk.node_near(goal.x, goal.y) if goal.node is None else desk.node_at(goal.node, goal.x, goal.y)
            except KeyError as error:
                return self._refuse("off_layout", str(error.args[0]))
        return self._send_route(goal.model_copy(update={"node": node, "timeout": goal.timeout or ROUTE_TIMEOUT}),
                                goal.theta)  # fmt: skip

    def footprint_refusal(self, goal: Goal, vehicle: str) -> str | None:
        """Free space: the reason a goal's footprint meets another truck's goal or standing footprint."""
        corners = outline(PAPER_TRUCK)
        mine = footprint(corners, goal.x, goal.y, goal.theta)
        for other, info in sorted(self.fleet.vehicles.items()):
            if other == vehicle:
                continue
            places: list[tuple[str, tuple[float, float, float] | None]] = [("goal", info.goal_pose)]
            if info.idle:
                places.append(("standing footprint", info.pose))
            for what, pose in places:
                if pose is not None and mine.intersects(_shape(corners, pose)):
                    x, y, _ = pose
                    return f"the goal's footprint meets {other}'s {what} at ({x:.2f}, {y:.2f})"
        return None

    # -- the tick --------------------------------------------------------------------------------------------------
    def traffic_tick(self) -> None:
        desk = self.desk
        if desk is None:
            return
        now = self.clock()
        stamp = now_ns()
        held = self.estops.held()
        publish: list[tuple[Any, Message, str]] = []
        evictions: list[Goal] = []
        with self._lock:
            for vehicle, info in self.fleet.vehicles.items():
                if info.pose is not None and now - info.pose_time <= POSE_FRESH:
                    desk.observe(vehicle, info.pose, now)
                if vehicle not in desk.traffic.trucks:
                    continue
                stale = now - info.pose_time > POSE_FRESH
                stopped = vehicle in held or bool(info.estop_holds)
                faulted = f"faulted ({', '.join(info.plc_faults)})" if info.plc_faults else None
                desk.freeze(vehicle, "offline" if not info.online or stale else "e-stopped" if stopped else faulted)
            result = desk.traffic.tick(now)
            repeat = now - self._grants_at >= GRANT_REPEAT
            if repeat:
                self._grants_at = now
            names = desk.goals if repeat else [v for v in result.changed if v in desk.goals]
            for vehicle in names:
                grant = desk.grant(vehicle, stamp)
                if grant is not None:
                    publish.append((GRANT, grant, vehicle))
            for event in desk.events(result.events, stamp):
                publish.append((TRAFFIC_EVENT, event, FLEET_WIDE))
                log.warning("traffic: %s: %s", event.vehicle, event.text)
            if now - self._view_at >= VIEW_PERIOD or result.changed:
                self._view_at = now
                publish.append((TRAFFIC, desk.view(stamp), FLEET_WIDE))
            if now - self._layout_at >= LAYOUT_PERIOD:
                self._layout_at = now
                publish.append((SITE, desk.layout_message(stamp), FLEET_WIDE))
            for vehicle, destination in result.evictions:
                idle = self.fleet.vehicles.get(vehicle)
                if idle is None or not idle.idle or vehicle in held:
                    continue
                evictions.append(
                    Goal(
                        stamp=stamp,
                        goal_id=f"park-{vehicle}-{stamp}",
                        vehicle=vehicle,
                        x=0.0,
                        y=0.0,
                        theta=0.0,
                        timeout=ROUTE_TIMEOUT,
                        max_age=5.0,
                        node=destination.node,
                    )
                )
        for spec, message, vehicle in publish:
            self.runtime.publish(spec, message, vehicle=vehicle)
        for goal in evictions:
            log.info("traffic: %s moved off to %s (another truck needs where it stands)", goal.vehicle, goal.node)
            self.later(partial(self._send_route, goal, None))

    def traffic_ended(self, vehicle: str, goal_id: str) -> None:
        if self.desk is not None:
            self.desk.ended(vehicle, goal_id)

    def traffic_status(self, vehicle: str) -> str:
        desk = self.desk
        if desk is None or vehicle not in desk.traffic.trucks:
            return ""
        text = desk.traffic.describe(vehicle)
        holds = desk.traffic.holding(vehicle)
        if holds:
            shown = ", ".join(holds[:4]) + (f" and {len(holds) - 4} more" if len(holds) > 4 else "")
            text += f"; holds {shown}"
        return text[:256]


def _shape(corners: Any, pose: tuple[float, float, float]) -> Polygon:
    return footprint(corners, *pose)
