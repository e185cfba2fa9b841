"""``forkfleet bench vda5050``: the VDA 5050 gateway on a real router and a real MQTT broker (``forkfleet broker``).

The bench plays the trucks on the bus (liveliness tokens of their three services, poses and plc feedback at
10 Hz each) and a master control on MQTT (paho). Two figures:

- **event to state**: the bench puts plc feedback with an e-stop hold set (or cleared) on the bus; the time until
  the state saying so arrives on MQTT. Baseline, interleaved sample by sample on the same broker: a raw MQTT
  publish to receive of a payload the size of a state. Floor: the simplest pipeline doing the same I/O, a
  pass-through process that publishes each Zenoh sample it gets to MQTT (one Zenoh hop, one MQTT hop, no logic).
- **a fleet through one gateway**: ``--vda-trucks`` trucks for ``--vda-seconds``: every truck's state rate
  (≥ 1 Hz), visualization rate (10 Hz), messages lost (gaps in each topic's headerId) and the gateway's CPU.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from schemas import ActuatorFeedback, Pose2D, now_ns
from schemas.keys import ALIVE, FEEDBACK, POSE
from services.common.zenoh_config import free_port
from tools.args import positive_float, positive_int
from tools.bench.report import BenchReport, Figure
from tools.bench.setpoints import percentile
from tools.bench.stack import Bench

PASS_THROUGH = """
import sys, time, zenoh, paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion
endpoint, port = sys.argv[1], int(sys.argv[2])
client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="bench-pass-through")
client.connect("127.0.0.1", port)
client.loop_start()
config = zenoh.Config()
config.insert_json5("mode", '"client"')
config.insert_json5("connect/endpoints", '["' + endpoint + '"]')
session = zenoh.open(config)
session.declare_subscriber("bench/vda/in", lambda s: client.publish("bench/vda/out", s.payload.to_bytes()))
while True:
    time.sleep(1)
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vda-samples", type=positive_int, default=200, help="event-to-state samples (default 200)")
    parser.add_argument("--vda-trucks", type=positive_int, default=50, help="trucks through one gateway (default 50)")
    parser.add_argument("--vda-seconds", type=positive_float, default=20.0, help="the fleet's window (default 20 s)")


class MqttProbe:
    """The bench's master on MQTT: every state and visualization of every truck, with its arrival time."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        self.lock = threading.Lock()
        self.seen: dict[tuple[str, str], list[tuple[float, int]]] = {}
        self.estop: dict[str, str] = {}
        self.estop_changed = threading.Condition(self.lock)
        self.raw_received = threading.Event()
        self.raw_time = 0.0
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="bench-master")
        self.client.on_message = self._on_message
        self.client.connect("127.0.0.1", port)
        self.client.subscribe([("uagv/v2/forkfleet/+/state", 0), ("uagv/v2/forkfleet/+/visualization", 0),
                               ("bench/raw", 0), ("bench/vda/out", 0)])  # fmt: skip
        self.client.loop_start()
        self.sender = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="bench-raw-sender")
        self.sender.connect("127.0.0.1", port)
        self.sender.loop_start()

    def _on_message(self, client: Any, userdata: Any, message: Any) -> None:
        now = time.perf_counter()
        if message.topic in ("bench/raw", "bench/vda/out"):
            self.raw_time = now
            self.raw_received.set()
            return
        parts = message.topic.split("/")
        data = json.loads(message.payload)
        with self.lock:
            self.seen.setdefault((parts[3], parts[4]), []).append((now, data["headerId"]))
            if parts[4] == "state":
                self.estop[parts[3]] = data["safetyState"]["eStop"]
                self.estop_changed.notify_all()

    def raw_hop(self, payload: bytes) -> float:
        """One raw MQTT publish to receive on the same broker, s."""
        self.raw_received.clear()
        start = time.perf_counter()
        self.sender.publish("bench/raw", payload)
        if not self.raw_received.wait(2.0):
            return float("nan")
        return self.raw_time - start

    def close(self) -> None:
        for client in (self.client, self.sender):
            client.disconnect()
            client.loop_stop()


class FakeTrucks:
    """The trucks' services as the gateway sees them: tokens, and poses and feedback at 10 Hz."""

    def __init__(self, bench: Bench, names: list[str], feedback: bool = True) -> None:
        self.session = bench.session
        self.send_feedback = feedback
        """False: the bench puts each feedback itself (the event-to-state samples)."""
        self.names = names
        self.tokens = [
            self.session.liveliness().declare_token(ALIVE.key(v, s)) for v in names for s in ("localisation",
                                                                                              "controller", "plc")
        ]  # fmt: skip
        self.poses = {v: self.session.declare_publisher(POSE.key(v)) for v in names}
        self.feedback = {v: self.session.declare_publisher(FEEDBACK.key(v)) for v in names}
        self.holds: dict[str, list[str]] = {v: [] for v in names}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def feedback_payload(self, vehicle: str) -> bytes:
        return ActuatorFeedback(stamp=now_ns(), vehicle=vehicle, v=0.0, delta=0.0,
                                estop_holds=self.holds[vehicle]).to_json()  # fmt: skip

    def _run(self) -> None:
        while not self.stop.wait(0.1):
            for i, vehicle in enumerate(self.names):
                pose = Pose2D(stamp=now_ns(), x=float(i), y=0.0, theta=0.0, quality=90, reflectors=6, source="sim")
                self.poses[vehicle].put(pose.to_json())
                if self.send_feedback:
                    self.feedback[vehicle].put(self.feedback_payload(vehicle))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        for token in self.tokens:
            token.undeclare()


