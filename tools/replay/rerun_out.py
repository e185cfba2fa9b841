"""Recorded topics → Rerun, with the columnar API: one ``send_columns`` per entity and component set.

Entity tree mirrors the keys (``/fleet/<v>/pose`` …). Per truck: pose and heading arrow, driven path, goal and
tolerance circle, ground truth, the steering angle at the rear wheel; time series of v, δ (commanded and
measured), ρ, α, φ, θ_e, V_g, V_l; mode switches and goal events as text log entries. Timelines: ``log_time``
(receive time) and ``stamp`` (the message's own stamp).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from operator import itemgetter
from typing import Any

import numpy as np
import pydantic_core

from schemas.keys import match_key
from tools.replay.fast import Groups, TopicGroup
from tools.replay.read import ReadReport, decode_json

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
    values: dict[str, Any] = field(default_factory=lambda: defaultdict(list))
    """Lists while gathered one by one (events, goals), numpy arrays or lists when taken in one pass."""


@dataclass
class Collected:
    columns: dict[str, Columns] = field(default_factory=lambda: defaultdict(Columns))
    events: dict[str, Columns] = field(default_factory=lambda: defaultdict(Columns))
    goals: dict[str, Columns] = field(default_factory=lambda: defaultdict(Columns))
    vehicles: set[str] = field(default_factory=set)
    wheelbase: float = 1.2

    def event(self, base: str, log_time: int, stamp: int, text: str, level: str) -> None:
        events = self.events[f"{base}/events"]
        events.log_time.append(log_time)
        events.stamp.append(stamp)
        events.values["text"].append(text)
        events.values["level"].append(level)


def parse_all(payloads: list[bytes]) -> list[dict[str, Any] | None]:
    """Every payload as a JSON object, in one parse when they all are (``None`` for those that are not)."""
    try:
        rows = pydantic_core.from_json(b"[" + b",".join(payloads) + b"]")  # jiter: ~1.8x the stdlib here
        if len(rows) == len(payloads) and all(isinstance(r, dict) for r in rows):
            return rows  # type: ignore[no-any-return]
    except ValueError:
        pass
    return [decode_json(p) for p in payloads]


def _field(rows: list[dict[str, Any] | None], name: str) -> list[Any] | None:
    """``name`` of every row in one C-level pass, or ``None`` when a row lacks it (the caller goes slowly)."""
    try:
        return list(map(itemgetter(name), rows))  # type: ignore[arg-type]
    except (KeyError, TypeError):
        return None


def _floats(rows: list[dict[str, Any] | None], name: str) -> np.ndarray:
    """``name`` of every row as float64 (pose fields: required by the schema, so present in valid rows)."""
    values = _field(rows, name)
    if values is None:
        values = [r.get(name, np.nan) if r else np.nan for r in rows]
    return np.fromiter(values, dtype=np.float64, count=len(rows))


def _window(group: TopicGroup, first: int, start: float | None, end: float | None) -> list[int] | None:
    if start is None and end is None:
        return None
    lo = first + int((start or 0.0) * 1e9)
    hi = first + int(end * 1e9) if end is not None else None
    return [i for i, t in enumerate(group.log_time) if t >= lo and (hi is None or t <= hi)]


PARSE_ERRORS = (ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError)
"""What a payload of the right JSON shape but the wrong types (a crafted or damaged record) raises below."""


def validated(name: str, rows: list[dict[str, Any] | None]) -> tuple[list[dict[str, Any] | None], int]:
    """``rows`` with every one that is not a valid message of its topic replaced by ``None``, and how many."""
    from schemas.keys import KEY_TABLE

    model = next((spec.model for spec in KEY_TABLE if spec.name == name), None)
    if model is None:
        return [None] * len(rows), len(rows)
    out: list[dict[str, Any] | None] = []
    bad = 0
    for row in rows:
        try:
            out.append(model.model_validate(row).model_dump(by_alias=True) if row is not None else None)
        except ValueError:  # pydantic's ValidationError is a ValueError
            out.append(None)
            bad += 1
    return out, bad


def collect(
    groups: Groups,
    root: str = "fleet",
    start: float | None = None,
    end: float | None = None,
    report: ReadReport | None = None,
) -> Collected:
    """Columns, goals and events from messages grouped by topic (``tools.replay.fast``).

    Rows are taken the fast way (one JSON parse, fields in C-level passes); a topic whose rows do not fit (a
    crafted or damaged payload) is taken again with every row validated against its model, and the rows that
    fail are skipped (counted in ``report.unusable``)."""
    out = Collected()
    first = min((g.log_time[0] for g in groups.values() if g.log_time), default=0)
    parsed: list[tuple[str, str, str, list[int], list[int], list[dict[str, Any] | None]]] = []
    for topic, group in groups.items():
        found = match_key(topic, root)
        if found is None or not group.data:
            continue
        keep = _window(group, first, start, end)
        log_time = group.log_time if keep is None else [group.log_time[i] for i in keep]
        publish = group.publish_time if keep is None else [group.publish_time[i] for i in keep]
        data = group.data if keep is None else [group.data[i] for i in keep]
        if found.vehicle != "_":
            out.vehicles.add(found.vehicle)
        rows = parse_all(data)
        if report is not None:
            report.unusable += sum(1 for r in rows if r is None)
        parsed.append((found.spec.name, found.vehicle, f"/{root}/{found.vehicle}", log_time, publish, rows))
    steering: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for index, (name, vehicle, base, log_time, publish, rows) in enumerate(parsed):
        if name != "feedback":
            continue
        try:
            steering[vehicle] = _steering(log_time, rows)
        except PARSE_ERRORS:
            checked, bad = validated(name, rows)
            parsed[index] = (name, vehicle, base, log_time, publish, checked)
            if report is not None:
                report.unusable += bad
            steering[vehicle] = _steering(log_time, checked)
    for name, vehicle, base, log_time, publish, rows in parsed:
        part = Collected()
        try:
            _topic(part, name, base, log_time, publish, rows, steering.get(vehicle))
        except PARSE_ERRORS:
            checked, bad = validated(name, rows)
            if report is not None:
                report.unusable += bad
            part = Collected()
            _topic(part, name, base, log_time, publish, checked, steering.get(vehicle))
        _merge(out, part)
    return out


def _merge(out: Collected, part: Collected) -> None:
    """One topic's columns, goals and events (gathered apart, so a topic taken twice adds nothing twice)."""
    out.columns.update(part.columns)
    for mine, theirs in ((out.events, part.events), (out.goals, part.goals)):
        for path, col in theirs.items():
            into = mine[path]
            into.log_time.extend(col.log_time)
            into.stamp.extend(col.stamp)
            for key, values in col.values.items():
                into.values[key].extend(values)


