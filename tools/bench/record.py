"""``forkfleet bench record``: the recorder process against the raw mcap writer, and a 50-truck load.

- Throughput: the raw mcap writer writes N pre-encoded payloads to a file (baseline, best of 3); the real
  recorder on a real router receives the same payloads published at increasing rates (shares of the baseline).
  The figure is the highest rate it sustains with zero loss (every message in the file): the bench's publisher
  uses congestion control ``BLOCK``, so a recorder that falls behind slows the publisher instead of having
  messages dropped in the network, and the rate achieved is the rate the recorder takes end to end. (On 2 cores
  the Python publisher takes a core of its own: with ``DROP``, the fleet's default, a short stall of the shared
  CPU overflows a Zenoh link queue and messages are dropped before the recorder sees them — with Zenoh's default
  queues at a fifth of the raw rate, so forkfleet's sessions and router queue 16 batches; that rate is reported
  beside it.)
- Fleet load: 50 trucks × every topic at its rate (pose, cmd, state, truth 10 Hz; feedback 20 Hz; health 1 Hz
  × 3 services) for 10 s; zero loss expected.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from schemas import ActuatorFeedback, ControllerState, DriveCommand, Health, Pose2D, now_ns
from services.common.zenoh_config import client_config, free_port
from tools.bench.report import BenchReport, Figure
from tools.replay.read import ReadReport, read_files

SHARES = (0.25, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
"""Publish rates tried, as shares of the raw writer's rate measured in the same run."""
DROP_SHARES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
KEEP_UP = 0.95
"""A step is sustained when the publisher achieved this share of the rate asked (and nothing was lost)."""
STEP_SECONDS = 2.0
RAW_REPEATS = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--record-messages", type=int, default=100_000, help="messages the raw writer writes (and the least per step)"
    )
    parser.add_argument("--record-trucks", type=int, default=50, help="trucks in the fleet load")


def payload(i: int) -> bytes:
    return Pose2D(stamp=now_ns(), x=i * 1e-3, y=2.0, theta=0.5, quality=90, reflectors=6, source="nav200").to_json()


def raw_writer_rate(count: int, folder: Path) -> float:
    """Messages per second the mcap writer alone takes (the best of ``RAW_REPEATS`` runs: the baseline errs high)."""
    return max(_raw_writer_once(count, folder) for _ in range(RAW_REPEATS))


def _raw_writer_once(count: int, folder: Path) -> float:
    payloads = [payload(i) for i in range(count)]
    with (folder / "raw.mcap").open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start()
        schema = writer.register_schema(
            "forkfleet.Pose2D", "jsonschema", json.dumps(Pose2D.model_json_schema()).encode()
        )
        channel = writer.register_channel("fleet/bench-1/pose", "json", schema)
        begin = time.perf_counter()
        for i, data in enumerate(payloads):
            writer.add_message(channel, log_time=i, data=data, publish_time=i)
        writer.finish()
        return count / (time.perf_counter() - begin)


class Stack:
    """A router and a recorder process on loopback, and a session to publish from."""

    def __init__(self, folder: Path) -> None:
        import zenoh

        port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.folder = folder
        self.log = (folder / "bench.log").open("ab")
        self.router = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "router", "--listen", self.endpoint],
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        config = client_config(self.endpoint)
        deadline = time.monotonic() + 10
        while True:
            try:
                self.session = zenoh.open(config)
                break
            except zenoh.ZError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.recorder: subprocess.Popen[bytes] | None = None

    def start_recorder(self, out: Path) -> None:
        self.recorder = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "record", "--out", str(out), "--connect", self.endpoint],
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + 15
        while not [r for r in self.session.liveliness().get("fleet/_/alive/recorder", timeout=0.5) if r.ok]:
            if time.monotonic() > deadline:
                raise RuntimeError("the recorder did not come up")
        time.sleep(0.3)

    def stop_recorder(self) -> None:
        assert self.recorder is not None
        os.killpg(self.recorder.pid, signal.SIGINT)
        self.recorder.wait(60)

    def close(self) -> None:
        self.session.close()
        os.killpg(self.router.pid, signal.SIGTERM)
        self.router.wait(10)
        self.log.close()


def recorded(out: Path, prefix: str) -> int:
    return sum(1 for r in read_files(sorted(out.glob("*.mcap")), ReadReport()) if r.topic.startswith(prefix))


