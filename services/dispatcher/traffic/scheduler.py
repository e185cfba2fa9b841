"""Traffic control as a pure function of the fleet's state: what each truck holds and asks for in, grants and the
reasons for every wait out. The dispatcher calls it on every tick with the trucks' poses; the fast simulation
calls the same code on simulated trucks.

Each truck's route is a plan of steps (``plan``); it is granted steps ahead of it as far as ``lookahead`` (beyond
its braking distance) when they are free, and releases the steps behind it once its body lies within what it
still holds. The rules a grant must pass, in order:

1. ``movable``: the truck is not e-stopped, faulted or offline;
2. ``exclusive``: the steps' resources conflict with nothing another truck holds (swept areas, clearance);
3. ``safe``: the fleet stays in a safe state (``safety``): the trucks can still all finish, in some order.

A route is admitted only if its destination is free (not another's destination, not where an idle truck stands)
and the state with it is safe; otherwise it waits, and is tried again. A truck barred by a fixed obstacle (an
e-stopped or offline truck, or an idle one) is routed around it when there is a way; an idle truck in someone's
way is sent to a free parking place (an eviction, which the caller turns into a goal).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from schemas.site import TrafficSettings
from services.common.site.layout import MapEdge, SiteMap
from services.common.site.resources import ResourceTable
from services.common.site.routes import NoRoute, Route, Router
from services.dispatcher.traffic.deadlock import find_cycle
from services.dispatcher.traffic.fleet import Destination, Ledger, TruckTraffic, Wait, covered
from services.dispatcher.traffic.plan import Plan, make_plan
from services.dispatcher.traffic.safety import Move, Mover, Verdict, check

POSE_FRESH = 1.0
"""s: an older pose releases nothing (the truck may have moved since)."""
NODE_RADIUS = 0.5
"""m: a truck this close to a node stands on it (a goal from there starts on the layout)."""
RETRY = 0.5
"""s between tries of a waiting admission or re-route."""
KEEP_CLEAR_AFTER = 2.0
"""s a truck waits before the others keep clear of where it goes next (they do not stop there) ..."""
PRIORITY_AFTER = 10.0
"""... and before they no longer enter it at all, but for the trucks it waits for itself."""
JOINT_DETOUR = 60.0
"""s added for each part of an edge in the others' way when trucks waiting for each other are routed together."""


@dataclass(frozen=True)
class Answer:
    accepted: bool
    reason: str = ""
    pending: bool = False


@dataclass(frozen=True)
class Event:
    kind: str
    """``reroute``, ``evict``, ``deadlock`` (detected and resolved) or ``deadlock_unresolved``."""
    truck: str
    text: str


@dataclass
class TickResult:
    changed: list[str]
    """Trucks whose plan or grant changed (their grant is to be sent)."""
    events: list[Event]
    evictions: list[tuple[str, Destination]]