def _steering(log_time: list[int], rows: list[dict[str, Any] | None]) -> tuple[np.ndarray, np.ndarray]:
    """(receive times, steering angles) of a truck's feedback, for the steered wheel drawn on its poses."""
    deltas = _field(rows, "delta")
    if deltas is not None and None not in deltas:
        return np.asarray(log_time), np.asarray(deltas, dtype=float)
    ok = [(t, r["delta"]) for t, r in zip(log_time, rows, strict=True) if r and r.get("delta") is not None]
    return np.array([t for t, _ in ok], dtype=np.int64), np.array([d for _, d in ok], dtype=float)


def _topic(
    out: Collected,
    name: str,
    base: str,
    log_time: list[int],
    publish: list[int],
    rows: list[dict[str, Any] | None],
    steering: tuple[np.ndarray, np.ndarray] | None,
) -> None:
    """One topic's rows into ``out`` (raises one of ``PARSE_ERRORS`` on a row of the wrong types)."""
    if all(r is not None for r in rows):
        times, good = log_time, rows
        pubs = publish
    else:
        keep = [i for i, r in enumerate(rows) if r is not None]
        times, good, pubs = [log_time[i] for i in keep], [rows[i] for i in keep], [publish[i] for i in keep]
    if not good:
        return
    stamps = _field(good, "stamp")
    if stamps is None or None in stamps:
        stamps = [r.get("stamp", p) for r, p in zip(good, pubs, strict=True)]  # type: ignore[union-attr]
    stamps = np.asarray(stamps, dtype=np.int64).tolist()  # a stamp of the wrong type fails here, not in Rerun
    if name in ("pose", "truth"):
        col = Columns()
        col.log_time, col.stamp = times, stamps
        col.values["xy"] = np.stack([_floats(good, "x"), _floats(good, "y")], axis=1)
        col.values["theta"] = _floats(good, "theta")
        if name == "pose" and steering is not None and len(steering[1]):
            t_fb, delta = steering
            index = np.clip(np.searchsorted(t_fb, np.asarray(times), side="right") - 1, 0, len(delta) - 1)
            col.values["delta"] = delta[index]
        out.columns[f"{base}/{name}"] = col
    elif name in SCALARS:
        for field_name in SCALARS[name]:
            values = _field(good, field_name)
            if values is None:
                values = [r.get(field_name) for r in good]  # type: ignore[union-attr]
            sub = Columns()
            if None not in values:
                sub.log_time, sub.stamp = times, stamps
                sub.values["scalar"] = np.asarray(values, dtype=np.float64)
            else:
                keep = [i for i, v in enumerate(values) if v is not None]
                sub.log_time = [times[i] for i in keep]
                sub.stamp = [stamps[i] for i in keep]
                sub.values["scalar"] = np.asarray([values[i] for i in keep], dtype=np.float64)
            out.columns[f"{base}/{name}/{field_name}"] = sub
        if name == "state":
            for i in [i for i, r in enumerate(good) if r.get("reason")]:  # type: ignore[union-attr]
                r = good[i]
                assert r is not None
                out.event(base, times[i], stamps[i], f"mode {r.get('mode')}: {r['reason']}", "INFO")
    elif name == "goal_status":
        for t, stamp, r in zip(times, stamps, good, strict=True):
            assert r is not None
            _goal_event(out, base, t, stamp, r)
    elif name == "estop":
        for t, stamp, r in zip(times, stamps, good, strict=True):
            assert r is not None
            out.event(
                base,
                t,
                stamp,
                f"e-stop {'engaged' if r.get('engaged') else 'released'} by {r.get('source')}: {r.get('reason', '')}",
                "WARN",
            )


