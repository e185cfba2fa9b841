"""Where the rules are not enough: a barred truck routed around the obstacles, idle trucks in the way sent to
park, and cycles of waits found and broken by re-routing one of their trucks."""

from __future__ import annotations

from services.dispatcher.traffic.admission import Admission
from services.dispatcher.traffic.deadlock import find_cycle
from services.dispatcher.traffic.fleet import Destination, TruckTraffic
from services.dispatcher.traffic.state import RETRY, Event


class Resolution(Admission):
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
