"""What changed on a truck, as log lines: goal steps (with the error at the end), mode switches with their
reasons, e-stop holds engaged and released, PLC faults raised and cleared. Repeats are not changes: an idle truck
(the controller saying "idle" at every pose, the dispatcher repeating a hold four times a second) logs nothing.
"""

from __future__ import annotations

import math
from itertools import compress, count, repeat
from operator import ne
from typing import Any

from tools.replay.view.collect import Truck

Event = tuple[int, str, str]
"""(receive time ns, text, level)."""


def changes(values: list[Any]) -> list[int]:
    """Indexes of the values that differ from the one before (the first one included)."""
    if not values:
        return []
    return [0, *compress(count(1), map(ne, values[1:], values))]  # C-level: a conversion compares every row


def column(rows: list[dict[str, Any]], name: str) -> list[Any]:
    """``row.get(name)`` of every row, in one C-level pass."""
    return list(map(dict.get, rows, repeat(name)))


def plc_keys(rows: list[dict[str, Any]]) -> list[tuple[Any, Any, Any]]:
    """What ``plc_state`` depends on, per row (compared as is, so only a change costs a sentence)."""
    return list(zip(column(rows, "estop_holds"), column(rows, "faults"), column(rows, "setpoint_reason"), strict=True))


def plc_state(row: dict[str, Any]) -> str:
    """What the PLC is doing, in a word or two: its e-stop holds, its faults, or why its setpoint is what it is."""
    holds = row.get("estop_holds") or []
    if holds:
        return "e-stop: " + ", ".join(map(str, holds))
    faults = [str(f) for f in row.get("faults") or [] if f != "setpoint_limited"]
    if faults:
        return "fault: " + ", ".join(faults)
    reason = str(row.get("setpoint_reason", ""))
    return "driving" if reason == "command" else reason.replace("_", " ")


def goal_pose(row: dict[str, Any]) -> tuple[float, float, float] | None:
    """The goal a status names, if it names all of x, y and heading (a status may name none or only some)."""
    values = [row.get(k) for k in ("goal_x", "goal_y", "goal_theta")]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return None
    return float(values[0]), float(values[1]), float(values[2])  # type: ignore[arg-type]


def goal_text(vehicle: str, row: dict[str, Any]) -> tuple[str, str]:
    state = str(row.get("state"))
    text = f"{vehicle}: goal {row.get('goal_id')} {state}"
    pose = goal_pose(row)
    if pose is not None and state in ("accepted", "active"):
        text += f" ({pose[0]:.2f}, {pose[1]:.2f}, {math.degrees(pose[2]):.0f}°)"
    if row.get("reason"):
        text += f": {row['reason']}"
    if row.get("error_position") is not None:
        heading = math.degrees(float(row.get("error_heading") or 0.0))
        text += f" — error {float(row['error_position']):.3f} m, {heading:+.2f}°"
    level = {"aborted": "WARN", "canceled": "WARN", "succeeded": "INFO"}.get(state, "DEBUG")
    return text, level


def truck_events(truck: Truck) -> list[Event]:
    v = truck.vehicle
    out: list[Event] = []
    goals = truck.get("goal_status")
    if goals is not None:
        for t, row in zip(goals.log_time, goals.rows, strict=True):
            out.append((int(t), *goal_text(v, row)))
    state = truck.get("state")
    if state is not None:
        pairs = list(zip(state.texts("mode"), state.texts("reason"), strict=True))
        for i in changes(pairs)[1:]:
            (mode, reason), (last_mode, last_reason) = pairs[i], pairs[i - 1]
            t = int(state.log_time[i])
            if reason and reason != last_reason:
                out.append((t, f"{v}: {reason} (mode {mode})", "INFO"))
            elif mode != last_mode:
                out.append((t, f"{v}: mode {last_mode} → {mode}", "INFO"))
    estop = truck.get("estop")
    if estop is not None:
        held: set[str] = set()
        for t, row in zip(estop.log_time, estop.rows, strict=True):
            source, engaged = str(row.get("source")), bool(row.get("engaged"))
            if engaged != (source in held):
                (held.add if engaged else held.discard)(source)
                word = "engaged" if engaged else "released"
                reason = f": {row['reason']}" if row.get("reason") else ""
                out.append((int(t), f"{v}: e-stop {word} by {source}{reason}", "WARN"))
    feedback = truck.get("feedback")
    if feedback is not None and len(feedback):
        faults = [f if isinstance(f, list) else [] for f in column(feedback.rows, "faults")]
        for i in changes(faults):
            if i == 0 and not faults[0]:
                continue  # no faults at the start: nothing happened
            raised = sorted(map(str, faults[i]))
            text = f"{v}: PLC " + (f"faults: {', '.join(raised)}" if raised else "faults cleared")
            out.append((int(feedback.log_time[i]), text, "WARN" if raised else "INFO"))
    return out