def event_to_state(bench: Bench, probe: MqttProbe, trucks: FakeTrucks, samples: int) -> tuple[list[float], ...]:
    """(event to state, raw MQTT hop, pass-through floor) samples, s, interleaved."""
    vehicle = trucks.names[0]
    publisher = bench.session.declare_publisher(FEEDBACK.key(vehicle))
    floor_in = bench.session.declare_publisher("bench/vda/in")
    state_size = b"x" * 1200
    events, raws, floors = [], [], []
    for i in range(samples):
        want = "REMOTE" if i % 2 == 0 else "NONE"
        trucks.holds[vehicle] = ["bench"] if want == "REMOTE" else []
        payload = trucks.feedback_payload(vehicle)
        with probe.lock:
            start = time.perf_counter()
            publisher.put(payload)
            arrived = probe.estop_changed.wait_for(lambda w=want: probe.estop.get(vehicle) == w, timeout=2.0)  # type: ignore[misc]
            events.append(time.perf_counter() - start if arrived else float("nan"))
        time.sleep(0.01)
        raws.append(probe.raw_hop(state_size))
        time.sleep(0.01)
        probe.raw_received.clear()
        start = time.perf_counter()
        floor_in.put(state_size)
        floors.append(probe.raw_time - start if probe.raw_received.wait(2.0) else float("nan"))
        time.sleep(0.02)
    publisher.undeclare()
    floor_in.undeclare()
    return events, raws, floors


def fleet_figures(probe: MqttProbe, names: list[str], since: float, until: float) -> dict[str, float]:
    """Per-truck rates over the window (the slowest truck), headerId gaps (lost), and how many trucks were seen."""
    rates: dict[str, list[float]] = {"state": [], "visualization": []}
    lost = 0
    with probe.lock:
        for vehicle in names:
            for topic, per_truck in rates.items():
                got = [(t, h) for t, h in probe.seen.get((vehicle, topic), []) if since <= t <= until]
                if len(got) < 2:
                    per_truck.append(0.0)
                    continue
                per_truck.append((len(got) - 1) / (got[-1][0] - got[0][0]))
                ids = [h for _, h in got]
                lost += (ids[-1] - ids[0] + 1) - len(set(ids))
    return {"state_hz": min(rates["state"]), "visualization_hz": min(rates["visualization"]), "lost": float(lost)}


