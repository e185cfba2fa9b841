"""The rule that keeps the fleet free of deadlocks: a grant is made only if, after it, the trucks can still all
reach their destinations — shown by a witness: a schedule of moves in which each truck first drives to the end of
what it holds, then, one move after another, trucks drive on through what the others leave free, until every one
has arrived. A state with a witness is safe; a grant without one is refused, and the truck waits where it is,
which is always safe.

Why that is enough: the first move of a witness is a grant that leaves the rest of the witness valid, so in a safe
state there is always a grant to make, and some truck always moves (no deadlock). The witness found for one grant
is kept and checked again first at the next: trucks driving on and releasing behind them only make it easier, so
the same witness keeps showing the state safe, and only a truck's new route needs a new one. A new witness is
searched for by a greedy play (each truck in turn drives as far as it can; a truck whose arrival would bar another
goes only when no one else can move), in a few orders.

Trucks that cannot drive on at all — e-stopped, faulted, offline, idle — are fixed obstacles, and so is a truck
whose way one of them bars (it waits for the obstacle, or is routed round it); they are not played, and what
they cover is in everyone's way. Pure integer bit sets (see ``services.common.site.resources``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

Move = tuple[str, str, int]
"""A truck, its plan's revision, and the step (of its plan) it drives to."""


@dataclass(frozen=True)
class Mover:
    """A truck with a route, as the safety check sees it, from the end of its grant on."""

    truck: str
    revision: str
    base: int
    """The plan's step of ``steps[0]`` (the end of the grant)."""
    steps: tuple[int, ...]
    """The resources of each step from the grant's end (index 0: where it stops if granted no further)."""
    stands: tuple[int, ...]
    """Every resource in conflict with the truck stopped at the end of each of those steps (the last: standing on
    its destination)."""
    remaining: int
    """Every resource it still needs (its holdings included)."""
    hold: int = -1
    """The index of ``steps`` it waits at while its destination is occupied (-1: none, or behind it)."""

    @property
    def destination(self) -> int:
        return self.stands[-1]


@dataclass(frozen=True)
class Verdict:
    witness: tuple[Move, ...]
    """The moves that show the state safe (or as far as the search got)."""
    blocked: frozenset[str]
    """Trucks whose way is barred by a fixed obstacle (directly or through another barred truck)."""
    stuck: frozenset[str]
    """Trucks that did not arrive: the state is not shown safe."""

    @property
    def safe(self) -> bool:
        return not self.stuck


def blocked_by(movers: Sequence[Mover], fixed: int, holds: dict[str, int]) -> tuple[list[Mover], frozenset[str], int]:
    """Split off the trucks a fixed obstacle bars (each one barred becomes an obstacle in turn, holding what it
    holds now: ``holds`` by truck). Returns the rest, the barred ones, and the obstacles grown by them."""
    free = list(movers)
    barred: set[str] = set()
    changed = True
    while changed:
        changed = False
        for mover in list(free):
            if mover.remaining & fixed:
                free.remove(mover)
                barred.add(mover.truck)
                fixed |= holds[mover.truck]
                changed = True
    return free, frozenset(barred), fixed


