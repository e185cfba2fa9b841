"""The VDA 5050 gateway end to end: the real stack (`forkfleet up --vda5050`: router, simulator, one truck's
services, dispatcher, an amqtt broker process, the gateway, the recorder), driven by an independent master control
(vda-5050-lib under node) over MQTT, with every message the gateway publishes checked against the standard's JSON
schemas and the truck's arrival measured on the simulator's truth."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from schemas import Pose2D, decode
from schemas.keys import TRUTH
from services.common.zenoh_config import client_config, free_port, free_port_block
from tests.conftest import REPO, Process, wait_for
from tests.vda5050_harness import (
    Listener,
    NodeMaster,
    needs_master,
    needs_schemas,
    node,
    order,
    schema_errors,
)

pytestmark = [needs_master, needs_schemas, pytest.mark.timeout(300)]
VEHICLE = "forklift-1"
PREFIX = f"uagv/v2/forkfleet/{VEHICLE}/"


class Stack:
    """`forkfleet up --vda5050` with one truck at the origin, recorded; a Zenoh session sees its truth."""

    def __init__(self, folder: Path) -> None:
        import zenoh

        self.folder = folder
        self.router = f"tcp/127.0.0.1:{free_port()}"
        self.mqtt = free_port()
        scenario = folder / "scenario.json"
        scenario.write_text(json.dumps({"vehicles": [{"vehicle": VEHICLE, "start": [0, 0, 0]}]}))
        site = folder / "site.json"
        site.write_text(json.dumps({"vehicles": [VEHICLE], "router": self.router, "base_port": free_port_block(4),
                                    "scenario": str(scenario)}))  # fmt: skip
        self.log = (folder / "up.log").open("wb")
        self.up = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "up", "--site", str(site), "--vda5050", f"127.0.0.1:{self.mqtt}",
             "--record", str(folder / "rec"), "--logs", str(folder / "logs")],
            cwd=REPO, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        wait_for(lambda: b"fleet up in" in (folder / "up.log").read_bytes() or self.up.poll() is not None, 60, "up")
        assert self.up.poll() is None, (folder / "up.log").read_text()
        self.session = zenoh.open(client_config(self.router))
        self.truth: Pose2D | None = None
        self._sub = self.session.declare_subscriber(TRUTH.key(VEHICLE), self._on_truth)
        self.listener = Listener(self.mqtt, PREFIX)
        wait_for(lambda: self.listener.latest("state") is not None, 30, "the gateway's first state")

    def _on_truth(self, sample: Any) -> None:
        self.truth = decode(Pose2D, sample.payload.to_bytes())

    def pose(self) -> tuple[float, float, float]:
        state = self.listener.latest("state")
        assert state is not None and "agvPosition" in state, state
        p = state["agvPosition"]
        return p["x"], p["y"], p["theta"]

    def stop(self) -> None:
        if self.up.poll() is None:
            self.listener.close()
            self._sub.undeclare()
            self.session.close()
            os.killpg(self.up.pid, signal.SIGINT)
            self.up.wait(30)
            self.log.close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    running = Stack(tmp_path_factory.mktemp("vda5050"))
    yield running
    running.stop()


@pytest.fixture
def master(stack: Stack) -> Iterator[NodeMaster]:
    control = NodeMaster(stack.mqtt, VEHICLE)
    yield control
    control.close()


def processed(order_id: str, update: int = 0) -> Callable[[dict[str, Any]], bool]:
    return lambda e: e["event"] == "orderProcessed" and (e["orderId"], e["orderUpdateId"]) == (order_id, update)


def at_rest(stack: Stack) -> bool:
    state = stack.listener.latest("state")
    return state is not None and not state["driving"] and not state["nodeStates"]


def test_a_master_control_drives_an_order_of_three_nodes(stack: Stack, master: NodeMaster) -> None:
    x, y, _ = stack.pose()
    goal = (x + 4.0, y + 1.0, 0.3)
    nodes = [node("start", 0, x, y), node("mid", 2, x + 2.0, y, 0.0, allowedDeviationXY=0.1),
             node("end", 4, *goal, allowedDeviationXY=0.05, allowedDeviationTheta=0.05)]  # fmt: skip
    master.command(cmd="order", order=order("three", nodes))
    done = master.wait(processed("three"), 120, "the order to be processed")
    assert done["error"] is None and not done["byCancelation"], done
    traversed = [e["nodeId"] for e in master.events if e["event"] == "nodeTraversed"]
    assert traversed == ["start", "mid", "end"]
    wait_for(lambda: at_rest(stack), 10, "the truck at rest")
    assert stack.truth is not None
    error_xy = math.hypot(stack.truth.x - goal[0], stack.truth.y - goal[1])
    error_theta = abs(math.remainder(stack.truth.theta - goal[2], math.tau))
    assert error_xy < 0.05 / 2 and error_theta < 0.05 / 2, (error_xy, error_theta)  # well inside the deviation
    final = stack.listener.latest("state")
    assert final is not None and (final["lastNodeId"], final["lastNodeSequenceId"]) == ("end", 4)
    # the simulated PLC's battery, through the plc's feedback: less than full after the drive
    assert 99.0 < final["batteryState"]["batteryCharge"] < 100.0 and not final["batteryState"]["charging"]
    assert "information" not in final or not final["information"], final.get("information")


def test_every_message_the_gateway_publishes_validates_against_the_standard(stack: Stack) -> None:
    seen = {name: stack.listener.of(name) for name in ("state", "visualization", "connection", "factsheet")}
    assert all(seen.values()), {k: len(v) for k, v in seen.items()}
    for name, messages in seen.items():
        for message in messages[-300:]:
            assert schema_errors(name, message) == [], (name, message)
            assert message["version"] == "2.0.0" and message["serialNumber"] == VEHICLE
    ids = [m["headerId"] for m in seen["state"]]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)  # headerId counts per topic
    times = [m["timestamp"] for m in seen["visualization"][-50:]]
    assert all(t.endswith("Z") for t in times)


def test_an_intermediate_node_with_room_is_passed_through_without_stopping(stack: Stack, master: NodeMaster) -> None:
    x, y, theta = stack.pose()
    c, s = math.cos(theta), math.sin(theta)
    via = node("via", 2, x + 3.0 * c, y + 3.0 * s, allowedDeviationXY=0.5)  # any heading, half a metre
    end = node("far", 4, x + 6.0 * c, y + 6.0 * s, theta, allowedDeviationXY=0.05)
    master.command(cmd="order", order=order("through", [node("t0", 0, x, y), via, end]))
    wait_for(lambda: bool(stack.listener.latest("state")["driving"]), 20, "the truck to drive")  # type: ignore[index]
    since = time.monotonic()
    done = master.wait(processed("through"), 90, "the order through the via node")
    assert done["error"] is None, done
    assert [e["nodeId"] for e in master.events if e["event"] == "nodeTraversed"][-3:] == ["t0", "via", "far"]
    states = stack.listener.of("state", since)
    at_via = next(i for i, st in enumerate(states) if st["lastNodeId"] == "via")
    arrived = next(i for i, st in enumerate(states) if st["lastNodeId"] == "far")
    assert all(st["driving"] for st in states[max(0, at_via - 3) : arrived - 3]), "the truck stopped on the way"


def test_an_edges_max_speed_limits_the_truck(stack: Stack, master: NodeMaster) -> None:
    x, y, theta = stack.pose()
    end = node("slow1", 2, x + 3.0 * math.cos(theta), y + 3.0 * math.sin(theta), theta)
    slow = order("slow", [node("slow0", 0, x, y), end])
    slow["edges"][0]["maxSpeed"] = 0.3
    since = time.monotonic()
    master.command(cmd="order", order=slow)
    done = master.wait(processed("slow"), 90, "the slow order")
    assert done["error"] is None, done
    speeds = [abs(v["velocity"]["vx"]) for v in stack.listener.of("visualization", since) if "velocity" in v]
    assert 0.2 < max(speeds) <= 0.33, max(speeds)  # measured: the drive's PI loop may overshoot a little


def test_an_order_update_releases_the_horizon(stack: Stack, master: NodeMaster) -> None:
    x, y, theta = stack.pose()
    a = node("u0", 0, x, y)
    b = node("u1", 2, x + 2.0 * math.cos(theta), y + 2.0 * math.sin(theta), theta)
    c = node("u2", 4, x + 3.0 * math.cos(theta), y + 3.0 * math.sin(theta), theta, released=False)
    master.command(cmd="order", order=order("upd", [a, b, c]))
    first = master.wait(processed("upd"), 90, "the base to be done")
    assert first["error"] is None and first["active"], first  # the horizon waits
    state = stack.listener.latest("state")
    assert state is not None and [(n["nodeId"], n["released"]) for n in state["nodeStates"]] == [("u2", False)]
    time.sleep(1.0)
    assert not stack.listener.latest("state")["driving"]  # type: ignore[index]  # the horizon is not driven
    c["released"] = True
    master.command(cmd="order", order=order("upd", [b, c], update=1))
    second = master.wait(processed("upd", 1), 90, "the update to be processed")
    assert second["error"] is None and not second["active"], second


def test_cancel_order_stops_the_truck(stack: Stack, master: NodeMaster) -> None:
    x, y, theta = stack.pose()
    far = node("far", 2, x + 8.0 * math.cos(theta), y + 8.0 * math.sin(theta), theta)
    master.command(cmd="order", order=order("cancelled", [node("c0", 0, x, y), far]))
    wait_for(lambda: bool(stack.listener.latest("state")["driving"]), 20, "the truck to drive")  # type: ignore[index]
    master.command(cmd="instant", actions=[{"actionId": "cancel-1", "actionType": "cancelOrder",
                                            "blockingType": "HARD"}])  # fmt: skip
    done = master.wait(processed("cancelled"), 30, "the order to end by cancellation")
    assert done["byCancelation"], done
    finished = master.wait(
        lambda e: e["event"] == "instantActionState" and e["actionState"]["actionStatus"] in ("FINISHED", "FAILED"),
        30,
        "cancelOrder",
    )
    assert finished["actionState"]["actionStatus"] == "FINISHED"
    wait_for(lambda: at_rest(stack), 15, "the truck at rest")
    assert math.hypot(stack.pose()[0] - x, stack.pose()[1] - y) < 6.0  # it stopped short of the far node


def test_pause_holds_the_truck_and_resume_finishes_the_order(stack: Stack, master: NodeMaster) -> None:
    x, y, theta = stack.pose()
    end = node("p1", 2, x + 5.0 * math.cos(theta), y + 5.0 * math.sin(theta), theta)
    master.command(cmd="order", order=order("paused", [node("p0", 0, x, y), end]))
    wait_for(lambda: bool(stack.listener.latest("state")["driving"]), 20, "the truck to drive")  # type: ignore[index]
    master.command(cmd="instant", actions=[{"actionId": "pause-1", "actionType": "startPause", "blockingType": "HARD"}])
    master.wait(lambda e: e["event"] == "instantActionState" and e["actionState"]["actionId"] == "pause-1"
                and e["actionState"]["actionStatus"] == "FINISHED", 20, "startPause")  # fmt: skip
    wait_for(lambda: not stack.listener.latest("state")["driving"], 10, "the truck to stop")  # type: ignore[index]
    held = stack.truth
    time.sleep(2.0)
    state = stack.listener.latest("state")
    assert state is not None and state["paused"] and not state["driving"] and state["nodeStates"]
    assert held is not None and stack.truth is not None
    assert math.hypot(stack.truth.x - held.x, stack.truth.y - held.y) < 0.01  # it stays where it stopped
    master.command(cmd="instant", actions=[{"actionId": "resume-1", "actionType": "stopPause", "blockingType": "HARD"}])
    done = master.wait(processed("paused"), 90, "the order to finish after the pause")
    assert done["error"] is None, done


def test_the_estop_is_reported_and_an_order_refused_while_it_holds(stack: Stack, master: NodeMaster) -> None:
    def estop(*extra: str) -> None:
        cli = [sys.executable, "-m", "tools.cli", "estop", VEHICLE, *extra, "--connect", stack.router]
        result = subprocess.run(cli, capture_output=True, text=True, check=False, cwd=REPO)
        assert result.returncode == 0, result.stderr

    estop()
    try:
        wait_for(lambda: stack.listener.latest("state")["safetyState"]["eStop"] == "REMOTE", 10, "eStop")  # type: ignore[index]
        x, y, _ = stack.pose()
        master.command(cmd="order", order=order("while-stopped", [node("s0", 0, x, y), node("s1", 2, x + 1, y, 0.0)]))
        refused = master.wait(processed("while-stopped"), 20, "the refusal")
        assert refused["error"]["errorType"] == "orderError", refused
    finally:
        estop("--release")
    wait_for(lambda: stack.listener.latest("state")["safetyState"]["eStop"] == "NONE", 10, "the release")  # type: ignore[index]


@pytest.mark.parametrize(
    ("change", "kind"),
    [
        (lambda n: n[1]["nodePosition"].update(mapId="hall-2"), "noRouteError"),
        (lambda n: n[1]["nodePosition"].update(x=500.0), "noRouteError"),
        (lambda n: n[0]["nodePosition"].update(x=n[0]["nodePosition"]["x"] + 3.0), "noRouteError"),
    ],
    ids=["unknown map", "outside the workspace", "first node away from the truck"],
)
def test_a_rejected_order_is_an_error_naming_the_order(
    stack: Stack, master: NodeMaster, change: Callable[[list[dict[str, Any]]], None], kind: str
) -> None:
    x, y, _ = stack.pose()
    nodes = [node("r0", 0, x, y), node("r1", 2, x + 1.0, y, 0.0)]
    change(nodes)
    order_id = f"rejected-{kind}-{time.monotonic_ns()}"
    master.command(cmd="order", order=order(order_id, nodes, update=4))
    refused = master.wait(processed(order_id, 4), 20, "the refusal")
    error = refused["error"]
    assert error is not None and error["errorType"] == kind, refused
    references = {r["referenceKey"]: r["referenceValue"] for r in error["errorReferences"]}
    assert references["orderId"] == order_id and references["orderUpdateId"] == "4"
    assert at_rest(stack)


def test_malformed_messages_are_errors_and_the_gateway_goes_on(stack: Stack) -> None:
    since = time.monotonic()
    stack.listener.send("order", b"{not json")
    stack.listener.send("order", {"orderId": "half", "orderUpdateId": 2})  # no header, no nodes
    stack.listener.send("instantActions", {"actions": "none"})

    def reported() -> bool:
        errors = [e for s in stack.listener.of("state", since) for e in s["errors"]]
        return sum(e["errorType"] == "validationError" for e in errors) >= 1 and any(
            {"referenceKey": "orderId", "referenceValue": "half"} in e["errorReferences"] for e in errors
        )

    wait_for(reported, 10, "validation errors in the state")
    before = len(stack.listener.of("visualization"))
    wait_for(lambda: len(stack.listener.of("visualization")) > before + 5, 5, "the gateway still publishing")


def test_state_and_factsheet_on_request(stack: Stack, master: NodeMaster) -> None:
    since = time.monotonic()
    master.command(cmd="instant", actions=[
        {"actionId": "sr-1", "actionType": "stateRequest", "blockingType": "NONE"},
        {"actionId": "fr-1", "actionType": "factsheetRequest", "blockingType": "NONE"},
        {"actionId": "lift-1", "actionType": "liftFork", "blockingType": "NONE"},
    ])  # fmt: skip
    wait_for(lambda: bool(stack.listener.of("factsheet", since)), 10, "the factsheet")
    sheet = stack.listener.of("factsheet", since)[-1]
    assert sheet["typeSpecification"]["agvClass"] == "FORKLIFT"
    failed = master.wait(
        lambda e: e["event"] == "instantActionState" and e["actionState"]["actionId"] == "lift-1", 10, "the refusal"
    )
    assert failed["actionState"]["actionStatus"] == "FAILED"
    assert failed["error"]["errorType"] == "instantActionError"  # the master matched the error to the action


def test_broker_restart_and_gateway_kill(stack: Stack, tmp_path: Path) -> None:
    """A second broker and gateway on the same bus: the gateway reconnects after the broker restarts and says
    it is online again; killed, the broker tells the master CONNECTIONBROKEN (the last will)."""
    port = free_port()
    procs: list[Process] = []

    def start(*args: str) -> Process:
        proc = Process(list(args), tmp_path / f"{args[0]}-{len(procs)}.log")
        procs.append(proc)
        return proc

    try:
        broker = start("broker", "--listen", f"127.0.0.1:{port}")
        broker.wait_output("listening on")
        gateway = start("vda5050", "--broker", f"mqtt://127.0.0.1:{port}", "--interface-name", "lab",
                        "--vehicle", VEHICLE, "--connect", stack.router)  # fmt: skip
        watcher = NodeMaster(port, VEHICLE, interface="lab")
        try:
            watcher.wait(lambda e: e["event"] == "connection" and e["state"] == "ONLINE", 20, "ONLINE")
            broker.stop(signal.SIGKILL)
            count = len(watcher.events)
            broker = start("broker", "--listen", f"127.0.0.1:{port}")
            broker.wait_output("listening on")
            again = watcher.wait(
                lambda e: e["event"] == "connection" and e["state"] == "ONLINE" and watcher.events.index(e) >= count,
                30, "ONLINE after the broker's restart",
            )  # fmt: skip
            assert again["state"] == "ONLINE"
            states = len(watcher.states())
            wait_for(lambda: len(watcher.states()) > states, 10, "states again")
            gateway.stop(signal.SIGKILL)
            watcher.wait(lambda e: e["event"] == "connection" and e["state"] == "CONNECTIONBROKEN", 30, "the will")
            gateway = start("vda5050", "--broker", f"mqtt://127.0.0.1:{port}", "--interface-name", "lab",
                            "--vehicle", VEHICLE, "--connect", stack.router)  # fmt: skip
            count = len(watcher.events)
            watcher.wait(lambda e: e["event"] == "connection" and e["state"] == "ONLINE"
                         and watcher.events.index(e) >= count, 30, "ONLINE again")  # fmt: skip
            gateway.stop(signal.SIGTERM)
            watcher.wait(lambda e: e["event"] == "connection" and e["state"] == "OFFLINE", 20, "OFFLINE on stop")
        finally:
            watcher.close()
    finally:
        for proc in reversed(procs):
            proc.stop()


def test_the_gateways_traffic_is_recorded(stack: Stack) -> None:
    from mcap.reader import make_reader

    stack.stop()
    channels: dict[str, str] = {}
    frames: dict[str, int] = {}
    for path in sorted((stack.folder / "rec").glob("*.mcap")):
        with path.open("rb") as stream:
            reader = make_reader(stream)
            for schema, channel, message in reader.iter_messages():
                if "/vda5050/" in channel.topic:
                    channels[channel.topic] = schema.name if schema else ""
                    frames[channel.topic] = frames.get(channel.topic, 0) + 1
                    json.loads(message.data)
    for topic in ("order", "instantActions", "state", "visualization", "connection", "factsheet"):
        key = f"fleet/{VEHICLE}/vda5050/{topic}"
        assert channels.get(key) == "forkfleet.Vda5050Frame", (key, channels)
        assert frames[key] >= 1
    # the replay turns it into the truck's event log
    from tests.rrd_view import entities
    from tools import cli
    from tools.replay.fast import read_grouped
    from tools.replay.read import ReadReport
    from tools.replay.view.collect import collect
    from tools.replay.view.events import truck_events

    mcaps = sorted((stack.folder / "rec").glob("*.mcap"))
    fleet = collect(read_grouped(mcaps, ReadReport()))
    texts = [text for _, text, _ in truck_events(fleet.trucks[VEHICLE])]
    assert f"{VEHICLE}: VDA 5050 order three/0: start → mid → end" in texts
    assert any(t.startswith(f"{VEHICLE}: VDA 5050 instant actions: cancelOrder") for t in texts)
    assert any(t.startswith(f"{VEHICLE}: VDA 5050 error noRouteError") for t in texts)
    assert any("last node end" in t for t in texts)
    rrd = stack.folder / "vda5050.rrd"
    assert cli.main(["replay", *map(str, mcaps), "--save", str(rrd)]) == 0
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, check=False)  # fmt: skip
    assert verify.returncode == 0, verify.stderr
    assert "TextLog" in entities(rrd)[f"/fleet/{VEHICLE}/events"]
