"""Recorded topics (grouped by ``tools.replay.fast``) as per-truck rows, ready to be turned into Rerun columns.

Rows are taken the fast way (one JSON parse of a topic, its fields in C-level passes); a topic whose rows do not
fit (a crafted or damaged payload: a string where a number belongs, a missing field) is taken again with every
row validated against its model, and the rows that fail are skipped (counted in ``report.unusable``).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from itertools import repeat
from operator import itemgetter
from typing import Any

import numpy as np
import pydantic_core

from schemas.keys import KEY_TABLE, match_key
from tools.replay.fast import Groups, TopicGroup
from tools.replay.read import ReadReport, decode_json

NUMERIC: dict[str, tuple[str, ...]] = {
    "pose": ("x", "y", "theta", "quality", "reflectors"),
    "truth": ("x", "y", "theta"),
    "cmd": ("v", "delta"),
    "feedback": ("v", "delta", "odometer"),
    "state": ("rho", "alpha", "theta_e"),
    "health": ("rx", "tx", "overruns"),
}
"""The numbers each topic's rows must have (and that are taken from them in one pass)."""
PARSE_ERRORS = (ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError)
"""What a payload of the right JSON shape but the wrong types raises below."""
MODELS = {spec.name: spec.model for spec in KEY_TABLE}
NUMBER_TYPES = frozenset({int, float})
CHECKED = frozenset({"goal_status", "estop", "params", "health", "vda5050"})
"""Topics of few rows whose every field is used: each row validated against its model, always."""


@dataclass
class Rows:
    """One topic of one truck: receive times (ns) and the payloads, in file order."""

    log_time: np.ndarray
    rows: list[dict[str, Any]]
    numbers: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.rows)

    def texts(self, name: str, default: str = "") -> list[str]:
        return list(map(str, map(dict.get, self.rows, repeat(name), repeat(default))))


@dataclass
class Truck:
    vehicle: str
    index: int
    topics: dict[str, Rows] = field(default_factory=dict)
    health: dict[str, Rows] = field(default_factory=dict)
    """Rows of ``health/<service>``, by service."""
    vda5050: dict[str, Rows] = field(default_factory=dict)
    """The VDA 5050 gateway's MQTT traffic of this truck (``vda5050/<topic>``), by VDA 5050 topic."""

    def get(self, name: str) -> Rows | None:
        return self.topics.get(name)


@dataclass
class Fleet:
    trucks: dict[str, Truck] = field(default_factory=dict)
    """By vehicle id; ``_`` holds the fleet-wide services' health."""

    def vehicles(self) -> list[str]:
        return sorted(v for v in self.trucks if v != "_")


def parse_all(payloads: list[bytes]) -> list[dict[str, Any] | None]:
    """Every payload as a JSON object, in one parse when they all are (``None`` for those that are not)."""
    try:
        rows = pydantic_core.from_json(b"[" + b",".join(payloads) + b"]")  # jiter: ~1.8x the stdlib here
        if len(rows) == len(payloads) and set(map(type, rows)) == {dict}:
            return rows  # type: ignore[no-any-return]
    except ValueError:
        pass
    return [decode_json(p) for p in payloads]


def validated(name: str, rows: list[dict[str, Any] | None]) -> tuple[list[dict[str, Any] | None], int]:
    """``rows`` with every one that is not a valid message of its topic replaced by ``None``, and how many."""
    model = MODELS.get(name)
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


def _numbers(rows: list[dict[str, Any]], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Each named field of every row as float64, one C-level pass per field (raises on a row that lacks it or
    holds something that is not a number: a bool, a string, null)."""
    out: dict[str, np.ndarray] = {}
    for name in names:
        values = list(map(itemgetter(name), rows))
        if not set(map(type, values)) <= NUMBER_TYPES:
            raise TypeError(f"{name}: not a number in every row")
        out[name] = np.fromiter(values, dtype=np.float64, count=len(values))
    return out


def _rows(name: str, log_time: list[int], parsed: list[dict[str, Any] | None]) -> Rows:
    """The valid rows of one topic as ``Rows`` (raises one of ``PARSE_ERRORS`` on a row of the wrong types)."""
    if set(map(type, parsed)) <= {dict}:
        rows: list[dict[str, Any]] = parsed  # type: ignore[assignment]
        times = np.asarray(log_time, dtype=np.int64)
    else:
        keep = [i for i, r in enumerate(parsed) if r is not None]
        rows = [parsed[i] for i in keep]  # type: ignore[misc]
        times = np.asarray([log_time[i] for i in keep], dtype=np.int64)
    out = Rows(times, rows)
    out.numbers = _numbers(rows, NUMERIC.get(name, ()))
    return out


def _window(group: TopicGroup, first: int, start: float | None, end: float | None) -> list[int] | None:
    if start is None and end is None:
        return None
    lo = first + int((start or 0.0) * 1e9)
    hi = first + int(end * 1e9) if end is not None else None
    return [i for i, t in enumerate(group.log_time) if t >= lo and (hi is None or t <= hi)]


@contextmanager
def gc_paused() -> Iterator[None]:
    """The cyclic garbage collector paused: parsing builds hundreds of thousands of dicts (no cycles among them),
    and the collections their allocations set off scan the whole growing heap, again and again (half the time of
    a conversion, measured)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def collect(
    groups: Groups,
    root: str = "fleet",
    start: float | None = None,
    end: float | None = None,
    report: ReadReport | None = None,
) -> Fleet:
    """Per truck, each topic's valid rows (``start``/``end``: seconds from the first message)."""
    with gc_paused():
        return _collect(groups, root, start, end, report)


def _collect(groups: Groups, root: str, start: float | None, end: float | None, report: ReadReport | None) -> Fleet:
    fleet = Fleet()
    first = min((g.log_time[0] for g in groups.values() if g.log_time), default=0)
    for topic, group in sorted(groups.items()):
        found = match_key(topic, root)
        if found is None or not group.data:
            continue
        keep = _window(group, first, start, end)
        log_time = group.log_time if keep is None else [group.log_time[i] for i in keep]
        data = group.data if keep is None else [group.data[i] for i in keep]
        if not data:
            continue
        name = found.spec.name
        parsed = parse_all(data)
        if name in CHECKED:
            parsed, _ = validated(name, parsed)
        try:
            rows = _rows(name, log_time, parsed)
        except PARSE_ERRORS:
            parsed, _ = validated(name, parsed)
            rows = _rows(name, log_time, parsed)
        if report is not None:
            report.unusable += len(data) - len(rows)
        truck = fleet.trucks.get(found.vehicle)
        if truck is None:
            truck = fleet.trucks[found.vehicle] = Truck(found.vehicle, len(fleet.trucks))
        if name == "health" and found.service is not None:
            truck.health[found.service] = rows
        elif name == "vda5050" and found.service is not None:
            truck.vda5050[found.service] = rows
        else:
            truck.topics[name] = rows
    for index, vehicle in enumerate(fleet.vehicles()):
        fleet.trucks[vehicle].index = index
    return fleet
