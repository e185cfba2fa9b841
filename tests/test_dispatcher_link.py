"""The dispatcher and a truck it cannot always reach: a stand-in truck (its liveliness tokens and goal queryable
in a test session) and the real dispatcher process on a real router."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

from schemas import DispatchReply, FleetHeartbeat, FleetStatus, Goal, GoalReply, GoalStatus, Pose2D, decode, now_ns
from services.dispatcher.service import FORWARD_TIMEOUT
from tests.conftest import Process, wait_for

TRUCK = "forklift-1"


def test_a_goal_forwarded_to_a_truck_expires_when_the_dispatcher_stops_waiting(
    router: str, spawn: Callable[..., Process], zsession: Any
) -> None:
    received: list[Goal] = []
    held: list[Any] = []
    answer = threading.Event()  # the stand-in answers only when told: first it is "behind a rack"
    slow = [0.0]  # s it then takes to answer (a truck on a slow link)

    def on_goal(query: Any) -> None:
        goal = decode(Goal, query.payload.to_bytes())
        received.append(goal)
        if answer.is_set():
            reply = GoalReply(stamp=now_ns(), goal_id=goal.goal_id, accepted=True).to_json()
            threading.Timer(slow[0], lambda: query.reply(query.key_expr, reply)).start()
        else:
            held.append(query)  # unanswered, and kept: the dispatcher waits for its timeout

    tokens = [
        zsession.liveliness().declare_token(f"fleet/{TRUCK}/alive/{s}") for s in ("localisation", "controller", "plc")
    ]
    queryable = zsession.declare_queryable(f"fleet/{TRUCK}/goal", on_goal)
    beats: list[int] = []

    def on_beat(sample: Any) -> None:
        beats.append(decode(FleetHeartbeat, sample.payload.to_bytes()).seq)

    heartbeat = zsession.declare_subscriber("fleet/_/heartbeat", on_beat)
    spawn("dispatcher", "--connect", router)

    def status() -> FleetStatus | None:
        replies = [r for r in zsession.get("fleet/_/dispatcher/status", timeout=2.0) if r.ok is not None]
        return decode(FleetStatus, replies[0].ok.payload.to_bytes()) if replies else None

    wait_for(
        lambda: (s := status()) is not None and any(v.vehicle == TRUCK and v.online for v in s.vehicles), 20, "online"
    )
    goal = Goal(stamp=now_ns(), goal_id="late-1", vehicle=TRUCK, x=1.0, y=0.0, theta=0.0, max_age=30.0)
    replies = [r for r in zsession.get("fleet/_/dispatcher/goal", payload=goal.to_json(), timeout=10.0) if r.ok]
    refused = decode(DispatchReply, replies[0].ok.payload.to_bytes())
    assert not refused.accepted and "will not act on it later" in refused.reason, refused
    # What reached the truck may be acted on only while the dispatcher waited: its age allowance ends then.
    forwarded = received[0]
    assert forwarded.stamp == goal.stamp and forwarded.max_age <= FORWARD_TIMEOUT + 0.5, forwarded
    answer.set()
    goal = goal.model_copy(update={"goal_id": "late-2", "stamp": now_ns()})
    replies = [r for r in zsession.get("fleet/_/dispatcher/goal", payload=goal.to_json(), timeout=10.0) if r.ok]
    assert decode(DispatchReply, replies[0].ok.payload.to_bytes()).accepted

    # A truck that takes 3 s to answer (TCP resends on 64 kbit/s Wi-Fi): the dispatcher waits as long as its
    # sender does, less the time its own reply needs; a sender that waits 2 s is told the truck did not answer.
    slow[0] = 3.0
    for goal_id, max_age, accepted in (("slow-1", 5.0, True), ("slow-2", 2.0, False)):
        goal = goal.model_copy(update={"goal_id": goal_id, "stamp": now_ns(), "max_age": max_age})
        replies = [r for r in zsession.get("fleet/_/dispatcher/goal", payload=goal.to_json(), timeout=10.0) if r.ok]
        answered = decode(DispatchReply, replies[0].ok.payload.to_bytes())
        assert answered.accepted == accepted, answered
    assert "did not answer within 1.5 s" in answered.reason, answered
    assert received[-1].max_age <= 2.0, "what reached the truck expires when the dispatcher stops waiting"
    time.sleep(2.0)  # slow-2's late answer comes and goes
    slow[0] = 0.0

    # A pose that took 5 s to arrive (a slow link): the fleet's view says how old it is by its stamp.
    late = now_ns() - 5_000_000_000
    pose = Pose2D(stamp=late, x=1.0, y=2.0, theta=0.0, quality=90, reflectors=5, source="nav200")
    zsession.put(f"fleet/{TRUCK}/pose", pose.to_json())
    wait_for(lambda: (s := status()) is not None and s.vehicles[0].pose_stamp == late, 10, "the late pose")
    view = status()
    assert view is not None and view.vehicles[0].pose_age is not None and view.vehicles[0].pose_age < 2.0

    # The truck drops off: marked offline with the reason and the time, its goal left as the truck last said.
    before = now_ns()
    tokens[2].undeclare()
    wait_for(lambda: (s := status()) is not None and not s.vehicles[0].online, 10, "offline")
    view = status()
    assert view is not None
    truck = view.vehicles[0]
    assert truck.offline_reason == "plc lost" and truck.since is not None and truck.since >= before, truck
    assert truck.goal_id == "slow-1" and truck.goal_state == "accepted", "nobody decides the truck's goal for it"
    assert len(set(beats)) >= 5 and beats == sorted(beats), "the dispatcher beats the fleet heartbeat"
    queryable.undeclare()
    heartbeat.undeclare()


def test_the_heartbeat_beats_on_while_a_queued_goal_waits_for_a_silent_truck(
    router: str, spawn: Callable[..., Process], zsession: Any
) -> None:
    """A queued goal is sent when the truck's goal ends; the truck does not answer (its link is dying). Waiting
    for it (up to the forward timeout) must not stop the heartbeat, or every truck of the fleet would stop."""
    silent = threading.Event()
    held: list[Any] = []

    def on_goal(query: Any) -> None:
        goal = decode(Goal, query.payload.to_bytes())
        if silent.is_set():
            held.append(query)
            return
        query.reply(query.key_expr, GoalReply(stamp=now_ns(), goal_id=goal.goal_id, accepted=True).to_json())

    tokens = [
        zsession.liveliness().declare_token(f"fleet/{TRUCK}/alive/{s}") for s in ("localisation", "controller", "plc")
    ]
    queryable = zsession.declare_queryable(f"fleet/{TRUCK}/goal", on_goal)
    beats: list[float] = []
    heartbeat = zsession.declare_subscriber("fleet/_/heartbeat", lambda sample: beats.append(time.monotonic()))
    spawn("dispatcher", "--connect", router)
    wait_for(lambda: len(beats) >= 3, 20, "heartbeats")

    def dispatch(goal_id: str, queue: str) -> DispatchReply:
        goal = Goal(stamp=now_ns(), goal_id=goal_id, vehicle=TRUCK, x=1.0, y=0.0, theta=0.0, queue=queue)  # type: ignore[arg-type]
        replies = [r for r in zsession.get("fleet/_/dispatcher/goal", payload=goal.to_json(), timeout=10.0) if r.ok]
        return decode(DispatchReply, replies[0].ok.payload.to_bytes())

    wait_for(lambda: dispatch("first", "replace").accepted, 20, "the first goal accepted")
    assert "queued" in dispatch("second", "enqueue").reason
    silent.set()
    began = time.monotonic()
    done = GoalStatus(stamp=now_ns(), vehicle=TRUCK, goal_id="first", state="succeeded")
    zsession.put(f"fleet/{TRUCK}/goal/status", done.to_json())
    wait_for(lambda: held, 10, "the queued goal sent to the silent truck")
    time.sleep(FORWARD_TIMEOUT + 0.5)
    gaps = [b - a for a, b in itertools.pairwise([began, *(t for t in beats if t >= began), time.monotonic()])]
    assert max(gaps) < 1.0, f"the heartbeat paused {max(gaps):.2f} s"
    queryable.undeclare()
    heartbeat.undeclare()
    for token in tokens:
        token.undeclare()