class Traffic:
    def __init__(
        self,
        table: ResourceTable,
        maps: Mapping[str, SiteMap],
        routers: Mapping[str, Router],
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.table = table
        self.maps = dict(maps)
        self.routers = dict(routers)
        self.settings: TrafficSettings = table.settings
        self.trucks: dict[str, TruckTraffic] = {}
        self.ledger = Ledger()
        self.witness: tuple[Move, ...] = ()
        """The moves that last showed the state safe (checked again first)."""
        self._perf = clock
        self._revisions = 0
        self._joint_at = 0.0
        self._giving: tuple[str, ...] = ()
        """The trucks the one being extended gives way to (set by ``tick``)."""

    # -- the fleet ---------------------------------------------------------------------------------------------------
    def add(self, truck: str, vehicle_type: str, corners: NDArray[np.float64]) -> None:
        if vehicle_type not in self.maps:
            raise ValueError(f"{truck}: vehicle type {vehicle_type!r} has no layout here")
        self.trucks.setdefault(truck, TruckTraffic(truck, vehicle_type, corners))

    def observe(self, truck: str, x: float, y: float, theta: float, now: float) -> None:
        t = self.trucks[truck]
        t.see(x, y, theta, now)
        if t.plan is None:
            t.update_occupancy(self.table)

    def freeze(self, truck: str, reason: str | None) -> None:
        """The truck cannot move (``reason``), or can again (``None``)."""
        self.trucks[truck].frozen = reason

    def locate(self, truck: str) -> tuple[str, float] | None:
        """The node the truck stands on (within ``NODE_RADIUS``) and its heading; ``None`` off the layout."""
        t = self.trucks[truck]
        if t.pose is None:
            return None
        x, y, theta = t.pose
        near = self.maps[t.vehicle_type].nearest_nodes(x, y, 1)
        if not near or near[0][0] > NODE_RADIUS:
            return None
        return near[0][1], theta

    # -- requests ----------------------------------------------------------------------------------------------------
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

    def reserved_by(self, node: str, vehicle_type: str, exclude: str = "") -> str | None:
        """Who has ``node`` as destination, or stands on it idle ("reserved by forklift-2")."""
        mask = self.table.conflict_mask(self._standing(vehicle_type, node))
        for other in self.trucks.values():
            if other.truck == exclude:
                continue
            target = other.plan.destination if other.plan is not None else 0
            if other.pending is not None and other.pending.node == node:
                return f"reserved by {other.truck}"
            if target & mask:
                return f"reserved by {other.truck}"
            if other.plan is None and other.occupancy & self._standing(vehicle_type, node):
                return f"occupied by {other.truck}" + (f" ({other.frozen})" if other.frozen else "")
        return None

    def _standing(self, vehicle_type: str, node: str) -> int:
        out = 0
        for i in self.table.node_any(vehicle_type, node):
            out |= 1 << i
        return out

    def cancel(self, truck: str) -> None:
        """The truck's goal ended (reached, canceled or aborted): it drops its plan and holds what its body covers."""
        t = self.trucks[truck]
        t.plan, t.pending, t.wait, t.granted, t.released = None, None, None, 0, 0
        t.occupancy_pose = None
        t.update_occupancy(self.table)

    finished = cancel

    # -- admission ---------------------------------------------------------------------------------------------------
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
        plans = self._joint_plans(group)
        for yielding in (None, *group):
            if plans is None:
                return []
            if yielding is not None:
                others = 0
                for name, plan in plans.items():
                    if name != yielding.truck:
                        others |= plan.span(1, plan.last)
                plans = self._joint_plans(group, yielding.truck, others)
                if plans is None:
                    continue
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
            return sorted(plans)
        return []

    def _joint_plans(self, group: list[TruckTraffic], yielding: str = "", others: int = 0) -> dict[str, Plan] | None:
        plans: dict[str, Plan] = {}
        for t in group:
            assert t.pending is not None
            located = self.locate(t.truck)
            if located is None:
                return None
            penalty = self._penalty(t.vehicle_type, others) if t.truck == yielding else None
            try:
                route = self.routers[t.vehicle_type].route(
                    located[0], located[1], t.pending.node, t.pending.heading, penalty=penalty
                )
            except NoRoute:
                return None
            self._revisions += 1
            goal = t.pending.goal or t.truck
            plans[t.truck] = make_plan(
                self.table, self.maps[t.vehicle_type], t.truck, goal, f"{goal}.{self._revisions}", route
            )
        return plans

    def _penalty(self, vehicle_type: str, mask: int) -> Callable[[MapEdge], float]:
        table = self.table

        def penalty(edge: MapEdge) -> float:
            return (
                JOINT_DETOUR if any(table.conflicts[part] & mask for part in table.edge(vehicle_type, edge.id)) else 0.0
            )

        return penalty

    def _obstacles(self, remaining: int, truck: str) -> tuple[str, ...]:
        """The fixed obstacles (idle, e-stopped, offline trucks) in the way of ``remaining``."""
        return tuple(
            o.truck
            for o in self.trucks.values()
            if o.truck != truck and (o.plan is None or o.frozen) and remaining & o.holds(self.table)
        )

    def _blocked_reason(self, trucks: tuple[str, ...]) -> str:
        if not trucks:
            return "waiting for a truck in the way"
        parts = [f"{o} ({self.trucks[o].frozen or 'standing idle'})" for o in trucks]
        return f"waiting for {', '.join(parts)}"

    # -- the state as the safety check sees it -------------------------------------------------------------------
    def _movers(self) -> list[tuple[Mover, int]]:
        """Every truck with a plan that can move, and what it holds now (as conflicts)."""
        out = []
        for t in self.trucks.values():
            if t.plan is None or t.frozen is not None:
                continue
            out.append((mover(t.truck, t.plan, t.released, t.granted), t.holds(self.table)))
        return out

    def _fixed(self, exclude: str | frozenset[str] = "") -> int:
        skip = {exclude} if isinstance(exclude, str) else exclude
        mask = 0
        for t in self.trucks.values():
            if t.truck not in skip and (t.plan is None or t.frozen is not None):
                mask |= t.holds(self.table)
        return mask

    def _others_holds(self, truck: str) -> int:
        mask = 0
        for t in self.trucks.values():
            if t.truck != truck:
                mask |= t.holds(self.table)
        return mask

    def _verdict(
        self, override: Mapping[str, tuple[Mover, int]] | None = None, exclude_fixed: str | frozenset[str] = ""
    ) -> Verdict:
        pairs = [p for p in self._movers() if not override or p[0].truck not in override]
        pairs += list((override or {}).values())
        holds = {m.truck: held for m, held in pairs}
        return check([m for m, _ in pairs], self._fixed(exclude=exclude_fixed), holds, self.witness)

    @staticmethod
    def _acceptable(after: Verdict, before: Verdict, truck: str) -> bool:
        """No worse than now: nobody newly stuck or barred, and ``truck`` itself can finish."""
        return (
            after.stuck <= before.stuck
            and after.blocked <= before.blocked
            and truck not in after.stuck
            and truck not in after.blocked
        )

    # -- the tick ----------------------------------------------------------------------------------------------------
    def tick(self, now: float) -> TickResult:
        changed: list[str] = []
        events: list[Event] = []
        evictions: list[tuple[str, Destination]] = []
        for t in self.trucks.values():
            if t.plan is not None and self._release(t, now):
                changed.append(t.truck)
        before = self._verdict()
        self.witness = before.witness
        for t in sorted(self.trucks.values(), key=lambda x: x.pending_since):
            if t.pending is not None and now >= t.reroute_at:
                t.reroute_at = now + RETRY
                answer = self._admit(t, now)
                if answer.accepted and not answer.pending:
                    changed.append(t.truck)
                elif not answer.accepted:
                    events.append(Event("refused", t.truck, answer.reason))
                    t.pending = None
        changed += self._admit_jointly(now)
        # The longest waiting first: when the way frees, it goes to whoever has waited for it longest (a truck
        # backing out of a dock is not kept waiting by the stream passing it).
        verdict = self._verdict()
        waiters = self._waiters(now)
        for t in sorted(self.trucks.values(), key=lambda x: x.wait.since if x.wait is not None else now + 1):
            if t.plan is None or t.frozen is not None or t.granted >= t.plan.last:
                continue
            keep_clear, give_way = 0, 0
            giving: list[str] = []
            mine = t.wait.since if t.wait is not None else now + 1
            head = self.witness[0][0] if self.witness else None  # the witness's next move: never held back
            for since, need, exempt, name in waiters if t.truck != head else ():
                if name == t.truck or t.truck in exempt or since >= mine:
                    continue
                keep_clear |= need
                if now - since >= PRIORITY_AFTER and self.trucks[name].plan is not None:
                    give_way |= need
                    giving.append(name)
            self._giving = tuple(giving)
            after = self._extend(t, now, verdict, keep_clear, self.table.conflict_mask(give_way) if give_way else 0)
            if after is not None:
                verdict = after
                changed.append(t.truck)
        for truck in verdict.blocked:
            t = self.trucks[truck]
            if now >= t.reroute_at and t.plan is not None:
                t.reroute_at = now + 4 * RETRY
                events += self._reroute(t, now)
        evictions += self._evictions(now)
        events += self._deadlocks(now)
        return TickResult(sorted(set(changed)), events, evictions)

    def _release(self, t: TruckTraffic, now: float) -> bool:
        """Release the steps behind the truck once its body lies within what it still holds."""
        plan = t.plan
        assert plan is not None
        if t.pose is None or now - t.pose_time > POSE_FRESH or t.frozen == "offline":
            return False
        key = (plan.revision, t.released, t.granted, *(round(v, 2) for v in t.pose))
        if key == t.release_checked:
            return False  # nothing moved since the last look: nothing more to release
        t.release_checked = key
        released, end = t.released, plan.ends[t.granted]
        while released + 1 < end and self._covered(t, plan, released + 1, end):
            released += 1
        if released == t.released:
            return False
        t.released = released
        return True

    def _covered(self, t: TruckTraffic, plan: Plan, first: int, end: int) -> bool:
        assert t.body is not None
        mask = 0
        for index in plan.sequence[first:end]:
            mask |= 1 << index
        return covered(self.table, t.body, mask)

    def _waiters(self, now: float) -> list[tuple[float, int, frozenset[str], str]]:
        """The trucks that have waited a while, oldest first: since when, what they need next, and every truck
        they wait for (directly or through another: those may go first, or the wait would never end)."""
        waits = {t.truck: t.wait for t in self.trucks.values() if t.wait is not None}
        out = []
        for name, wait in waits.items():
            if now - wait.since < KEEP_CLEAR_AFTER or not wait.next:
                continue
            exempt: set[str] = set()
            todo = list(wait.trucks)
            while todo:
                other = todo.pop()
                if other not in exempt and other != name:
                    exempt.add(other)
                    todo += list(waits[other].trucks) if other in waits else []
            out.append((wait.since, wait.next, frozenset(exempt), name))
        return sorted(out)

    def _extend(self, t: TruckTraffic, now: float, before: Verdict, keep_clear: int, give_way: int) -> Verdict | None:
        """Grant ``t`` further ahead if the rules allow; the verdict of the state after it, or ``None``."""
        plan = t.plan
        assert plan is not None
        want = t.progress() + self.settings.lookahead + self._braking(t)
        if plan.length_to(t.granted) >= want:
            return None  # granted far enough ahead already
        target = t.granted + 1
        while target < plan.last and plan.length_to(target) < want + (self.settings.lookahead if keep_clear else 0):
            target += 1
        others = self._others_holds(t.truck)
        step = t.granted + 1
        while step <= target and not plan.steps[step] & others:
            step += 1
        free_to = step - 1
        # Give way to a truck that has waited long: not into what it needs next.
        yielding = free_to
        for k in range(t.granted + 1, free_to + 1):
            if plan.steps[k] & give_way:
                yielding = k - 1
                break
        if yielding <= t.granted < free_to:
            to = tuple(n for n in self._giving if plan.steps[t.granted + 1] & self._need_of(n)) or self._giving
            self._set_wait(t, f"waiting at {plan.node(t.granted)}: giving way to {', '.join(to)}",
                           to, plan.node(t.granted + 1), now, plan.steps[t.granted + 1])  # fmt: skip
            return None
        free_to = yielding
        # Keep clear: not to stop where a truck already waiting needs to go next (it drives through, or waits
        # short of there).
        while free_to > t.granted and free_to < plan.last and plan.stands[free_to] & keep_clear:
            free_to -= 1
        if free_to <= t.granted:
            if step <= target:
                self._wait_exclusive(t, plan, step, others, now)
            else:
                self._set_wait(t, f"waiting at {plan.node(t.granted)}: keeping clear for a truck waiting longer",
                               (), plan.node(t.granted + 1), now, plan.steps[t.granted + 1])  # fmt: skip
            return None
        started = self._perf()
        for g in dict.fromkeys((free_to, t.granted + 1)):  # as far as is free, else one step
            candidate = (mover(t.truck, plan, t.released, g), self.table.conflict_mask(plan.held(t.released, g)))
            after = self._verdict({t.truck: candidate})
            if self._acceptable(after, before, t.truck) or (t.truck in before.stuck and not after.stuck):
                self.ledger.decisions.append(self._perf() - started)
                t.granted, t.holds_cache, t.wait = g, None, None
                self.witness = after.witness
                return after
        self.ledger.decisions.append(self._perf() - started)
        if t.truck in after.blocked:  # an e-stopped, faulted, offline or idle truck bars its way: say which
            obstacles = self._obstacles(plan.remaining[t.granted], t.truck)
            reason = f"waiting at {plan.node(t.granted)}: " + self._blocked_reason(obstacles).removeprefix(
                "waiting for "
            )
            self._set_wait(t, reason, obstacles, plan.node(t.granted + 1), now, plan.steps[t.granted + 1])
            return None
        needing = [
            m.truck
            for m, _ in self._movers()
            if m.truck != t.truck and m.remaining & self.table.conflict_mask(plan.steps[t.granted + 1])
        ]
        reason = f"waiting at {plan.node(t.granted)}: " + (
            f"{', '.join(needing)} must pass first" if needing else "the way ahead must clear first"
        )
        self._set_wait(t, reason, tuple(needing), plan.node(t.granted + 1), now, plan.steps[t.granted + 1])
        return None

    def _need_of(self, truck: str) -> int:
        wait = self.trucks[truck].wait
        return self.table.conflict_mask(wait.next) if wait is not None else 0

    def _braking(self, t: TruckTraffic) -> float:
        profile_speed = self.routers[t.vehicle_type].motion.v_max
        return profile_speed * profile_speed / (2.0 * self.routers[t.vehicle_type].motion.braking) * 2.0

    def _wait_exclusive(self, t: TruckTraffic, plan: Plan, step: int, others: int, now: float) -> None:
        mine = plan.steps[step]
        holders = tuple(o.truck for o in self.trucks.values() if o.truck != t.truck and mine & o.holds(self.table))
        node = plan.node(step)
        reason = f"waiting for {', '.join(holders) or 'another truck'} at {node}"
        self._set_wait(t, reason, holders, node, now, plan.steps[step])

    @staticmethod
    def _set_wait(t: TruckTraffic, reason: str, trucks: tuple[str, ...], node: str, now: float, need: int) -> None:
        since = t.wait.since if t.wait is not None else now
        t.wait = Wait(reason, trucks, node, since, need)

    def _reroute(self, t: TruckTraffic, now: float) -> list[Event]:
        """Route a barred truck around the fixed obstacles, keeping what it was granted."""
        assert t.plan is not None
        destination = Destination(t.plan.route.end, goal=t.plan.goal)
        saved = (t.plan, t.pending)
        t.pending = destination
        answer = self._admit(t, now, avoid=self._fixed(exclude=t.truck))
        if answer.accepted and not answer.pending:
            self.ledger.count("reroutes")
            return [Event("reroute", t.truck, f"routed around the trucks in its way ({answer.reason})")]
        t.plan, t.pending = saved
        return []

    def _evictions(self, now: float) -> list[tuple[str, Destination]]:
        """Idle trucks in the way of a waiting one: each is sent to the nearest free parking place."""
        out: list[tuple[str, Destination]] = []
        sent: set[str] = set()
        for t in self.trucks.values():
            if t.wait is None or now - t.wait.since < 2 * RETRY:
                continue
            for name in t.wait.trucks:
                other = self.trucks[name]
                idle = other.plan is None and other.pending is None and other.frozen is None
                if not idle or name in sent:
                    continue
                place = self.free_parking(other.truck)
                if place is not None:
                    out.append((name, Destination(place, reason=f"moved off for {t.truck}")))
                    sent.add(name)
                    self.ledger.count("evictions")
        return out

    def free_parking(self, truck: str) -> str | None:
        """The nearest parking place no one has as destination or stands on, by route time."""
        t = self.trucks[truck]
        site_map = self.maps[t.vehicle_type]
        located = self.locate(t.truck)
        if located is None:
            return None
        free = [p for p in site_map.parking if p != located[0] and self.reserved_by(p, t.vehicle_type, t.truck) is None]
        times = self.routers[t.vehicle_type].times_from(located[0], located[1], free)
        return min(times, key=lambda p: times[p]) if times else None

    def _deadlocks(self, now: float) -> list[Event]:
        waits = {t.truck: t.wait for t in self.trucks.values() if t.wait is not None}
        cycle = find_cycle({truck: wait.trucks for truck, wait in waits.items()})
        if not cycle or min(now - waits[c].since for c in cycle if c in waits) < self.settings.wait_timeout:
            return []
        self.ledger.count("deadlocks")
        for truck in cycle:
            t = self.trucks[truck]
            if t.plan is None and t.pending is None:
                continue
            avoid = 0
            for other in cycle:
                if other != truck:
                    avoid |= self.trucks[other].holds(self.table)
            saved = (t.plan, t.pending)
            if t.plan is not None:
                t.pending = Destination(t.plan.route.end, goal=t.plan.goal)
            answer = self._admit(t, now, avoid=avoid)
            if answer.accepted and not answer.pending:
                self.ledger.count("deadlocks_resolved")
                for c in cycle:
                    self.trucks[c].wait = None
                return [Event("deadlock", truck, f"deadlock of {', '.join(cycle)} resolved: {truck} re-routed")]
            t.plan, t.pending = saved
        for c in cycle:
            wait = self.trucks[c].wait
            if wait is not None:
                wait.since = now  # said once per timeout, not every tick
        return [Event("deadlock_unresolved", cycle[0], f"deadlock of {', '.join(cycle)}: no way round found")]

    # -- what people see -----------------------------------------------------------------------------------------
    def holding(self, truck: str) -> list[str]:
        t = self.trucks[truck]
        return self.table.labels(t.held()) if t.plan is not None else []

    def describe(self, truck: str) -> str:
        t = self.trucks[truck]
        if t.frozen:
            return t.frozen
        if t.wait is not None:
            return t.wait.reason
        if t.plan is None:
            return "idle"
        if t.granted >= t.plan.last:
            return f"granted to {t.plan.route.end}"
        return f"granted to {t.plan.node(t.granted)} of {t.plan.route.end}"


def mover(truck: str, plan: Plan, released: int, granted: int) -> Mover:
    """A truck as the safety play sees it: from the end of its grant on."""
    return Mover(truck, plan.revision, granted, plan.steps[granted:], plan.stands[granted:],
                 plan.remaining[plan.step_of(released)])  # fmt: skip
