"""``forkfleet bench latency`` and ``forkfleet bench fleet``: a pose leaving localisation to the setpoint leaving
the plc service (two Zenoh hops plus the controller), against two raw Zenoh hops in the same run.

The bench stands in for localisation (it publishes ``Pose2D`` where the service would) and for the PLC (a PLC
emulator in this process timestamps each Modbus write); the real ``controller`` and ``plc`` processes run on a
real router. Each pose is placed so that its speed setpoint (mm/s) is unique, which ties every write to its pose.
The baseline: the same payload sizes bench → a relay process → bench, through the same router.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from schemas import DriveCommand, Goal, Pose2D, now_ns
from services.common.zenoh_config import client_config, free_port
from services.plc.registers import DEFAULT_MAP
from sim.plc.model import PlcModel
from sim.plc.server import EventLoopThread, PlcServer
from tools.bench.report import BenchReport, Figure

RELAY = (
    "import sys, zenoh, threading\n"
    "c = zenoh.Config(); c.insert_json5('mode', '\"client\"'); c.insert_json5('connect/endpoints', sys.argv[1])\n"
    "c.insert_json5('scouting/multicast/enabled', 'false')\n"
    "s = zenoh.open(c); p = s.declare_publisher('bench/b')\n"
    "sub = s.declare_subscriber('bench/a', lambda x: p.put(sys.argv[2].encode()))\n"
    "print('relay up', flush=True); threading.Event().wait()\n"
)
CODES = 400


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--latency-samples", type=int, default=300)
    parser.add_argument("--fleet-sizes", default="1,2,4,8,12,16", help="truck counts tried by bench fleet")
    parser.add_argument("--fleet-seconds", type=float, default=8.0)
    parser.add_argument(
        "--per-process",
        type=int,
        default=10,
        help="trucks served by each controller and each plc process in bench fleet (default 10)",
    )
    parser.add_argument("--plc-rate", type=float, default=10.0, help="plc loop rate in bench fleet (default 10 Hz)")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


class Bench:
    def __init__(self, folder: Path) -> None:
        import zenoh

        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.log = (folder / "bench.log").open("ab")
        self.procs: list[subprocess.Popen[bytes]] = []
        self.spawn("router", "--listen", self.endpoint)
        config = client_config(self.endpoint)
        end = time.monotonic() + 10
        while True:
            try:
                self.session = zenoh.open(config)
                break
            except zenoh.ZError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)

    def spawn(self, *args: str, raw: list[str] | None = None) -> subprocess.Popen[bytes]:
        command = raw or [sys.executable, "-m", "tools.cli", *args]
        proc = subprocess.Popen(command, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(proc)
        return proc

    def wait_tokens(self, expected: set[str], timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            alive = {str(r.ok.key_expr) for r in self.session.liveliness().get("fleet/*/alive/*", timeout=1.0) if r.ok}
            if expected <= alive:
                return
            time.sleep(0.2)
        raise RuntimeError(f"services not up: {sorted(expected - alive)}")

    def close(self) -> None:
        self.session.close()
        for proc in reversed(self.procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        self.log.close()


def raw_hops(bench: Bench, samples: int) -> list[float]:
    pose = Pose2D(stamp=now_ns(), x=-1.0, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200").to_json()
    cmd = DriveCommand(
        stamp=now_ns(), vehicle="bench-1", seq=1, v=0.5, delta=0.0, mode="global", pose_stamp=1
    ).to_json()
    relay = bench.spawn(raw=[sys.executable, "-c", RELAY, json.dumps([bench.endpoint]), cmd.decode()])
    got = threading.Event()
    latencies: list[float] = []
    sent = [0.0]

    def on_reply(sample: Any) -> None:
        latencies.append(time.perf_counter() - sent[0])
        got.set()

    sub = bench.session.declare_subscriber("bench/b", on_reply)
    pub = bench.session.declare_publisher("bench/a")
    time.sleep(1.5)
    for _ in range(samples + 20):
        got.clear()
        sent[0] = time.perf_counter()
        pub.put(pose)
        got.wait(1.0)
        time.sleep(0.02)
    sub.undeclare()
    pub.undeclare()
    os.killpg(relay.pid, signal.SIGTERM)
    return latencies[20:]


class Trucks:
    """N trucks: a controller and a plc process each, PLC emulators here, poses published from here."""

    def __init__(self, bench: Bench, count: int, folder: Path, per_process: int = 1, plc_rate: float = 20.0) -> None:
        self.bench = bench
        self.names = [f"bench-{i + 1}" for i in range(count)]
        self.loop = EventLoopThread()
        self.writes: dict[str, dict[int, float]] = {n: {} for n in self.names}
        self.models: dict[str, PlcModel] = {}
        self.servers = []
        urls = {}
        for name in self.names:
            model = PlcModel()
            self._hook(name, model)
            server = PlcServer(model, listen=("127.0.0.1", free_port()), loop=self.loop, run_cycle=False)
            server.start()
            self.servers.append(server)
            urls[name] = server.url
        # One thread steps every PLC model on the 10 ms cycle (as the simulator does), not a thread each.
        self._stop_cycle = threading.Event()
        self._cycle_thread = threading.Thread(target=self._cycle, name="bench-plc-cycle", daemon=True)
        self._cycle_thread.start()
        common = ["--connect", bench.endpoint, "--log-level", "WARNING"]
        for first in range(0, count, per_process):
            group = self.names[first : first + per_process]
            bench.spawn("controller", *(a for n in group for a in ("--vehicle", n)), *common)
            links = [a for n in group for a in ("--vehicle", n, "--port", urls[n])]
            bench.spawn("plc", *links, "--rate", f"{plc_rate:g}", *common)
        bench.wait_tokens({f"fleet/{n}/alive/{s}" for n in self.names for s in ("controller", "plc")})
        self.publishers = {n: bench.session.declare_publisher(f"fleet/{n}/pose") for n in self.names}
        for name in self.names:
            goal = Goal(stamp=now_ns(), goal_id="bench", vehicle=name, x=0.0, y=0.0, theta=0.0)
            list(bench.session.get(f"fleet/{name}/goal", payload=goal.to_json(), timeout=5.0))
        deadline = time.monotonic() + 20
        while not all(m.enabled for m in self.models.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("the PLC emulators were not enabled")
            time.sleep(0.1)

    def _cycle(self) -> None:
        from services.common.timer import LoopTimer

        timer = LoopTimer(next(iter(self.models.values())).config.cycle)
        timer.start()
        while not self._stop_cycle.is_set():
            for model in self.models.values():
                model.step()
            timer.wait()

    def _hook(self, name: str, model: PlcModel) -> None:
        writes = self.writes[name]
        original = model.write_holding
        speed_address = DEFAULT_MAP["speed_setpoint"].address

        def write_holding(address: int, values: list[int]) -> None:
            now = time.time()
            offset = speed_address - address
            if 0 <= offset < len(values):
                code = values[offset]
                if code not in writes:
                    writes[code] = now
            original(address, values)

        model.write_holding = write_holding  # type: ignore[method-assign]
        self.models[name] = model

    def drive(self, seconds: float, rate: float = 10.0) -> tuple[list[float], int, int]:
        """Publish poses at ``rate`` per truck; returns latencies (s), poses sent and poses without a write."""
        sent: dict[str, dict[int, float]] = {n: {} for n in self.names}
        period = 1.0 / rate
        begin = time.monotonic()
        k = 0
        # The trucks' sensors are not synchronised: truck i publishes at phase i / N of the period.
        slot = period / len(self.names)
        while time.monotonic() - begin < seconds:
            code = 100 + k % CODES
            rho = 2.0 * code / 1000.0
            for i, name in enumerate(self.names):
                delay = begin + k * period + i * slot - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.writes[name].pop(code, None)
                stamp = now_ns()
                pose = Pose2D(stamp=stamp, x=-rho, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200")
                sent[name][code] = time.time()
                self.publishers[name].put(pose.to_json())
            k += 1
            delay = begin + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        time.sleep(0.5)
        latencies, missing, total = [], 0, 0
        for name in self.names:
            for code, t_sent in sent[name].items():
                total += 1
                t_write = self.writes[name].get(code)
                if t_write is None or t_write < t_sent:
                    missing += 1
                else:
                    latencies.append(t_write - t_sent)
        return latencies, total, missing

    def close(self) -> None:
        for pub in self.publishers.values():
            pub.undeclare()
        self._stop_cycle.set()
        self._cycle_thread.join(timeout=2.0)
        for server in self.servers:
            server.stop()
        self.loop.stop()


def run_latency(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("latency")
    with tempfile.TemporaryDirectory() as tmp:
        bench = Bench(Path(tmp))
        try:
            baseline = raw_hops(bench, args.latency_samples)
            trucks = Trucks(bench, 1, Path(tmp))
            latencies, total, missing = trucks.drive(args.latency_samples / 20.0, rate=20.0)
            trucks.close()
        finally:
            bench.close()
    for q in (50, 99):
        value, base = percentile(latencies, q) * 1e3, percentile(baseline, q) * 1e3
        limit = 1.5 if q == 50 else 2.0
        report.figures[f"pose_to_setpoint_p{q}"] = Figure(
            value,
            "ms",
            baseline="two raw Zenoh hops (relay)",
            baseline_value=base,
            target=f"ratio <= {limit}",
            met=value / base <= limit,
        )
    report.notes.append(
        f"{len(latencies)} poses timed, {missing} of {total} without a matching write; median "
        f"raw hop pair {statistics.median(baseline) * 1e3:.2f} ms"
    )
    return report


def run_fleet(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("fleet")
    best = 0
    rows = []
    for size in (int(s) for s in args.fleet_sizes.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            bench = Bench(Path(tmp))
            try:
                trucks = Trucks(bench, size, Path(tmp), args.per_process, args.plc_rate)
                latencies, total, missing = trucks.drive(args.fleet_seconds)
                trucks.close()
            except RuntimeError as error:
                rows.append(f"{size}: {error}")
                break
            finally:
                bench.close()
        p99 = percentile(latencies, 99) * 1e3 if latencies else float("inf")
        rows.append(f"{size} trucks: p99 {p99:.1f} ms, {missing}/{total} poses without a setpoint")
        if p99 > 20.0 or missing:
            break
        best = size
    report.figures["trucks_at_10hz"] = Figure(
        float(best), "trucks", target=">= 50 (p99 <= 20 ms, no loss)", met=best >= 50
    )
    report.notes += rows
    report.notes.append(
        f"{args.per_process} trucks per controller process and per plc process (one Zenoh session, a thread per "
        f"truck), plc loops at {args.plc_rate:g} Hz; poses published by the bench at 10 Hz per truck, PLCs "
        "emulated in the bench process (one asyncio loop), all on this machine"
    )
    return report


run = run_latency
