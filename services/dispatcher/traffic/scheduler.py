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

from services.dispatcher.traffic.fleet import Destination, TruckTraffic, covered
from services.dispatcher.traffic.plan import Plan
from services.dispatcher.traffic.resolution import Resolution
from services.dispatcher.traffic.safety import Verdict
from services.dispatcher.traffic.state import (
    KEEP_CLEAR_AFTER,
    NODE_RADIUS,
    POSE_FRESH,
    PRIORITY_AFTER,
    RETRY,
    Answer,
    Event,
    TickResult,
    mover,
)

__all__ = ["NODE_RADIUS", "POSE_FRESH", "Answer", "Event", "TickResult", "Traffic", "mover"]


class Traffic(Resolution):
    """The scheduler: ``request`` routes, ``tick`` grants ahead and releases behind (see the module's rules)."""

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
