"""Deadlock detection where the safety rule cannot reach: the wait-for graph (truck → the trucks in its way) and
its cycles. Pure."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def find_cycle(waits: Mapping[str, Sequence[str]]) -> list[str] | None:
    """A cycle of trucks each waiting for the next (the first found, in a stable order), or ``None``."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(truck: str) -> list[str] | None:
        state[truck] = 1
        path.append(truck)
        for other in waits.get(truck, ()):
            if state.get(other) == 1:
                return path[path.index(other) :]
            if other not in state and (found := visit(other)) is not None:
                return found
        path.pop()
        state[truck] = 2
        return None

    for truck in sorted(waits):
        if truck not in state and (found := visit(truck)) is not None:
            return found
    return None