class _Play:
    """Trucks at their stands, moved one move at a time."""

    def __init__(self, movers: Sequence[Mover], fixed: int, bars: dict[int, list[int]] | None = None) -> None:
        self.movers = list(movers)
        self.index = {m.truck: i for i, m in enumerate(self.movers)}
        self.fixed = fixed
        self.at = [0] * len(self.movers)
        self.block = [m.stands[0] for m in self.movers]
        self.moves: list[Move] = []
        self.bars = {} if bars is None else bars
        """Whose way each truck's destination is in, by truck index: computed when first asked (a kept witness
        that plays to the end never asks), and shared by the plays of one check (the same movers)."""

    def arrived(self, i: int) -> bool:
        return self.at[i] == len(self.movers[i].steps) - 1

    def others(self, i: int) -> int:
        mask = self.fixed
        for j, held in enumerate(self.block):
            if j != i:
                mask |= held
        return mask

    def drive(self, i: int, to: int | None = None, others: int | None = None) -> bool:
        """Truck i drives on as far as is free (up to ``to``, its step index; ``others``: what the other trucks
        hold, when the caller knows it); whether it got there (``to``) or moved at all (``None``)."""
        m = self.movers[i]
        others = self.others(i) if others is None else others
        k, last = self.at[i], len(m.steps) - 1 if to is None else min(to, len(m.steps) - 1)
        if k <= m.hold < last and m.destination & others:
            last = m.hold  # its destination is occupied: it waits at its hold, out of everyone's way
        while k < last and not (m.steps[k + 1] & others):
            k += 1
        if k == self.at[i]:
            return to is not None and k >= to
        self.at[i], self.block[i] = k, m.stands[k]
        self.moves.append((m.truck, m.revision, m.base + k))
        return to is None or k >= to

    def in_anyones_way(self, i: int) -> bool:
        bars = self.bars.get(i)
        if bars is None:
            destination = self.movers[i].destination
            bars = self.bars[i] = [j for j, o in enumerate(self.movers) if j != i and o.remaining & destination]
        return any(not self.arrived(j) for j in bars)

    def replay(self, witness: Sequence[Move]) -> bool:
        """Make the witness's moves still to be made; False when one cannot be (the witness no longer holds)."""
        for truck, revision, step in witness:
            i = self.index.get(truck)
            if i is None:
                continue  # a truck that has arrived or left the play
            m = self.movers[i]
            if m.revision != revision:
                return False
            if step - m.base > self.at[i] and not self.drive(i, step - m.base):
                return False
        return True

    def finish(self, order: Sequence[int]) -> frozenset[str]:
        """The greedy play from here, trucks taken in ``order``; the trucks that did not arrive."""
        active = [i for i in order if not self.arrived(i)]
        while active:
            moved, waiting = False, []
            # What the others hold, for each truck in turn: the ones before it as they are now (they may have
            # moved this round), the ones after it as at the round's start (they have not): O(n) a round.
            after = [0] * (len(active) + 1)
            for n in range(len(active) - 1, -1, -1):
                after[n] = after[n + 1] | self.block[active[n]]
            before = self.fixed
            for j in range(len(self.movers)):
                if j not in active:
                    before |= self.block[j]
            for n, i in enumerate(list(active)):
                if self.in_anyones_way(i):
                    waiting.append(i)
                elif self.drive(i, others=before | after[n + 1]):
                    moved = True
                before |= self.block[i]
            active = [i for i in active if not self.arrived(i)]
            if moved:
                continue
            for i in waiting:  # no one else could move: the first of those waiting goes, all the way it can
                if self.drive(i):
                    moved = True
                    break
            active = [i for i in active if not self.arrived(i)]
            if not moved:
                break
        return frozenset(self.movers[i].truck for i in active)


def check(movers: Sequence[Mover], fixed: int, holds: dict[str, int], witness: Sequence[Move] = ()) -> Verdict:
    """Show the state safe: the kept ``witness`` first (then the greedy play for what it leaves), else a new
    greedy play in a few orders (the movers' own order, the trucks nearest their destinations first, the farthest
    first: the one with a detour clears the way of the one without)."""
    free, barred, fixed = blocked_by(movers, fixed, holds)
    best: Verdict | None = None
    orders: list[list[int]] = [
        list(range(len(free))),
        sorted(range(len(free)), key=lambda i: len(free[i].steps)),
        sorted(range(len(free)), key=lambda i: -len(free[i].steps)),
    ]
    attempts: list[tuple[Sequence[Move], list[int]]] = [(witness, orders[0])] if witness else []
    attempts += [((), order) for order in orders]
    bars: dict[int, list[int]] = {}
    for kept, order in attempts:
        play = _Play(free, fixed, bars)
        if kept and not play.replay(kept):
            continue
        stuck = play.finish(order)
        verdict = Verdict(tuple(play.moves), barred, stuck)
        if not stuck:
            return verdict
        if best is None or len(stuck) < len(best.stuck):
            best = verdict
    return best or Verdict((), barred, frozenset())
