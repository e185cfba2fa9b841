"""A recording made ready for Foxglove: every forkfleet channel as it was, plus channels of Foxglove's own message
types (JSON encoding, Foxglove's JSON Schemas, ``foxglove_schemas/``), so that Foxglove's 3-D panel shows the fleet:

- ``foxglove/tf`` (``foxglove.FrameTransforms``): ``map`` → ``<vehicle>`` at every pose, and ``<vehicle>`` →
  ``<vehicle>/steer_wheel`` (the rear wheel, turned by the measured steering angle) at every PLC feedback;
- ``foxglove/<vehicle>/scene`` (``foxglove.SceneUpdate``): the truck's footprint, forks and label in its own frame
  (sent once, locked to the frame), and its goal in ``map`` with the position tolerance as a ring and the heading
  as an arrow, coloured by outcome at every goal status;
- ``foxglove/<vehicle>/pose`` (``foxglove.PoseInFrame``): the NAV200 pose in ``map``.

Payloads are validated against forkfleet's models before anything is derived from them (a recording is not
trusted input); the ones that fail are copied, not used.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from mcap.writer import Writer

from schemas import ActuatorFeedback, GoalStatus, MessageRejected, Pose2D, decode
from schemas.keys import match_key
from services.recorder.writer import MESSAGE_ENCODING, SCHEMA_ENCODING, RecordingWriter
from tools.replay.read import ReadReport, read_files
from tools.replay.view.events import goal_pose
from tools.replay.view.scene import GOAL_COLOURS, Footprint, truck_colour

SCHEMAS = Path(__file__).with_name("foxglove_schemas")
FOXGLOVE_TYPES = ("FrameTransforms", "SceneUpdate", "PoseInFrame")


@cache
def schema_of(name: str) -> dict[str, Any]:
    """Foxglove's JSON Schema of ``foxglove.<name>``."""
    data: dict[str, Any] = json.loads((SCHEMAS / f"{name}.json").read_text())
    return data


def time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def vec(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def yaw(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)}


def colour(rgb: tuple[int, int, int], alpha: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0] / 255, "g": rgb[1] / 255, "b": rgb[2] / 255, "a": alpha}


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, theta: float = 0.0) -> dict[str, Any]:
    return {"position": vec(x, y, z), "orientation": yaw(theta)}


def transform(stamp: int, parent: str, child: str, x: float, y: float, z: float, theta: float) -> dict[str, Any]:
    return {
        "timestamp": time(stamp),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vec(x, y, z),
        "rotation": yaw(theta),
    }


