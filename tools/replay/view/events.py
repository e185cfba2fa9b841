"""What changed on a truck, as log lines: goal steps (with the error at the end), mode switches with their
reasons, e-stop holds engaged and released, PLC faults raised and cleared. Repeats are not changes: an idle truck
(the controller saying "idle" at every pose, the dispatcher repeating a hold four times a second) logs nothing.
"""

from __future__ import annotations

import math
from itertools import compress, count, repeat
from operator import ne
from typing import Any

from tools.replay.read import decode_json
from tools.replay.view.collect import Rows, Truck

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
    return out + vda5050_events(truck)


def _payloads(rows: Rows) -> list[tuple[int, dict[str, Any]]]:
    """The MQTT payloads of one VDA 5050 topic that are JSON objects, with their receive times."""
    out = []
    for t, text in zip(rows.log_time, rows.texts("payload"), strict=True):
        data = decode_json(text.encode())
        if data is not None:
            out.append((int(t), data))
    return out


def vda5050_events(truck: Truck) -> list[Event]:
    """What a master control asked of the truck and what the gateway answered: orders and instant actions in,
    connection changes, and the state's changes (order, last node, driving, paused, errors) out."""
    v, out = truck.vehicle, []
    for t, data in _payloads(truck.vda5050["order"]) if "order" in truck.vda5050 else []:
        nodes = [str(n.get("nodeId")) for n in data.get("nodes", []) if isinstance(n, dict)]
        text = f"{v}: VDA 5050 order {data.get('orderId')}/{data.get('orderUpdateId')}: {' → '.join(nodes[:8])}"
        out.append((t, text, "INFO"))
    for t, data in _payloads(truck.vda5050["instantActions"]) if "instantActions" in truck.vda5050 else []:
        actions = data.get("actions", data.get("instantActions", []))
        kinds = [str(a.get("actionType")) for a in actions if isinstance(a, dict)] if isinstance(actions, list) else []
        out.append((t, f"{v}: VDA 5050 instant actions: {', '.join(kinds) or '(none)'}", "INFO"))
    for t, data in _payloads(truck.vda5050["connection"]) if "connection" in truck.vda5050 else []:
        state = str(data.get("connectionState"))
        out.append((t, f"{v}: VDA 5050 connection {state}", "INFO" if state == "ONLINE" else "WARN"))
    states = _payloads(truck.vda5050["state"]) if "state" in truck.vda5050 else []
    keys = [_state_key(data) for _, data in states]
    for i in changes(keys):
        order, last, driving, paused, errors = keys[i]
        text = f"{v}: VDA 5050 state: order {order or '-'}, last node {last or '-'}"
        text += ", driving" if driving else ", standing" + (", paused" if paused else "")
        out.append((states[i][0], text, "DEBUG"))
        before = set(keys[i - 1][4]) if i else set()
        for kind, description in errors:
            if (kind, description) not in before:
                out.append((states[i][0], f"{v}: VDA 5050 error {kind}: {description}", "WARN"))
    return out


def _state_key(data: dict[str, Any]) -> tuple[Any, ...]:
    found = data.get("errors")
    errors: list[Any] = found if isinstance(found, list) else []
    pairs = tuple((str(e.get("errorType")), str(e.get("errorDescription", ""))) for e in errors if isinstance(e, dict))
    return data.get("orderId"), data.get("lastNodeId"), bool(data.get("driving")), bool(data.get("paused")), pairs