def cpu_of(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("vda5050")
    with tempfile.TemporaryDirectory(prefix="bench-vda5050-") as tmp:
        bench = Bench(Path(tmp))
        port = free_port()
        try:
            bench.spawn("broker", "--listen", f"127.0.0.1:{port}")
            time.sleep(1.5)
            gateway = bench.spawn("vda5050", "--broker", f"mqtt://127.0.0.1:{port}", "--log-level", "WARNING",
                                  "--connect", bench.endpoint)  # fmt: skip
            bench.spawn(raw=[sys.executable, "-c", PASS_THROUGH, bench.endpoint, str(port)])
            bench.wait_tokens({ALIVE.key("_", "vda5050")})
            probe = MqttProbe(port)
            names = [f"bench-{i + 1}" for i in range(args.vda_trucks)]
            trucks = FakeTrucks(bench, names[:1], feedback=False)
            wait_until(lambda: bool(probe.seen.get((names[0], "state"))), 30)
            time.sleep(2.0)
            events, raws, floors = event_to_state(bench, probe, trucks, args.vda_samples)
            trucks.close()
            latency(report, events, raws, floors)
            trucks = FakeTrucks(bench, names)
            wait_until(lambda: all(probe.seen.get((v, "visualization")) for v in names), 60)
            time.sleep(3.0)
            since, cpu0 = time.perf_counter(), cpu_of(gateway.pid)
            time.sleep(args.vda_seconds)
            until, cpu1 = time.perf_counter(), cpu_of(gateway.pid)
            trucks.close()
            fleet(report, fleet_figures(probe, names, since, until), (cpu1 - cpu0) / (until - since), len(names))
            probe.close()
        finally:
            bench.close()
    return report


def wait_until(predicate: Any, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise RuntimeError("bench vda5050: the gateway did not publish in time")
        time.sleep(0.1)


def latency(report: BenchReport, events: list[float], raws: list[float], floors: list[float]) -> None:
    ms = [1e3 * e for e in events if not math.isnan(e)]
    raw = [1e3 * r for r in raws if not math.isnan(r)]
    floor = [1e3 * f for f in floors if not math.isnan(f)]
    base = f"raw MQTT publish→receive p50, same broker ({len(raw)} samples)"
    p50, raw50 = percentile(ms, 50), percentile(raw, 50)
    report.figures["event_to_state_p50"] = Figure(p50, "ms", base, raw50, "≤ 1.5× raw", p50 <= 1.5 * raw50)
    report.figures["event_to_state_p90"] = Figure(percentile(ms, 90), "ms", "raw MQTT p90", percentile(raw, 90))
    report.figures["floor_zenoh_to_mqtt_p50"] = Figure(percentile(floor, 50), "ms", base, raw50)
    report.figures["event_to_state_over_floor_p50"] = Figure(
        p50, "ms", "the floor's p50 (what the gateway adds to one Zenoh and one MQTT hop)", percentile(floor, 50)
    )
    report.figures["events_missed"] = Figure(float(len(events) - len(ms)), "samples", target="0",
                                             met=len(ms) == len(events))  # fmt: skip
    report.notes.append(
        "event: plc feedback with an e-stop hold set or cleared put on the bus → the state saying so received on "
        "MQTT; floor: a pass-through process publishing each Zenoh sample to MQTT (one hop each, no logic)"
    )


def fleet(report: BenchReport, figures: dict[str, float], cpu: float, trucks: int) -> None:
    report.figures["fleet_state_hz_slowest"] = Figure(figures["state_hz"], "Hz", target="≥ 1",
                                                      met=figures["state_hz"] >= 0.99)  # fmt: skip
    report.figures["fleet_visualization_hz_slowest"] = Figure(
        figures["visualization_hz"], "Hz", target="≥ 10 (within 2 %)", met=figures["visualization_hz"] >= 9.8
    )
    report.figures["fleet_lost"] = Figure(figures["lost"], "messages", target="0", met=figures["lost"] == 0)
    report.figures["fleet_gateway_cpu"] = Figure(100 * cpu, "% of one core")
    report.notes.append(f"fleet: {trucks} trucks through one gateway, each with its own MQTT connection")
