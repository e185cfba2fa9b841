"""A recording as per-vehicle time series and goals: the common ground of ``report`` and ``what-if``."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from schemas import (
    ActuatorFeedback,
    Collision,
    GoalStatus,
    Grant,
    Message,
    MessageRejected,
    SiteLayout,
    TrafficEvent,
    decode,
)
from schemas.keys import match_key
from schemas.vehicle import PAPER_TRUCK
from tools.replay.merge import merged_records
from tools.replay.read import ReadReport

SERIES_FIELDS: dict[str, tuple[str, ...]] = {
    "pose": ("x", "y", "theta"),
    "truth": ("x", "y", "theta"),
    "cmd": ("v", "delta"),
    "feedback": ("v", "delta", "v_setpoint", "delta_setpoint"),
    "state": ("rho", "theta_e", "alpha", "phi"),
}


@dataclass
class Series:
    t: NDArray[np.float64]
    """Message stamps, s since the Unix epoch."""
    values: dict[str, NDArray[np.float64]]
    text: dict[str, list[str]] = field(default_factory=dict)

    def at(self, name: str, t: float) -> float:
        """The value at the last sample at or before ``t`` (the first sample if none)."""
        index = max(0, int(np.searchsorted(self.t, t, side="right")) - 1)
        return float(self.values[name][index])

    def window(self, start: float, end: float) -> NDArray[np.bool_]:
        return (self.t >= start) & (self.t <= end)


@dataclass
class GoalRun:
    vehicle: str
    goal_id: str
    goal: tuple[float, float, float]
    tolerance: tuple[float, float]
    start: float
    end: float | None
    state: str
    reason: str
    error_position: float | None
    error_heading: float | None


@dataclass
class Traffic:
    """What a site's run recorded of its traffic: the layout, collisions and field stops, traffic control's
    events, and each truck's grants (time, reason it was not granted further, steps granted, steps)."""

    site: SiteLayout | None = None
    collisions: list[tuple[float, Collision]] = field(default_factory=list)
    events: list[tuple[float, TrafficEvent]] = field(default_factory=list)
    grants: dict[str, list[tuple[float, str, int, int]]] = field(default_factory=dict)


@dataclass
class Recording:
    series: dict[str, dict[str, Series]]
    """vehicle → topic name → series."""
    goals: list[GoalRun]
    report: ReadReport
    faults: dict[str, list[tuple[float, str]]]
    wheelbase: float = PAPER_TRUCK.geometry.wheelbase
    """The truck's l (the default profile's unless the reader is told the truck's profile)."""
    traffic: Traffic = field(default_factory=Traffic)

    def vehicle(self, vehicle: str, name: str) -> Series | None:
        return self.series.get(vehicle, {}).get(name)


def load(paths: list[Path], root: str = "fleet") -> Recording:
    rows: dict[tuple[str, str], list[tuple[float, tuple[float, ...], str]]] = defaultdict(list)
    statuses: list[dict[str, Any]] = []
    faults: dict[str, list[tuple[float, str]]] = defaultdict(list)
    report = ReadReport()
    traffic = Traffic()
    for record in merged_records(paths, report, root):
        found = match_key(record.topic, root)
        if found is None or found.spec.model is None:
            continue
        name = found.spec.name
        if name in TRAFFIC_TOPICS:
            _traffic(traffic, found.vehicle, found.spec.model, record.data, record.publish_time / 1e9, report)
            continue
        if found.vehicle == "_":
            continue
        if name not in SERIES_FIELDS and name != "goal_status":
            continue
        try:  # every payload is validated: a recording is evidence, not trusted input
            message = decode(found.spec.model, record.data)
        except MessageRejected:
            report.unusable += 1
            continue
        t = int(getattr(message, "stamp", record.publish_time)) / 1e9
        if isinstance(message, GoalStatus):
            statuses.append(message.model_dump())
            continue
        rows[(found.vehicle, name)].append(
            (t, tuple(float(getattr(message, f)) for f in SERIES_FIELDS[name]), str(getattr(message, "mode", "")))
        )
        if isinstance(message, ActuatorFeedback) and message.faults:
            faults[found.vehicle].append((t, ",".join(message.faults)))
    series: dict[str, dict[str, Series]] = defaultdict(dict)
    for (vehicle, name), samples in rows.items():
        samples.sort(key=lambda row: row[0])
        times = np.array([s[0] for s in samples])
        matrix = np.array([s[1] for s in samples])
        values = {f: matrix[:, i] for i, f in enumerate(SERIES_FIELDS[name])}
        series[vehicle][name] = Series(times, values, {"mode": [s[2] for s in samples]})
    return Recording(dict(series), goals_from(statuses), report, dict(faults), traffic=traffic)


TRAFFIC_TOPICS = frozenset({"site", "collision", "traffic_event", "grant"})


def _traffic(traffic: Traffic, vehicle: str, model: type[Message], data: bytes, t: float, report: ReadReport) -> None:
    try:  # validated like every other payload
        message = decode(model, data)
    except MessageRejected:
        report.unusable += 1
        return
    if isinstance(message, SiteLayout):
        traffic.site = message
    elif isinstance(message, Collision):
        traffic.collisions.append((t, message))
    elif isinstance(message, TrafficEvent):
        traffic.events.append((t, message))
    elif isinstance(message, Grant):
        traffic.grants.setdefault(vehicle, []).append((t, message.reason, message.granted, len(message.steps)))


def goals_from(statuses: list[dict[str, Any]]) -> list[GoalRun]:
    runs: dict[tuple[str, str], GoalRun] = {}
    for s in sorted(statuses, key=lambda row: row["stamp"]):
        key = (s["vehicle"], s["goal_id"])
        if s["state"] == "active" and all(s.get(k) is not None for k in ("goal_x", "goal_y", "goal_theta")):
            runs[key] = GoalRun(
                s["vehicle"],
                s["goal_id"],
                (s["goal_x"], s["goal_y"], s["goal_theta"]),
                (s.get("tolerance_position") or 0.05, s.get("tolerance_heading") or 0.02),
                s["stamp"] / 1e9,
                None,
                "active",
                "",
                None,
                None,
            )
        elif key in runs and s["state"] in ("succeeded", "aborted", "canceled"):
            run = runs[key]
            run.end, run.state, run.reason = s["stamp"] / 1e9, s["state"], s.get("reason", "")
            run.error_position, run.error_heading = s.get("error_position"), s.get("error_heading")
    return sorted(runs.values(), key=lambda r: r.start)
