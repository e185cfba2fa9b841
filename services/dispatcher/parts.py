"""What the dispatcher's halves (missions, traffic) need of the service they are mixed into: its state and its
ways to forward, query, refuse and send later. ``DispatcherService`` provides them."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from schemas import Goal, GoalReply, Message
from services.common.runtime import ServiceRuntime
from services.dispatcher.estops import HeldEStops
from services.dispatcher.fleet import FleetState


class DispatcherParts:
    runtime: ServiceRuntime
    fleet: FleetState
    clock: Callable[[], float]
    estops: HeldEStops
    _lock: threading.RLock

    def _forward(self, goal: Goal) -> bytes:
        raise NotImplementedError

    def _send_goal(self, goal: Goal) -> bytes:
        raise NotImplementedError

    def _query(self, key: str, payload: bytes, model: type[GoalReply], timeout: float) -> GoalReply | None:
        raise NotImplementedError

    def _refuse(self, counter: str, text: str, **fields: Any) -> bytes:
        raise NotImplementedError

    def _decode(self, model: type[Message], payload: bytes, waited: float, what: str) -> Message | bytes:
        raise NotImplementedError

    def _choose(self, target: str, x: float, y: float) -> str | bytes:
        raise NotImplementedError

    def _route_step(self, goal: Goal, node: str | None, station: str | None) -> bytes:
        raise NotImplementedError

    def later(self, send: Callable[[], object]) -> None:
        raise NotImplementedError
