"""What the stack benches time: the poses they publish (a ramp towards the goal, 2 mm a step), each drive
command tied to the pose it answers by its ``pose_stamp``, and the timings gathered.

A setpoint is timed when its Modbus frame reaches the PLC emulator; a command whose speed equals the one before
it changes no register and is counted as untimed rather than matched to an older frame.
"""

from __future__ import annotations

import json
import statistics
import threading
from dataclasses import dataclass
from typing import Any

from schemas import Pose2D, now_ns

CODES = 400


def code_at(k: int) -> int:
    """Where the k-th pose is, in steps of 2 mm from the goal: down and up a ramp of ``CODES`` (a sawtooth would
    jump 0.8 m, a pose the controller refuses as implausible), approaching first (a goal moving away for 30 s is
    aborted as stalled)."""
    phase = k % (2 * CODES)
    return 100 + CODES - 1 - (phase if phase < CODES else 2 * CODES - 1 - phase)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def pose_for(code: int) -> tuple[int, bytes]:
    """The stamp and payload of a pose 2 ``code`` mm behind the goal, on its axis and facing it."""
    rho = 2.0 * code / 1000.0
    pose = Pose2D(stamp=now_ns(), x=-rho, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200")
    return pose.stamp, pose.to_json()


UNCHANGED = -1
"""``CommandLog.setpoint`` of a command whose speed is the one before it: no register changes, nothing to time."""


class CommandLog:
    """Every drive command of ``names`` heard on the bus: which speed code (the register's raw value) answers
    which pose, by the command's ``pose_stamp``."""

    def __init__(self, session: Any, names: list[str]) -> None:
        self._lock = threading.Lock()
        self._codes: dict[str, dict[int, int]] = {name: {} for name in names}
        self._last: dict[str, int | None] = dict.fromkeys(names, None)
        self._subscriber = session.declare_subscriber("fleet/*/cmd", self._on_command)

    def _on_command(self, sample: Any) -> None:
        try:
            command = json.loads(sample.payload.to_bytes())
            vehicle, pose_stamp, code = command["vehicle"], int(command["pose_stamp"]), round(command["v"] * 1000)
        except (ValueError, KeyError, TypeError):
            return
        with self._lock:
            if vehicle not in self._codes or pose_stamp in self._codes[vehicle]:
                return  # another truck's, or a repeat for the same pose (the first is the one timed)
            raw = code & 0xFFFF
            self._codes[vehicle][pose_stamp] = UNCHANGED if raw == self._last[vehicle] else raw
            self._last[vehicle] = raw

    def setpoint(self, vehicle: str, pose_stamp: int) -> int | None:
        """The speed code the command answering this pose set, ``UNCHANGED``, or ``None`` without a command."""
        with self._lock:
            return self._codes[vehicle].get(pose_stamp)

    def close(self) -> None:
        self._subscriber.undeclare()


@dataclass
class Timings:
    """Latencies (s) of the poses timed, the baseline round trips beside them, the poses without a write
    (``missing``) and those whose setpoint changed nothing (``untimed``)."""

    latencies: list[float]
    baseline: list[float]
    missing: int
    untimed: int = 0

    def note(self, what: str) -> str:
        baseline = (
            f"; {len(self.baseline)} baseline round trips interleaved with them, median "
            f"{statistics.median(self.baseline) * 1e3:.2f} ms"
            if self.baseline
            else ""
        )
        return (
            f"{what}: {len(self.latencies)} poses timed, {self.missing} without a matching write, {self.untimed} "
            f"with the same speed as the pose before (untimed){baseline}"
        )