def entity(stamp: int, frame: str, entity_id: str, **parts: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` with every list it must carry (empty unless given)."""
    lists = ("metadata", "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
    return {
        "timestamp": time(stamp),
        "frame_id": frame,
        "id": entity_id,
        "lifetime": time(0),
        "frame_locked": frame != "map",
        **{name: parts.get(name, []) for name in lists},
    }


def footprint_entity(vehicle: str, index: int, stamp: int, fp: Footprint) -> dict[str, Any]:
    (cx, cy, cz), (hx, hy, hz) = fp.body()
    forks, (fx, fy, fz) = fp.forks()
    rgb = truck_colour(index)
    cubes = [{"pose": pose(cx, cy, cz), "size": vec(2 * hx, 2 * hy, 2 * hz), "color": colour(rgb)}]
    cubes += [{"pose": pose(x, y, z), "size": vec(2 * fx, 2 * fy, 2 * fz), "color": colour(rgb)} for x, y, z in forks]
    text = {
        "pose": pose(cx, cy, 0.8),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": colour((20, 20, 20)),
        "text": vehicle,
    }
    return entity(stamp, vehicle, f"{vehicle}/footprint", cubes=cubes, texts=[text])


def wheel_entity(vehicle: str, stamp: int, fp: Footprint) -> dict[str, Any]:
    wx, wy, wz = fp.wheel_half_size()
    cube = {"pose": pose(), "size": vec(2 * wx, 2 * wy, 2 * wz), "color": colour((35, 35, 35))}
    return entity(stamp, f"{vehicle}/steer_wheel", f"{vehicle}/steer_wheel", cubes=[cube])


def goal_entity(vehicle: str, stamp: int, goal: dict[str, Any], state: str) -> dict[str, Any]:
    x, y, theta = float(goal["goal_x"]), float(goal["goal_y"]), float(goal["goal_theta"])
    radius = float(goal.get("tolerance_position") or 0.05)
    rgb = GOAL_COLOURS.get(state, GOAL_COLOURS["active"])
    ring = [
        vec(x + radius * math.cos(a), y + radius * math.sin(a), 0.6) for a in (2 * math.pi * k / 48 for k in range(48))
    ]
    line = {
        "type": 1,
        "pose": pose(),
        "thickness": 0.03,
        "scale_invariant": False,
        "points": ring,
        "color": colour(rgb),
        "colors": [],
        "indices": [],
    }
    arrow = {
        "pose": pose(x, y, 0.6, theta),
        "shaft_length": 0.6,
        "shaft_diameter": 0.04,
        "head_length": 0.2,
        "head_diameter": 0.12,
        "color": colour(rgb),
    }
    text = {
        "pose": pose(x, y - radius - 0.4, 0.6),
        "billboard": True,
        "font_size": 12.0,
        "scale_invariant": True,
        "color": colour(rgb),
        "text": f"{goal.get('goal_id')} {state}",
    }
    return entity(stamp, "map", f"{vehicle}/goal", lines=[line], arrows=[arrow], texts=[text])


@dataclass
class FoxgloveExport:
    """Writes derived Foxglove messages beside the copied ones, channels registered when first used."""

    writer: Writer
    footprint: Footprint = field(default_factory=Footprint)
    channels: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, int] = field(default_factory=dict)
    vehicles: dict[str, int] = field(default_factory=dict)
    goals: dict[str, dict[str, Any]] = field(default_factory=dict)
    written: int = 0

    def put(self, topic: str, kind: str, message: dict[str, Any], log_time: int, stamp: int) -> None:
        if kind not in self.schemas:
            data = json.dumps(schema_of(kind)).encode()
            self.schemas[kind] = self.writer.register_schema(f"foxglove.{kind}", SCHEMA_ENCODING, data)
        if topic not in self.channels:
            self.channels[topic] = self.writer.register_channel(topic, MESSAGE_ENCODING, self.schemas[kind])
        self.writer.add_message(
            self.channels[topic], log_time=log_time, publish_time=stamp, data=json.dumps(message).encode()
        )
        self.written += 1

    def derive(self, topic: str, data: bytes, log_time: int, root: str) -> None:
        """The Foxglove messages one forkfleet message gives (none for a message that is not valid)."""
        found = match_key(topic, root)
        if found is None or found.vehicle == "_" or found.spec.name not in ("pose", "feedback", "goal_status"):
            return
        v = found.vehicle
        try:
            message = decode(found.spec.model, data)  # type: ignore[arg-type]
        except MessageRejected:
            return
        if v not in self.vehicles:
            self.vehicles[v] = len(self.vehicles)
            stamp = int(getattr(message, "stamp", log_time))
            update = {
                "deletions": [],
                "entities": [
                    footprint_entity(v, self.vehicles[v], stamp, self.footprint),
                    wheel_entity(v, stamp, self.footprint),
                ],
            }
            self.put(f"foxglove/{v}/scene", "SceneUpdate", update, log_time, stamp)
        if isinstance(message, Pose2D):
            tf = transform(message.stamp, "map", v, message.x, message.y, 0.0, message.theta)
            self.put("foxglove/tf", "FrameTransforms", {"transforms": [tf]}, log_time, message.stamp)
            in_frame = {
                "timestamp": time(message.stamp),
                "frame_id": "map",
                "pose": pose(message.x, message.y, 0.0, message.theta),
            }
            self.put(f"foxglove/{v}/pose", "PoseInFrame", in_frame, log_time, message.stamp)
        elif isinstance(message, ActuatorFeedback):
            tf = transform(
                message.stamp,
                v,
                f"{v}/steer_wheel",
                -self.footprint.wheelbase,
                0.0,
                self.footprint.wheel_height,
                message.delta,
            )
            self.put("foxglove/tf", "FrameTransforms", {"transforms": [tf]}, log_time, message.stamp)
        elif isinstance(message, GoalStatus):
            row = message.model_dump()
            if goal_pose(row) is not None:
                self.goals[f"{v}/{message.goal_id}"] = row
            goal = self.goals.get(f"{v}/{message.goal_id}")
            if goal is not None:
                update = {"deletions": [], "entities": [goal_entity(v, message.stamp, goal, message.state)]}
                self.put(f"foxglove/{v}/scene", "SceneUpdate", update, log_time, message.stamp)


def export(paths: Iterable[Path], out: Path, root: str = "fleet") -> tuple[ReadReport, int]:
    """Copy every message of ``paths`` into ``out`` and add the Foxglove channels; (read report, messages
    added)."""
    report = ReadReport()
    with out.open("wb") as stream:
        copy = RecordingWriter(stream, root=root)
        copy.metadata("forkfleet.foxglove", {"added": ", ".join(f"foxglove.{t}" for t in FOXGLOVE_TYPES)})
        fox = FoxgloveExport(copy.writer)
        for record in read_files(paths, report):
            copy.write(record.topic, record.data, record.log_time)
            fox.derive(record.topic, record.data, record.log_time, root)
        copy.finish()
    return report, fox.written