def _goal_event(out: Collected, base: str, log_time: int, stamp: int, data: dict[str, Any]) -> None:
    text = f"goal {data.get('goal_id')} {data.get('state')}"
    if data.get("reason"):
        text += f": {data['reason']}"
    if data.get("error_position") is not None:
        error_p, error_h = float(data["error_position"]), float(data.get("error_heading") or 0.0)
        text += f" (error {error_p:.3f} m, {error_h:+.4f} rad)"
    level = {"aborted": "WARN", "canceled": "WARN", "succeeded": "INFO"}.get(data.get("state", ""), "DEBUG")
    out.event(base, log_time, stamp, text, level)
    if data.get("goal_x") is not None and data.get("state") in ("active", "accepted"):
        goal = out.goals[f"{base}/goal"]
        goal.log_time.append(log_time)
        goal.stamp.append(stamp)
        goal.values["xy"].append((float(data["goal_x"]), float(data["goal_y"])))
        goal.values["theta"].append(float(data["goal_theta"]))
        goal.values["radius"].append(float(data.get("tolerance_position") or 0.05))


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
                path,
                indexes=indexes,
                columns=rr.Scalars.columns(scalars=np.asarray(col.values["scalar"], dtype=np.float64)),
                recording=recording,
            )
        else:
            xy = np.asarray(col.values["xy"], dtype=np.float32)
            theta = np.asarray(col.values["theta"], dtype=np.float32)
            heading = np.stack([np.cos(theta), np.sin(theta)], axis=1) * ARROW
            color = [80, 200, 120] if path.endswith("truth") else [60, 140, 255]
            rr.send_columns(
                path,
                indexes=indexes,
                columns=rr.Points2D.columns(
                    positions=xy,
                    radii=np.full(len(xy), 0.12, dtype=np.float32),
                    colors=np.tile(np.asarray(color, dtype=np.uint8), (len(xy), 1)),
                ),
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
                positions=xy,
                radii=np.asarray(col.values["radius"], dtype=np.float32),
                colors=np.tile(np.asarray([255, 80, 80, 110], dtype=np.uint8), (len(xy), 1)),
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
