"""Helpers of the VDA 5050 tests: orders as a master writes them, the standard's JSON schemas, the independent
master control (vda-5050-lib under node) and an MQTT listener that keeps everything the gateway publishes."""

from __future__ import annotations

import itertools
import json
import queue
import shutil
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

MASTER = Path(__file__).resolve().parent / "vda5050_master"
SCHEMAS = MASTER / "schemas" / "v2.0"
SCHEMA_FILES = {
    "order": "order.schema.json",
    "instantActions": "instant-actions.schema.json",
    "state": "state.schema.json",
    "visualization": "visualization.schema.json",
    "connection": "connection.schema.json",
    "factsheet": "factsheet.schema.json",
}
NO_SCHEMAS = "the standard's JSON schemas are fetched by `make vda5050-master` (needs npm); run it first"
NO_MASTER = "the independent master control needs node and `make vda5050-master` (npm ci of vda-5050-lib)"
needs_schemas = pytest.mark.skipif(not (SCHEMAS / "state.schema.json").is_file(), reason=NO_SCHEMAS)
needs_master = pytest.mark.skipif(
    shutil.which("node") is None or not (MASTER / "node_modules" / "vda-5050-lib").is_dir(), reason=NO_MASTER
)


def header(serial: str = "forklift-1", header_id: int = 0, manufacturer: str = "forkfleet") -> dict[str, Any]:
    return {
        "headerId": header_id,
        "timestamp": "2026-12-21T08:00:00.00Z",
        "version": "2.0.0",
        "manufacturer": manufacturer,
        "serialNumber": serial,
    }


def node(
    node_id: str, seq: int, x: float, y: float, theta: float | None = None, released: bool = True, **position: Any
) -> dict[str, Any]:
    where: dict[str, Any] = {"x": x, "y": y, "mapId": position.pop("mapId", "site"), **position}
    if theta is not None:
        where["theta"] = theta
    return {"nodeId": node_id, "sequenceId": seq, "released": released, "nodePosition": where, "actions": []}


def edge(start: dict[str, Any], end: dict[str, Any], **extra: Any) -> dict[str, Any]:
    return {
        "edgeId": f"{start['nodeId']}-{end['nodeId']}",
        "sequenceId": start["sequenceId"] + 1,
        "released": end["released"],
        "startNodeId": start["nodeId"],
        "endNodeId": end["nodeId"],
        "actions": [],
        **extra,
    }


def order(order_id: str, nodes: list[dict[str, Any]], update: int = 0, **extra: Any) -> dict[str, Any]:
    """A headerless order through ``nodes``, an edge between each two."""
    edges = [edge(a, b) for a, b in itertools.pairwise(nodes)]
    return {"orderId": order_id, "orderUpdateId": update, "nodes": nodes, "edges": edges, **extra}


def validator(topic: str) -> Any:
    """A JSON-schema validator of one VDA 5050 2.0 topic (the standard's schemas, as vda-5050-cli packs them)."""
    from jsonschema import Draft7Validator
    from referencing import Registry, Resource

    loaded = [json.loads(path.read_text()) for path in SCHEMAS.glob("*.schema.json")]
    registry: Registry[Any] = Registry().with_resources((s["$id"], Resource.from_contents(s)) for s in loaded)
    schema = json.loads((SCHEMAS / SCHEMA_FILES[topic]).read_text())
    return Draft7Validator(schema, registry=registry)


def schema_errors(topic: str, message: dict[str, Any]) -> list[str]:
    return [f"{'/'.join(map(str, e.path))}: {e.message}" for e in validator(topic).iter_errors(message)]


class Listener:
    """An MQTT client (paho) that keeps every message on ``<interface>/v2/<manufacturer>/<serial>/#``."""

    def __init__(self, port: int, prefix: str) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        self.prefix = prefix
        self.messages: list[tuple[float, str, dict[str, Any], bool]] = []
        self._lock = threading.Lock()
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"listener-{time.monotonic_ns()}")
        self.client.on_message = self._on_message
        self.client.on_connect = lambda client, *_: client.subscribe(prefix + "#", qos=1)
        self.client.reconnect_delay_set(0.2, 1)
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, message: Any) -> None:
        try:
            data = json.loads(message.payload)
        except ValueError:  # what a test sent on purpose
            data = {"unparsed": message.payload.decode("utf-8", "replace")}
        with self._lock:
            self.messages.append((time.monotonic(), message.topic, data, message.retain))

    def of(self, name: str, since: float = 0.0) -> list[dict[str, Any]]:
        with self._lock:
            return [m[2] for m in self.messages if m[1].endswith("/" + name) and m[0] >= since]

    def latest(self, name: str) -> dict[str, Any] | None:
        found = self.of(name)
        return found[-1] if found else None

    def send(self, name: str, payload: dict[str, Any] | bytes) -> None:
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        self.client.publish(self.prefix + name, data, qos=0).wait_for_publish(5)

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


class NodeMaster:
    """vda-5050-lib's MasterController in a node process: commands in as JSON lines, events out."""

    def __init__(self, port: int, serial: str, interface: str = "uagv", manufacturer: str = "forkfleet") -> None:
        self.events: list[dict[str, Any]] = []
        self._lines: queue.Queue[str] = queue.Queue()
        self.proc = subprocess.Popen(
            ["node", "master.js", f"mqtt://127.0.0.1:{port}", interface, manufacturer, serial],
            cwd=MASTER,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        threading.Thread(target=self._read, daemon=True).start()
        self.wait(lambda e: e["event"] == "ready", 20, "the master control to start")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                self.events.append(json.loads(line))
            except ValueError:
                self.events.append({"event": "output", "text": line.rstrip()})

    def command(self, **command: Any) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(command) + "\n")
        self.proc.stdin.flush()

    def wait(self, match: Callable[[dict[str, Any]], bool], timeout: float, what: str) -> dict[str, Any]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for event in list(self.events):
                if match(event):
                    return event
            time.sleep(0.05)
        tail = [e for e in self.events if e["event"] != "state"][-15:]
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; last events: {tail}")

    def states(self) -> list[dict[str, Any]]:
        return [e["state"] for e in self.events if e["event"] == "state"]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.command(cmd="quit")
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                stream.close()
