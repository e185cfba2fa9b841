"""Admission: a truck's request for a destination routed and admitted when the fleet stays safe with it, else
kept waiting with the reason; trucks that wait only for each other admitted together."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import networkx as nx

from services.common.site.layout import MapEdge
from services.common.site.routes import NoRoute, Route, RouteStep
from services.dispatcher.traffic.fleet import Destination, TruckTraffic
from services.dispatcher.traffic.plan import Plan, make_plan
from services.dispatcher.traffic.state import (
    JOINT_DETOUR,
    JOINT_RETRY,
    NODE_RADIUS,
    RETRY,
    Answer,
    TrafficState,
    mover,
)


class Admission(TrafficState):
    def request(self, truck: str, destination: Destination, now: float) -> Answer:
        """Route ``truck`` to ``destination``: admitted at once when it can be, else waiting (``pending``) with the
        reason. Refused outright when the destination is not on the layout or is another truck's."""
        t = self.trucks[truck]
        site_map = self.maps[t.vehicle_type]
        if destination.node not in site_map.nodes:
            return Answer(False, f"node {destination.node!r} is not on the layout")
        owner = self.reserved_by(destination.node, t.vehicle_type, exclude=truck)
        if owner is not None and owner.startswith("reserved"):
            return Answer(False, f"{destination.node} is {owner}")
        # Occupied by a truck standing there: admitted to wait for it to leave (it is sent off if idle).
        if t.plan is None and self.locate(truck) is None:
            return Answer(False, f"{truck} is not on the layout (more than {NODE_RADIUS} m from any node)")
        t.pending, t.pending_since, t.wait = destination, now, None
        answer = self._admit(t, now)
        return answer if answer.accepted or answer.pending else self._drop_pending(t, answer)

    def _drop_pending(self, t: TruckTraffic, answer: Answer) -> Answer:
        t.pending = None
        return answer

    def _route_for(self, t: TruckTraffic, destination: Destination, avoid: int = 0) -> tuple[Route, Plan | None]:
        """A route from where the truck will stand (its grant's end, or where it is), and the plan it extends."""
        router = self.routers[t.vehicle_type]
        edges_avoided = self._avoiding(t.vehicle_type, avoid) if avoid else None
        if t.plan is not None:
            base = t.plan
            # From the end of the edge the grant ends on (the legs granted are kept as they are).
            kept = base.legs[t.granted - 1].step if t.granted else 0
            frm = base.route.steps[kept - 1].edge if kept else None
            node = frm.end if frm is not None else base.route.start
            heading = frm.heading if frm is not None else base.route.start_heading
            tail = router.route(node, heading, destination.node, destination.heading, edges_avoided)
            steps = base.route.steps[:kept] + tail.steps
            route = Route(base.route.vehicle_type, base.route.start, base.route.start_heading, steps,
                          tail.final_turn, tail.time)  # fmt: skip
            return route, base
        located = self.locate(t.truck)
        assert located is not None
        return router.route(located[0], located[1], destination.node, destination.heading, edges_avoided), None

    def _avoiding(self, vehicle_type: str, mask: int) -> Callable[[MapEdge], bool]:
        table = self.table

        def avoid(edge: MapEdge) -> bool:
            return any(table.conflicts[part] & mask for part in table.edge(vehicle_type, edge.id))

        return avoid

    def _admit(self, t: TruckTraffic, now: float, avoid: int = 0) -> Answer:
        destination = t.pending
        assert destination is not None
        try:
            route, base = self._route_for(t, destination, avoid)
        except NoRoute as error:
            return Answer(False, str(error))
        self._revisions += 1
        plan = make_plan(
            self.table,
            self.maps[t.vehicle_type],
            t.truck,
            destination.goal or t.truck,
            f"{destination.goal or t.truck}.{self._revisions}",
            route,
        )
        granted, released = (t.granted, t.released) if base is not None else (0, 0)
        mine = plan.held(released, granted)
        if mine & self._others_holds(t.truck):
            near = tuple(o.truck for o in self.trucks.values() if o.truck != t.truck and mine & o.holds(self.table))
            return self._pending(
                t, f"too close to {', '.join(near)} to start", now, near, plan.span(0, min(1, plan.last))
            )
        before = self._verdict()
        candidate = mover(t.truck, plan, released, granted)
        after = self._verdict({t.truck: (candidate, self.table.conflict_mask(mine))}, exclude_fixed=t.truck)
        if t.truck in after.blocked:
            if not avoid:
                fixed = self._fixed(exclude=t.truck)
                retry = self._admit(t, now, avoid=fixed) if fixed else None
                if retry is not None and retry.accepted:
                    self.ledger.count("routed_around")
                    return retry
            obstacles = self._obstacles(candidate.remaining, t.truck)
            need = plan.span(0, min(1, plan.last))
            return self._pending(t, self._blocked_reason(obstacles), now, obstacles, need)
        if not self._acceptable(after, before, t.truck):
            in_way = tuple(m for m in after.stuck if m != t.truck)
            text = f"waiting for {', '.join(in_way)} to pass first" if in_way else "waiting for the way to clear"
            return self._pending(t, text, now, in_way, plan.span(0, min(1, plan.last)))
        t.plan, t.granted, t.released, t.pending, t.wait = plan, granted, released, None, None
        t.holds_cache = None
        self.witness = after.witness
        return Answer(True, f"route of {len(plan.route.steps)} edges, {plan.route.time:.0f} s")

    def _pending(self, t: TruckTraffic, reason: str, now: float, trucks: tuple[str, ...], need: int) -> Answer:
        self._set_wait(t, reason, trucks, t.pending.node if t.pending else "", now, need)
        return Answer(True, reason, pending=True)

    def _admit_jointly(self, now: float) -> list[str]:
        """Waiting trucks that wait only for each other (four round a loop each wanting the next one's node, two
        swapping ends of a one-lane corridor): no one can set off while the others stand, but together they can.
        Admitted at once if the safety play finds an order in which all of them finish: on their quickest routes,
        else with each in turn kept off the others' way where the layout has another (a passing place)."""
        waiting = {
            t.truck: t
            for t in self.trucks.values()
            if t.pending is not None and t.plan is None and t.frozen is None and t.wait is not None
        }
        group = sorted(
            (
                t
                for t in waiting.values()
                if t.wait is not None and t.wait.trucks and set(t.wait.trucks) <= set(waiting)
            ),
            key=lambda t: t.truck,
        )
        if len(group) < 2 or now < self._joint_at:
            return []
        self._joint_at = now + RETRY
        # The cycles of waits first (each is what no one of its trucks can start alone), then the whole group.
        graph = nx.DiGraph((t.truck, o) for t in group for o in t.wait.trucks if o in waiting)  # type: ignore[union-attr]
        cycles = sorted((sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1), key=len)
        by_name = {t.truck: t for t in group}
        candidates = [[by_name[n] for n in c if n in by_name] for c in cycles]
        if not candidates or len(candidates[-1]) < len(group):
            candidates.append(group)
        self._joint_failed = {k: at for k, at in self._joint_failed.items() if now - at < JOINT_RETRY}
        for candidate in candidates:
            key = frozenset((t.truck, (self.locate(t.truck) or ("",))[0], t.pending.node if t.pending else "")
                            for t in candidate)  # fmt: skip
            if len(candidate) < 2 or key in self._joint_failed:
                continue
            admitted = self._try_jointly(candidate, staging=candidate is not group)
            if admitted:
                return admitted
            self._joint_failed[key] = now
        return []

    def _try_jointly(self, group: list[TruckTraffic], staging: bool) -> list[str]:
        """The group admitted on the first of: their quickest routes; each in turn kept off the others' way; each
        in turn moved off first to a free parking place and waiting there until its destination is free (trucks
        swapping stations: neither can set off while the other stands where it is going)."""
        for plans in self._joint_candidates(group, staging):
            override = {
                name: (mover(name, plan, 0, 0), self.table.conflict_mask(plan.held(0, 0)))
                for name, plan in plans.items()
            }
            before = self._verdict()
            after = self._verdict(override, exclude_fixed=frozenset(plans))
            if set(plans) & (after.stuck | after.blocked) or not (after.stuck <= before.stuck):
                continue
            for name, plan in plans.items():
                t = self.trucks[name]
                t.plan, t.granted, t.released, t.pending, t.wait, t.holds_cache = plan, 0, 0, None, None, None
            self.witness = after.witness
            self.ledger.count("admitted_jointly", len(plans))
            if any(plan.hold for plan in plans.values()):
                self.ledger.count("staged")
            return sorted(plans)
        return []

    def _joint_candidates(self, group: list[TruckTraffic], staging: bool) -> Iterator[dict[str, Plan]]:
        plans = self._joint_plans(group)
        if plans is None:
            return
        yield plans
        for yielding in group:
            others = 0
            for name, plan in plans.items():
                if name != yielding.truck:
                    others |= plan.span(1, plan.last)
            kept_off = self._joint_plan(yielding, self._penalty(yielding.vehicle_type, others))
            if kept_off is not None:
                yield {**plans, yielding.truck: kept_off}
        for staged_truck in group if staging else ():
            staged = self._staged_plan(staged_truck)
            if staged is not None:
                yield {**plans, staged_truck.truck: staged}

    def _staged_plan(self, t: TruckTraffic) -> Plan | None:
        """A route to the truck's destination by way of the nearest free parking place, where it waits
        (``Plan.hold``) while its destination is occupied."""
        located, place = self.locate(t.truck), self.free_parking(t.truck)
        if located is None or place is None or t.pending is None:
            return None
        router = self.routers[t.vehicle_type]
        try:
            first = router.route(located[0], located[1], place)
            second = router.route(place, first.final_heading, t.pending.node, t.pending.heading)
        except NoRoute:
            return None
        if not first.steps or not second.steps:
            return None
        on = second.steps[0]
        turn = math.remainder(first.final_turn + on.turn, math.tau)
        steps = (*first.steps, RouteStep(on.edge, turn, True), *second.steps[1:])
        route = Route(t.vehicle_type, first.start, first.start_heading, steps, second.final_turn,
                      first.time + second.time)  # fmt: skip
        self._revisions += 1
        goal = t.pending.goal or t.truck
        plan = make_plan(self.table, self.maps[t.vehicle_type], t.truck, goal, f"{goal}.{self._revisions}", route)
        hold = max(k for k, leg in enumerate(plan.legs, start=1) if leg.step == len(first.steps))
        return dataclasses.replace(plan, hold=hold)

    def _joint_plans(self, group: list[TruckTraffic]) -> dict[str, Plan] | None:
        plans: dict[str, Plan] = {}
        for t in group:
            plan = self._joint_plan(t)
            if plan is None:
                return None
            plans[t.truck] = plan
        return plans

    def _joint_plan(self, t: TruckTraffic, penalty: Callable[[MapEdge], float] | None = None) -> Plan | None:
        """The waiting truck's quickest route from where it stands (``penalty``: s added to an edge's time)."""
        assert t.pending is not None
        located = self.locate(t.truck)
        if located is None:
            return None
        try:
            route = self.routers[t.vehicle_type].route(
                located[0], located[1], t.pending.node, t.pending.heading, penalty=penalty
            )
        except NoRoute:
            return None
        self._revisions += 1
        goal = t.pending.goal or t.truck
        return make_plan(self.table, self.maps[t.vehicle_type], t.truck, goal, f"{goal}.{self._revisions}", route)

    def _penalty(self, vehicle_type: str, mask: int) -> Callable[[MapEdge], float]:
        table = self.table

        def penalty(edge: MapEdge) -> float:
            return (
                JOINT_DETOUR if any(table.conflicts[part] & mask for part in table.edge(vehicle_type, edge.id)) else 0.0
            )

        return penalty
