"""Recorded topics → Rerun, with the columnar API: one ``send_columns`` per entity and component set.

Entity tree mirrors the keys (``/fleet/<v>/pose`` …). Per truck: pose and heading arrow, driven path, goal and
tolerance circle, ground truth, the steering angle at the rear wheel; time series of v, δ (commanded and
measured), ρ, α, φ, θ_e, V_g, V_l; mode switches and goal events as text log entries. Timelines: ``log_time``
(receive time) and ``stamp`` (the message's own stamp).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schemas.keys import KeyMatch, match_key
from tools.replay.read import Record, decode_json

ARROW = 0.6
"""Heading arrow length, m."""
SCALARS: dict[str, tuple[str, ...]] = {
    "cmd": ("v", "delta"),
    "feedback": ("v", "delta", "v_setpoint", "delta_setpoint"),
    "state": ("rho", "alpha", "phi", "theta_e", "V_g", "V_l"),
}


@dataclass
class Columns:
    """Per entity: times and values, gathered before sending."""

    log_time: list[int] = field(default_factory=list)
    stamp: list[int] = field(default_factory=list)
    values: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))


@dataclass
class Collected:
    columns: dict[str, Columns] = field(default_factory=lambda: defaultdict(Columns))
    events: dict[str, Columns] = field(default_factory=lambda: defaultdict(Columns))
    goals: dict[str, Columns] = field(default_factory=lambda: defaultdict(Columns))
    vehicles: set[str] = field(default_factory=set)
    wheelbase: float = 1.2
    last_delta: dict[str, float] = field(default_factory=dict)
    _keys: dict[str, KeyMatch | None] = field(default_factory=dict)

    def add(self, record: Record, root: str = "fleet") -> None:
        topic = record.topic
        if topic not in self._keys:
            self._keys[topic] = match_key(topic, root)
        found = self._keys[topic]
        if found is None:
            return
        data = decode_json(record.data)
        if data is None:
            return
        name, vehicle = found.spec.name, found.vehicle
        if vehicle != "_":
            self.vehicles.add(vehicle)
        base = f"/{root}/{vehicle}"
        stamp = int(data.get("stamp", record.publish_time))
        if name in ("pose", "truth"):
            col = self.columns[f"{base}/{name}"]
            col.values["xy"].append((data["x"], data["y"]))
            col.values["theta"].append(data["theta"])
            if name == "pose":
                col.values["delta"].append(self.last_delta.get(vehicle, 0.0))
        elif name in SCALARS:
            for field_name in SCALARS[name]:
                if field_name in data:
                    sub = self.columns[f"{base}/{name}/{field_name}"]
                    sub.log_time.append(record.log_time)
                    sub.stamp.append(stamp)
                    sub.values["scalar"].append(float(data[field_name]))
            if name == "feedback":
                self.last_delta[vehicle] = float(data.get("delta", 0.0))
            if name == "state" and data.get("reason"):
                self._event(base, record.log_time, stamp, f"mode {data.get('mode')}: {data['reason']}", "INFO")
            return
        elif name == "goal_status":
            text = f"goal {data.get('goal_id')} {data.get('state')}"
            if data.get("reason"):
                text += f": {data['reason']}"
            if data.get("error_position") is not None:
                text += f" (error {data['error_position']:.3f} m, {data.get('error_heading') or 0.0:+.4f} rad)"
            level = {"aborted": "WARN", "canceled": "WARN", "succeeded": "INFO"}.get(data.get("state", ""), "DEBUG")
            self._event(base, record.log_time, stamp, text, level)
            if data.get("goal_x") is not None and data.get("state") in ("active", "accepted"):
                goal = self.goals[f"{base}/goal"]
                goal.log_time.append(record.log_time)
                goal.stamp.append(stamp)
                goal.values["xy"].append((data["goal_x"], data["goal_y"]))
                goal.values["theta"].append(data["goal_theta"])
                goal.values["radius"].append(data.get("tolerance_position") or 0.05)
            return
        elif name == "estop":
            self._event(
                base,
                record.log_time,
                stamp,
                f"e-stop {'engaged' if data.get('engaged') else 'released'} "
                f"by {data.get('source')}: {data.get('reason', '')}",
                "WARN",
            )
            return
        else:
            return
        col.log_time.append(record.log_time)
        col.stamp.append(stamp)

    def _event(self, base: str, log_time: int, stamp: int, text: str, level: str) -> None:
        events = self.events[f"{base}/events"]
        events.log_time.append(log_time)
        events.stamp.append(stamp)
        events.values["text"].append(text)
        events.values["level"].append(level)


def collect(
    records: Iterable[Record],
    root: str = "fleet",
    vehicle: str | None = None,
    start: int | None = None,
    end: int | None = None,
) -> Collected:
    out = Collected()
    prefix = f"{root}/{vehicle}/" if vehicle else None
    for record in records:
        if prefix is not None and not record.topic.startswith(prefix):
            continue
        if (start is not None and record.log_time < start) or (end is not None and record.log_time > end):
            continue
        out.add(record, root)
    return out


def blueprint(root: str = "fleet") -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin=f"/{root}", name="map"),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin=f"/{root}",
                    name="signals",
                    contents=[f"/{root}/**/cmd/**", f"/{root}/**/feedback/**", f"/{root}/**/state/**"],
                ),
                rrb.TextLogView(origin=f"/{root}", name="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _indexes(col: Columns) -> list[Any]:
    import rerun as rr

    return [
        rr.TimeColumn("log_time", timestamp=np.asarray(col.log_time, dtype="datetime64[ns]")),
        rr.TimeColumn("stamp", timestamp=np.asarray(col.stamp, dtype="datetime64[ns]")),
    ]


def send(collected: Collected, recording: Any) -> int:
    """Send everything with ``send_columns``; returns the number of rows sent."""
    import rerun as rr

    rows = 0
    for path, col in collected.columns.items():
        if not col.log_time:
            continue
        indexes = _indexes(col)
        if "scalar" in col.values:
            rr.send_columns(
                path, indexes=indexes, columns=rr.Scalars.columns(scalars=col.values["scalar"]), recording=recording
            )
        else:
            xy = np.asarray(col.values["xy"], dtype=np.float32)
            theta = np.asarray(col.values["theta"], dtype=np.float32)
            heading = np.stack([np.cos(theta), np.sin(theta)], axis=1) * ARROW
            color = [80, 200, 120] if path.endswith("truth") else [60, 140, 255]
            rr.send_columns(
                path,
                indexes=indexes,
                columns=rr.Points2D.columns(positions=xy, radii=[0.12] * len(xy), colors=[color] * len(xy)),
                recording=recording,
            )
            rr.send_columns(
                f"{path}/heading",
                indexes=indexes,
                columns=rr.Arrows2D.columns(origins=xy, vectors=heading),
                recording=recording,
            )
            rr.log(
                f"{path}/path", rr.LineStrips2D([xy], colors=[color], radii=[0.03]), static=True, recording=recording
            )
            if "delta" in col.values:
                delta = np.asarray(col.values["delta"], dtype=np.float32)
                wheel = xy - np.stack([np.cos(theta), np.sin(theta)], axis=1) * collected.wheelbase
                steer = np.stack([np.cos(theta + delta), np.sin(theta + delta)], axis=1) * ARROW * 0.5
                rr.send_columns(
                    f"{path}/steering",
                    indexes=indexes,
                    columns=rr.Arrows2D.columns(origins=wheel, vectors=steer),
                    recording=recording,
                )
        rows += len(col.log_time)
    for path, col in collected.goals.items():
        xy = np.asarray(col.values["xy"], dtype=np.float32)
        theta = np.asarray(col.values["theta"], dtype=np.float32)
        rr.send_columns(
            path,
            indexes=_indexes(col),
            columns=rr.Points2D.columns(
                positions=xy, radii=col.values["radius"], colors=[[255, 80, 80, 110]] * len(xy)
            ),
            recording=recording,
        )
        rr.send_columns(
            f"{path}/heading",
            indexes=_indexes(col),
            columns=rr.Arrows2D.columns(origins=xy, vectors=np.stack([np.cos(theta), np.sin(theta)], axis=1) * ARROW),
            recording=recording,
        )
        rows += len(col.log_time)
    for path, col in collected.events.items():
        rr.send_columns(
            path,
            indexes=_indexes(col),
            columns=rr.TextLog.columns(text=col.values["text"], level=col.values["level"]),
            recording=recording,
        )
        rows += len(col.log_time)
    return rows
