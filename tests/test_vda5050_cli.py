"""The VDA 5050 commands' arguments (each bad one says what is wrong and exits 2), `up --vda5050`'s plan, and the
replay's reading of a gateway's recorded traffic."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from schemas.vda5050 import Vda5050Frame
from services.vda5050.mqtt_link import BrokerSettings
from tools import cli
from tools.launcher import build_parser, load_plan
from tools.replay.view.collect import Rows, Truck
from tools.replay.view.events import truck_events


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["vda5050", "--broker", "http://x:1"], "expected mqtt://HOST:PORT"),
        (["vda5050", "--broker", "mqtt://:1883"], "names no host"),
        (["vda5050", "--broker", "mqtt://h:99999"], "broker URL"),
        (["vda5050", "--interface-name", "a/b"], "--interface-name 'a/b'"),
        (["vda5050", "--manufacturer", "#"], "--manufacturer '#'"),
        (["vda5050", "--vehicle", "Forklift 1"], "invalid vehicle id"),
        (["vda5050", "--ca", "/no/such/ca.pem"], "--ca /no/such/ca.pem: no such file"),
        (["vda5050", "--profile", "no-such-profile"], "no such profile file"),
        (["broker", "--listen", "localhost"], "expected HOST:PORT"),
        (["broker", "--cert", "c.pem"], "--cert and --key go together"),
    ],
)
def test_a_bad_argument_says_what_is_wrong(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err


def test_broker_urls() -> None:
    plain = BrokerSettings.from_url("mqtt://broker.site")
    assert (plain.host, plain.port, plain.tls) == ("broker.site", 1883, False)
    secure = BrokerSettings.from_url("mqtts://fleet:pw@broker.site:8884")
    assert (secure.port, secure.tls, secure.username, secure.password) == (8884, True, "fleet", "pw")
    assert BrokerSettings.from_url("mqtt://h:1", ca=Path("ca.pem")).tls, "a CA turns TLS on"


def test_up_with_vda5050_runs_a_broker_and_the_gateway(tmp_path: Path) -> None:
    def plan(*argv: str) -> dict[str, list[str]]:
        args: argparse.Namespace = build_parser().parse_args(["--logs", str(tmp_path), *argv])
        return {spec.name: spec.args for spec in load_plan(args).processes()}

    own = plan("--vda5050", "127.0.0.1:18830")
    assert own["broker"] == ["broker", "--listen", "127.0.0.1:18830"]
    assert own["vda5050"][:3] == ["vda5050", "--broker", "mqtt://127.0.0.1:18830"]
    site = plan("--vda5050", "--broker", "mqtt://mosquitto.site:1883")
    assert "broker" not in site and site["vda5050"][2] == "mqtt://mosquitto.site:1883"
    assert "vda5050" not in plan() and "broker" not in plan()
    with pytest.raises(ValueError, match="give --vda5050 with it"):
        plan("--broker", "mqtt://x:1")


def _rows(frames: list[tuple[int, str, dict[str, object] | str]]) -> Rows:
    rows = []
    for t, topic, payload in frames:
        text = payload if isinstance(payload, str) else json.dumps(payload)
        rows.append(Vda5050Frame(stamp=t, direction="in", topic=topic, payload=text).model_dump(by_alias=True))
    return Rows(np.array([t for t, _, _ in frames], dtype=np.int64), rows)


def test_the_replay_logs_what_a_master_asked_and_what_the_truck_answered() -> None:
    truck = Truck("forklift-1", 0)
    nodes = [{"nodeId": n} for n in ("a", "b", "c")]
    truck.vda5050["order"] = _rows([(1, "t/order", {"orderId": "o1", "orderUpdateId": 0, "nodes": nodes}),
                                    (2, "t/order", "{not json")])  # fmt: skip
    truck.vda5050["instantActions"] = _rows([(3, "t/instantActions", {"actions": [{"actionType": "cancelOrder"}]})])
    refused = {"errorType": "noRouteError", "errorDescription": "node 'b' is on map 'x'"}
    state = {"orderId": "o1", "lastNodeId": "a", "driving": False, "errors": []}
    truck.vda5050["state"] = _rows([(4, "t/state", state), (5, "t/state", state),
                                    (6, "t/state", {**state, "driving": True}),
                                    (7, "t/state", {**state, "errors": [refused]})])  # fmt: skip
    truck.vda5050["connection"] = _rows([(8, "t/connection", {"connectionState": "CONNECTIONBROKEN"})])
    events = truck_events(truck)
    texts = [text for _, text, _ in events]
    assert texts == [
        "forklift-1: VDA 5050 order o1/0: a → b → c",  # the unparsable one is skipped
        "forklift-1: VDA 5050 instant actions: cancelOrder",
        "forklift-1: VDA 5050 connection CONNECTIONBROKEN",
        "forklift-1: VDA 5050 state: order o1, last node a, standing",  # the repeat is not a change
        "forklift-1: VDA 5050 state: order o1, last node a, driving",
        "forklift-1: VDA 5050 state: order o1, last node a, standing",
        "forklift-1: VDA 5050 error noRouteError: node 'b' is on map 'x'",
    ]
    assert [level for _, text, level in events if " error " in text] == ["WARN"]
