"""The dispatcher's mission bookkeeping as pure state (no bus: a stand-in runtime that only counts)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from schemas import (
    ControllerState,
    Goal,
    GoalCancel,
    GoalReply,
    GoalStatus,
    Mission,
    MissionStep,
    Pose2D,
    decode,
    now_ns,
)
from services.common.health import HealthTracker
from services.dispatcher.fleet import MissionRun
from services.dispatcher.service import DispatcherService, reply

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


class Site:
    """A dispatcher on a stand-in runtime whose goals and cancels are recorded, not sent, and a settable clock."""

    def __init__(self, trucks: tuple[str, ...] = (TRUCK,)) -> None:
        self.now = 100.0
        runtime: Any = SimpleNamespace(root="fleet", health=HealthTracker("dispatcher", "_"))
        self.dispatcher = DispatcherService(runtime, clock=lambda: self.now)
        self.sent: list[Goal] = []
        self.canceled: list[tuple[str, str | None]] = []
        self.dispatcher._forward = self.forward  # type: ignore[method-assign]
        self.dispatcher._query = self.query  # type: ignore[method-assign]
        for truck in trucks:
            self.link(truck, True)
            self.dispatcher.on_pose(
                Pose2D(stamp=now_ns(), x=0.0, y=0.0, theta=0.0, quality=100, reflectors=9, source="sim"),
                f"fleet/{truck}/pose",
            )

    def forward(self, goal: Goal) -> bytes:
        self.sent.append(goal)
        info = self.dispatcher.fleet.get(goal.vehicle)
        info.goal_id, info.goal_state = goal.goal_id, "accepted"
        return reply(True, "accepted", vehicle=goal.vehicle, goal_id=goal.goal_id)

    def query(self, key: str, payload: bytes, model: type[GoalReply], timeout: float) -> GoalReply:
        cancel = decode(GoalCancel, payload)
        assert isinstance(cancel, GoalCancel)
        self.canceled.append((key.split("/")[1], cancel.goal_id))
        return GoalReply(stamp=now_ns(), goal_id=cancel.goal_id or "none", accepted=True, reason="canceled")

    def link(self, truck: str, up: bool) -> None:
        """Every onboard service's token put (or deleted), as liveliness reports a truck's return (or loss)."""
        for service in ("localisation", "controller", "plc"):
            kind = "SampleKind.PUT" if up else "SampleKind.DELETE"
            self.dispatcher.on_alive(SimpleNamespace(key_expr=f"fleet/{truck}/alive/{service}", kind=kind))

    def state(self, truck: str, goal_id: str | None) -> None:
        message = ControllerState(
            stamp=now_ns(), vehicle=truck, rho=1.0, phi=0.0, alpha=0.0, theta_e=0.0, V_g=0.0, V_l=0.0, v=0.0,
            delta=0.0, mode="global", goal_id=goal_id,
        )  # fmt: skip
        self.dispatcher.on_state(message, f"fleet/{truck}/state")

    def status(self, truck: str, goal_id: str, state: str) -> None:
        message = GoalStatus(stamp=now_ns(), vehicle=truck, goal_id=goal_id, state=state)  # type: ignore[arg-type]
        self.dispatcher.on_goal_status(message, f"fleet/{truck}/goal/status")

    def run(self, seconds: float) -> None:
        end = self.now + seconds
        while self.now < end:
            self.now += 0.1
            self.dispatcher.tick()


def two_steps(reassign: bool) -> bytes:
    steps = [MissionStep(x=1.0, y=0.0, theta=0.0, dwell=1.0), MissionStep(x=2.0, y=0.0, theta=0.0)]
    return Mission(stamp=now_ns(), mission_id="m1", vehicle=TRUCK, steps=steps, reassign=reassign).to_json()


def test_a_mission_pauses_while_its_truck_is_offline_and_goes_on_when_it_is_back() -> None:
    site = Site()
    site.dispatcher.handle_mission(two_steps(reassign=False))
    assert [g.goal_id for g in site.sent] == ["m1.0"]
    site.status(TRUCK, "m1.0", "active")
    site.link(TRUCK, False)
    run = site.dispatcher.fleet.get(TRUCK).mission
    assert run is not None and run.paused_since is not None, "paused, not dropped"
    assert "mission m1 paused at step 0" in site.dispatcher.fleet.get(TRUCK).last_fault
    site.run(5.0)
    assert [g.goal_id for g in site.sent] == ["m1.0"], "nothing sent to an offline truck"
    site.link(TRUCK, True)
    site.state(TRUCK, "m1.0")  # it still has the step's goal: it drove on, or waited behind the rack
    site.status(TRUCK, "m1.0", "succeeded")  # how it ended, repeated on hearing the fleet again
    site.run(3.0)
    assert [g.goal_id for g in site.sent] == ["m1.0", "m1.1"], "the next step after the dwell, none skipped or resent"


def test_a_step_the_truck_lost_while_offline_is_sent_again_under_its_own_id() -> None:
    site = Site()
    site.dispatcher.handle_mission(two_steps(reassign=False))
    site.link(TRUCK, False)
    site.link(TRUCK, True)
    site.state(TRUCK, None)  # its controller restarted: no goal
    site.run(1.0)
    assert [g.goal_id for g in site.sent] == ["m1.0"], "the truck is given time to say what it has"
    site.run(1.5)
    assert [g.goal_id for g in site.sent] == ["m1.0", "m1.0"]


def test_a_mission_handed_on_is_canceled_on_the_truck_that_comes_back_still_holding_it() -> None:
    site = Site((TRUCK, "forklift-2"))
    site.dispatcher.handle_mission(two_steps(reassign=True))
    site.link(TRUCK, False)
    assert [(g.vehicle, g.goal_id) for g in site.sent] == [(TRUCK, "m1.0"), ("forklift-2", "m1.0")]
    assert site.dispatcher.fleet.get(TRUCK).mission is None
    site.link(TRUCK, True)
    site.run(0.5)
    assert site.canceled == [], "not before its controller has said what it holds"
    site.state(TRUCK, "m1.0")
    site.run(0.2)
    assert site.canceled == [(TRUCK, "m1.0")]
