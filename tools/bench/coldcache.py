"""How much this machine's caches forget between two poses: one controller step timed warm and after a pause.

``bench latency`` prints it beside its figures. The services sleep about 100 ms between poses (localisation's
10 Hz); on a shared virtual machine whatever else runs on the core evicts their code and data meanwhile, and
every step then runs from cold caches. Timing the same step after sleeping and after spinning for the same time
tells the two causes apart: if spinning is as slow as sleeping, it is not the CPU's idle state but other work
on the machine.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from schemas import Goal, Pose2D, now_ns
from services.controller.config import ControllerConfig
from services.controller.goals import GoalTracker


def controller_step() -> Callable[[], object]:
    """One truck's goal tracker with an active goal: a call is one pose's goal bookkeeping and control law."""
    tracker = GoalTracker(ControllerConfig(vehicle="probe-1"))
    tracker.submit(Goal(stamp=now_ns(), goal_id="probe", vehicle="probe-1", x=0.0, y=0.0, theta=0.0), now_ns())
    pose = Pose2D(stamp=now_ns(), x=-0.4, y=0.1, theta=0.05, quality=90, reflectors=6, source="nav200")
    return lambda: tracker.on_pose(pose, now_ns())


def step_cost(step: Callable[[], object], pause: float, spin: bool = False, samples: int = 30) -> float:
    """Median time of ``step`` (µs) right after ``pause`` seconds asleep (or spinning, with ``spin``)."""
    times = []
    for _ in range(samples):
        if spin:
            end = time.perf_counter() + pause
            while time.perf_counter() < end:
                pass
        else:
            time.sleep(pause)
        begin = time.perf_counter()
        step()
        times.append((time.perf_counter() - begin) * 1e6)
    return statistics.median(times)


def cache_note(pause: float = 0.1) -> str:
    step = controller_step()
    warm = step_cost(step, 0.0, samples=200)
    asleep = step_cost(step, pause)
    spinning = step_cost(step, pause, spin=True, samples=10)
    ms = pause * 1e3
    return (
        f"this machine's caches: one controller step (goal tracker and law) takes {warm:.0f} µs in a loop, "
        f"{asleep:.0f} µs after {ms:.0f} ms asleep ({asleep / warm:.1f}×) and {spinning:.0f} µs after {ms:.0f} ms "
        "spinning (the services sleep about that long between poses)"
    )