def rate_step(stack: Stack, rate: int, count: int, folder: Path, block: bool = True) -> tuple[int, int, float]:
    """Publish ``count`` messages paced at ``rate``; returns (sent, recorded, achieved rate)."""
    import zenoh

    out = folder / f"rate-{rate}-{'block' if block else 'drop'}"
    stack.start_recorder(out)
    control = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
    publisher = stack.session.declare_publisher("fleet/bench-1/pose", congestion_control=control)
    payloads = [payload(i) for i in range(count)]
    begin = time.perf_counter()
    batch = max(1, rate // 1000)
    for i in range(0, count, batch):
        for data in payloads[i : i + batch]:
            publisher.put(data)
        delay = begin + (i + batch) / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    achieved = count / (time.perf_counter() - begin)
    publisher.undeclare()
    time.sleep(1.0)
    stack.stop_recorder()
    return count, recorded(out, "fleet/bench-1/pose"), achieved


def rate_series(
    stack: Stack, raw: float, shares: tuple[float, ...], folder: Path, block: bool
) -> tuple[float, list[str]]:
    """The highest rate sustained with zero loss over ``shares`` of the raw rate, and a line per step."""
    best = 0.0
    steps: list[str] = []
    for share in shares:
        rate = int(share * raw)
        sent, got, achieved = rate_step(stack, rate, int(rate * STEP_SECONDS), folder, block)
        steps.append(f"{rate}/s asked, {achieved:.0f}/s sent: {got}/{sent}")
        if got != sent:
            break
        best = max(best, achieved)
        if achieved < KEEP_UP * rate:
            break
    return best, steps


def fleet_load(stack: Stack, trucks: int, seconds: float, folder: Path) -> tuple[int, int]:
    out = folder / "fleet"
    stack.start_recorder(out)
    samples: list[tuple[str, bytes, int]] = []
    for t in range(trucks):
        v = f"truck-{t}"
        pose = Pose2D(stamp=now_ns(), x=1.0, y=2.0, theta=0.3, quality=90, reflectors=6, source="nav200").to_json()
        samples += [
            (f"fleet/{v}/pose", pose, 10),
            (f"fleet/{v}/truth", pose, 10),
            (
                f"fleet/{v}/cmd",
                DriveCommand(
                    stamp=now_ns(), vehicle=v, epoch=1, seq=1, v=0.5, delta=0.1, mode="global", pose_stamp=1
                ).to_json(),
                10,
            ),
            (
                f"fleet/{v}/state",
                ControllerState(
                    stamp=now_ns(),
                    vehicle=v,
                    rho=1,
                    phi=0.1,
                    alpha=0.1,
                    theta_e=0.1,
                    V_g=1,
                    V_l=1,
                    v=0.5,
                    delta=0.1,
                    mode="global",
                ).to_json(),
                10,
            ),
            (f"fleet/{v}/feedback", ActuatorFeedback(stamp=now_ns(), vehicle=v, v=0.5, delta=0.1).to_json(), 20),
        ]
        for service in ("localisation", "controller", "plc"):
            samples.append(
                (f"fleet/{v}/health/{service}", Health(stamp=now_ns(), service=service, vehicle=v).to_json(), 1)
            )
    publishers = {key: stack.session.declare_publisher(key) for key, _, _ in samples}
    sent = 0
    tick = 0.05
    begin = time.perf_counter()
    steps = int(seconds / tick)
    for step in range(steps):
        for key, data, hz in samples:
            every = max(1, round(1 / (hz * tick)))
            if step % every == 0:
                publishers[key].put(data)
                sent += 1
        delay = begin + (step + 1) * tick - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    for publisher in publishers.values():
        publisher.undeclare()
    time.sleep(1.0)
    stack.stop_recorder()
    return sent, recorded(out, "fleet/truck-")


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("record")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        raw = raw_writer_rate(args.record_messages, folder)
        stack = Stack(folder)
        try:
            best, steps = rate_series(stack, raw, SHARES, folder, block=True)
            report.figures["recorder_zero_loss_rate"] = Figure(
                float(best),
                "msg/s",
                baseline="raw mcap writer, same payloads",
                baseline_value=raw,
                target="ratio >= 0.5",
                met=best / raw >= 0.5,
            )
            report.notes.append("publisher BLOCK, rate steps (written/published): " + "; ".join(steps))
            best_drop, steps = rate_series(stack, raw, DROP_SHARES, folder, block=False)
            report.figures["recorder_zero_loss_rate_drop_publisher"] = Figure(
                float(best_drop), "msg/s", baseline="raw mcap writer, same payloads", baseline_value=raw
            )
            report.notes.append("publisher DROP, rate steps (written/published): " + "; ".join(steps))
            sent, got = fleet_load(stack, args.record_trucks, 10.0, folder)
            report.figures["fleet_load_loss"] = Figure(
                float(sent - got),
                "messages",
                target=f"0 lost of {sent} ({args.record_trucks} trucks, 10 s)",
                met=sent == got,
            )
        finally:
            stack.close()
    return report
