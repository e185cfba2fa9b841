"""The dispatcher's mission bookkeeping as pure state (no bus: a stand-in runtime that only counts)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from schemas import GoalStatus, Mission, MissionStep, now_ns
from services.common.health import HealthTracker
from services.dispatcher.fleet import MissionRun
from services.dispatcher.service import DispatcherService

TRUCK = "forklift-1"


def test_a_success_said_again_after_a_silence_neither_fails_the_mission_nor_restarts_its_dwell() -> None:
    now = [100.0]
    runtime: Any = SimpleNamespace(root="fleet", health=HealthTracker("dispatcher", "_"))
    dispatcher = DispatcherService(runtime, clock=lambda: now[0])
    for service in ("localisation", "controller", "plc"):
        dispatcher.fleet.on_alive(TRUCK, service, True)
    steps = [MissionStep(x=1.0, y=0.0, theta=0.0, dwell=5.0), MissionStep(x=2.0, y=0.0, theta=0.0)]
    run = MissionRun(Mission(stamp=now_ns(), mission_id="m1", vehicle=TRUCK, steps=steps))
    dispatcher.fleet.get(TRUCK).mission = run
    succeeded = GoalStatus(stamp=now_ns(), vehicle=TRUCK, goal_id=run.goal_id(), state="succeeded")
    dispatcher.on_goal_status(succeeded, f"fleet/{TRUCK}/goal/status")
    assert run.dwell_until == 105.0
    now[0] = 103.0  # the controller repeats the status when it hears the fleet again
    dispatcher.on_goal_status(succeeded, f"fleet/{TRUCK}/goal/status")
    assert dispatcher.fleet.get(TRUCK).mission is run, "the mission goes on"
    assert run.dwell_until == 105.0, "its dwell is not started again"
