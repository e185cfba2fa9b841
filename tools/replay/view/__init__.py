"""Recordings into Rerun: rows per truck (``collect``), the map's geometry and colours (``scene``), what changed
(``events``), the entities and their columns (``send``), and the layout (``layout``)."""

from __future__ import annotations

from typing import Any

from tools.replay.view.collect import Fleet, collect
from tools.replay.view.layout import blueprint
from tools.replay.view.send import Sender, first_goal
from tools.replay.view.site import send_site

__all__ = ["Fleet", "blueprint", "collect", "send"]


def send(fleet: Fleet, recording: Any, root: str = "fleet") -> int:
    """Every truck's entities into ``recording``; returns the number of rows sent."""
    import rerun as rr

    rr.log(f"/{root}", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, recording=recording)
    sender = Sender(recording, root)
    starts = [s for t in fleet.trucks.values() if (s := first_goal(t.get("goal_status"))) is not None]
    for _, truck in sorted(fleet.trucks.items()):
        origin = first_goal(truck.get("goal_status"))
        sender.truck(truck, origin if origin is not None else (min(starts) if starts else None))
    send_site(fleet, sender)
    return sender.rows
