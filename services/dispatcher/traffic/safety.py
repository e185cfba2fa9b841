"""The rule that keeps the fleet free of deadlocks: a grant is made only if, after it, the trucks can still all
reach their destinations — shown by playing the future forward: each truck first drives to the end of what it
holds, then, one after another, each drives on as far as what the others hold leaves free, until every one has
arrived (a safe state) or none can move (not shown safe: the grant is refused and the truck waits where it is,
which is always safe).

Why that is enough: in a safe state the play found an order of moves; the first of them is a grant that leaves
the rest of the play possible, so there is always a grant to make, and some truck always moves (no deadlock).
As each truck arrives it stands on its destination for good, so a truck is let into its last step in the play
only when no one still on the way needs that place (or when no other move is left).

Trucks that cannot drive on at all — e-stopped, faulted, offline, idle — are fixed obstacles, and so is a truck
whose way one of them bars (it waits for the obstacle, or is routed round it); they are not played, and what
they cover is in everyone's way. Pure integer bit sets (see ``services.common.site.resources``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Mover:
    """A truck with a route, as the play sees it, from the end of its grant on."""

    truck: str
    steps: tuple[int, ...]
    """The resources of each step from its grant's end (index 0: where it stops if granted no further)."""
    stands: tuple[int, ...]
    """Every resource in conflict with the truck stopped at the end of each of those steps (the last: standing on
    its destination)."""
    remaining: int
    """Every resource it still needs (its holdings included)."""

    @property
    def destination(self) -> int:
        return self.stands[-1]


@dataclass(frozen=True)
class Verdict:
    order: tuple[str, ...]
    """The order in which the trucks arrived in the play."""
    blocked: frozenset[str]
    """Trucks whose way is barred by a fixed obstacle (directly or through another barred truck)."""
    stuck: frozenset[str]
    """Trucks that did not arrive in the play: the state is not shown safe."""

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


def check(movers: Sequence[Mover], fixed: int, holds: dict[str, int], hint: Sequence[str] = ()) -> Verdict:
    """Play the movers forward around the fixed obstacles (``hint``: the order to try them in first; if that play
    does not show the state safe, the movers' own order is tried too)."""
    free, barred, fixed = blocked_by(movers, fixed, holds)
    first = _play(free, fixed, hint)
    if first.stuck and hint:
        second = _play(free, fixed, ())
        if not second.stuck:
            first = second
    return Verdict(first.order, barred, first.stuck)


def _play(movers: Sequence[Mover], fixed: int, hint: Sequence[str]) -> Verdict:
    """The play itself. In each round the trucks whose destination is in no one's way drive as far as they can;
    only when none of them can move does one whose arrival would bar another drive on (it waits behind, rather
    than stand in the way one step short of its destination)."""
    rank = {truck: i for i, truck in enumerate(hint)}
    play = sorted(movers, key=lambda m: rank.get(m.truck, len(rank)))
    at = [0] * len(play)
    block = [m.stands[0] for m in play]
    arrived: list[str] = []
    active = list(range(len(play)))
    while active:
        moved = False
        waiting = []
        for i in list(active):
            if _in_anyones_way(play[i], play, active, i):
                waiting.append(i)
            elif _drive(i, play, at, block, fixed):
                moved = True
            if at[i] == len(play[i].steps) - 1:
                active.remove(i)
                arrived.append(play[i].truck)
        if moved:
            continue
        for i in waiting:  # no one else could move: the first of those waiting goes, all the way it can
            if _drive(i, play, at, block, fixed):
                moved = True
                if at[i] == len(play[i].steps) - 1:
                    active.remove(i)
                    arrived.append(play[i].truck)
                break
        if not moved:
            break
    return Verdict(tuple(arrived), frozenset(), frozenset(play[i].truck for i in active))


def _drive(i: int, play: Sequence[Mover], at: list[int], block: list[int], fixed: int) -> bool:
    """Truck i drives on as far as what the others hold leaves free; whether it moved."""
    m = play[i]
    others = fixed
    for j, held in enumerate(block):
        if j != i:
            others |= held
    k, last = at[i], len(m.steps) - 1
    while k < last and not (m.steps[k + 1] & others):
        k += 1
    if k == at[i]:
        return False
    at[i], block[i] = k, m.stands[k]
    return True


def _in_anyones_way(m: Mover, play: Sequence[Mover], active: Sequence[int], me: int) -> bool:
    return any(play[j].remaining & m.destination for j in active if j != me)
