"""``forkfleet bench latency`` (and the stack ``forkfleet bench fleet`` shares): a pose leaving localisation to the
setpoint leaving the plc service (two Zenoh hops plus the controller), against two raw Zenoh hops in the same run.

The bench stands in for localisation (it publishes ``Pose2D`` where the service would) and for the PLCs (PLC
emulators in a child process, ``tools.bench.emulators``); the real ``controller`` and ``plc`` processes run on a
real router. A setpoint has left the plc service when its Modbus frame reaches the emulator's socket:
``bench latency`` takes the kernel's receive stamp there (on loopback, the time of the service's ``send``),
``bench fleet`` the moment the emulator's pymodbus sees the bytes (later by the emulator's wake-up, with no relay
thread per truck). Each pose is placed so that its speed setpoint (mm/s) is unique, which ties every write to its
pose. The baseline: the same payload sizes bench → a relay process → bench, through the same router;
``bench latency`` takes one baseline sample between every two poses, so both see the same machine (a shared
2-core one) and the same bench process (emulator running). It then times pass-through stand-ins of the controller
and plc the same way (``tools.bench.passthrough``): the floor of such a pipeline, what validation, encoding and
pymodbus cost with none of forkfleet's logic.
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from schemas import DriveCommand, Goal, Pose2D, now_ns
from services.common.zenoh_config import ZenohSettings, free_port
from tools.args import positive_float, positive_int
from tools.bench.coldcache import cache_note
from tools.bench.emulators import EmulatedPlcs, Stamps, first_after
from tools.bench.report import BenchReport, Figure

RELAY = (
    "import sys, json, zenoh, threading\n"
    "from pathlib import Path\n"
    "from services.common.zenoh_config import ZenohSettings\n"
    "tls = Path(sys.argv[3]) if len(sys.argv) > 3 else None\n"
    "c = ZenohSettings(connect=tuple(json.loads(sys.argv[1])), tls=tls, identity='bench').build()\n"
    "s = zenoh.open(c); p = s.declare_publisher('bench/b')\n"
    "sub = s.declare_subscriber('bench/a', lambda x: p.put(sys.argv[2].encode()))\n"
    "print('relay up', flush=True); threading.Event().wait()\n"
)
CODES = 400


def code_at(k: int) -> int:
    """The setpoint code of the k-th pose: up and down a ramp of ``CODES``, 2 mm of ρ a pose (a sawtooth would
    jump back 0.8 m, a pose the controller refuses as implausible)."""
    phase = k % (2 * CODES)
    return 100 + (phase if phase < CODES else 2 * CODES - 1 - phase)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--latency-samples", type=positive_int, default=300)
    parser.add_argument(
        "--floor",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time pass-through stand-ins for the controller and plc (tools.bench.passthrough: decode, "
        "answer, write one Modbus frame; none of forkfleet's logic), the floor of this pipeline (default on)",
    )
    parser.add_argument(
        "--latency-tls",
        dest="latency_tls",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time the same truck secured (mutual TLS, the fleet's ACL) on a secured router, the cost of "
        "access control (default on)",
    )
    parser.add_argument(
        "--pose-rate",
        type=positive_float,
        default=10.0,
        help="poses per second in bench latency (default 10, localisation's rate; each is followed by a baseline "
        "round trip half a period later)",
    )


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


class Bench:
    """A router and the bench's own session on it; ``secure``: mutual TLS and the fleet's ACL (the trucks named
    ``vehicles``), every process connecting as its own identity and the bench as ``bench``."""

    def __init__(
        self, folder: Path, secure: bool = False, vehicles: tuple[str, ...] = ("bench-1",), per_process: int = 1
    ) -> None:
        import zenoh

        self.tls: Path | None = make_security(folder, vehicles, per_process) if secure else None
        self.endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_port()}"
        self.log = (folder / "bench.log").open("ab")
        self.procs: list[subprocess.Popen[bytes]] = []
        self.spawn("router", *(["--secure", str(self.tls)] if self.tls else []), "--listen", self.endpoint)
        config = ZenohSettings(connect=(self.endpoint,), tls=self.tls, identity="bench").build()
        end = time.monotonic() + 10
        while True:
            try:
                self.session = zenoh.open(config)
                break
            except zenoh.ZError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)

    def connect_args(self) -> list[str]:
        """What a service needs to reach this router (as its own identity, when secure)."""
        return ["--connect", self.endpoint, *(["--tls", str(self.tls)] if self.tls else [])]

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

    def cpu_seconds(self, extra: dict[str, int] | None = None) -> dict[str, float]:
        """CPU time so far by role: this process (the publisher), router, controllers, plcs, and ``extra``."""
        ticks = os.sysconf("SC_CLK_TCK")
        roles = [("bench", os.getpid()), *[(self._role(p), p.pid) for p in self.procs], *(extra or {}).items()]
        out = dict.fromkeys(["bench", "router", "controller", "plc", *(extra or {})], 0.0)
        for role, pid in roles:
            try:
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            except (FileNotFoundError, IndexError):
                continue
            if role in out:
                out[role] += (int(fields[11]) + int(fields[12])) / ticks
        return out

    @staticmethod
    def _role(proc: subprocess.Popen[bytes]) -> str:
        args = [str(a) for a in proc.args] if isinstance(proc.args, list) else []
        return args[3] if len(args) > 3 and args[1:3] == ["-m", "tools.cli"] else "other"

    def stop(self, procs: list[subprocess.Popen[bytes]]) -> None:
        """SIGTERM ``procs`` (SIGKILL after 10 s) and forget them."""
        for proc in reversed(procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        self.procs = [proc for proc in self.procs if proc not in procs]

    def close(self) -> None:
        self.session.close()
        self.stop(self.procs)
        self.log.close()


class RawHops:
    """The baseline: bench → relay process → bench, the payload sizes of a pose and a drive command."""

    def __init__(self, bench: Bench) -> None:
        pose = Pose2D(stamp=now_ns(), x=-1.0, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200")
        cmd = DriveCommand(
            stamp=now_ns(), vehicle="bench-1", epoch=1, seq=1, v=0.5, delta=0.0, mode="global", pose_stamp=1
        )
        self.pose = pose.to_json()
        tls = [str(bench.tls)] if bench.tls else []
        self.relay = bench.spawn(
            raw=[sys.executable, "-c", RELAY, json.dumps([bench.endpoint]), cmd.to_json().decode(), *tls]
        )
        self.got = threading.Event()
        self.received = 0.0
        self.subscriber = bench.session.declare_subscriber("bench/b", self._on_reply)
        self.publisher = bench.session.declare_publisher("bench/a")
        time.sleep(1.5)

    def _on_reply(self, sample: Any) -> None:
        self.received = time.perf_counter()
        self.got.set()

    def ping(self) -> float | None:
        """One round trip through the relay (s), or ``None`` without a reply within 1 s."""
        self.got.clear()
        sent = time.perf_counter()
        self.publisher.put(self.pose)
        return self.received - sent if self.got.wait(1.0) else None

    def close(self) -> None:
        self.subscriber.undeclare()
        self.publisher.undeclare()
        os.killpg(self.relay.pid, signal.SIGTERM)


class Trucks:
    """N trucks: controller and plc processes, PLC emulators in a child process, poses published from here.

    ``pass_through``: the stand-ins of ``tools.bench.passthrough`` instead, a pair per truck (``per_process`` and
    ``plc_rate`` do not apply).
    """

    def __init__(
        self,
        bench: Bench,
        count: int,
        per_process: int = 1,
        plc_rate: float = 20.0,
        stamps: Stamps = "kernel",
        pass_through: bool = False,
    ) -> None:
        self.names = [f"{'floor' if pass_through else 'bench'}-{i + 1}" for i in range(count)]
        self.emulators = EmulatedPlcs(self.names, stamps)
        urls = self.emulators.urls
        common = [*bench.connect_args(), "--log-level", "WARNING"]
        self.bench = bench
        spawned = len(bench.procs)
        if pass_through:  # one pair of stand-ins per truck
            for name in self.names:
                stand_in = [sys.executable, "-m", "tools.bench.passthrough", "--vehicle", name, "--connect"]
                bench.spawn(raw=[*stand_in, bench.endpoint, "controller"])
                bench.spawn(raw=[*stand_in, bench.endpoint, "plc", "--port", urls[name]])
        else:
            for name, group in truck_groups(self.names, per_process).items():
                controller = ["--identity", f"controller/{name}"] if bench.tls and len(group) > 1 else []
                plc = ["--identity", f"plc/{name}"] if bench.tls and len(group) > 1 else []
                bench.spawn("controller", *(a for n in group for a in ("--vehicle", n)), *common, *controller)
                links = [a for n in group for a in ("--vehicle", n, "--port", urls[n])]
                bench.spawn("plc", *links, "--rate", f"{plc_rate:g}", *common, *plc)
        self.procs = bench.procs[spawned:]
        bench.wait_tokens({f"fleet/{n}/alive/{s}" for n in self.names for s in ("controller", "plc")})
        self.publishers = {n: bench.session.declare_publisher(f"fleet/{n}/pose") for n in self.names}
        for name in self.names:
            # The paper's hybrid: its speed is k_v ρ, which is how a setpoint is tied to its pose (``pose_for``).
            goal = Goal(stamp=now_ns(), goal_id="bench", vehicle=name, x=0.0, y=0.0, theta=0.0, controller="hybrid")
            list(bench.session.get(f"fleet/{name}/goal", payload=goal.to_json(), timeout=5.0))
        deadline = time.monotonic() + 20
        while not self.emulators.all_enabled():  # the first commands make the enable edges
            if time.monotonic() > deadline:
                raise RuntimeError("the PLC emulators were not enabled")
            for publisher in self.publishers.values():
                publisher.put(pose_for(code_at(0) - 1))  # not a code the timing looks for
            time.sleep(0.1)

    def drive(self, seconds: float, rate: float = 10.0, warmup: float = 1.0) -> tuple[list[float], int, int]:
        """Publish poses at ``rate`` per truck for ``warmup`` + ``seconds``; returns latencies (s), poses sent and
        poses without a write, of the last ``seconds`` (the first second of a goal is the plc's enable sequence
        and the services' first calls, not the steady state measured)."""
        sent: list[tuple[str, int, float]] = []
        period = 1.0 / rate
        begin = time.monotonic()
        k = 0
        warmup_rounds = round(warmup * rate)
        # The trucks' sensors are not synchronised: truck i publishes at phase i / N of the period.
        slot = period / len(self.names)
        while time.monotonic() - begin < seconds + warmup:
            code = code_at(k)
            for i, name in enumerate(self.names):
                delay = begin + k * period + i * slot - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                payload = pose_for(code)
                if k >= warmup_rounds:
                    sent.append((name, code, time.time()))
                self.publishers[name].put(payload)
            k += 1
            delay = begin + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        time.sleep(0.5)
        arrivals = self.emulators.arrivals()
        latencies, missing = [], 0
        for name, code, t_sent in sent:
            t_write = first_after(arrivals[name].get(code), t_sent)
            if t_write is None:
                missing += 1
            else:
                latencies.append(t_write - t_sent)
        return latencies, len(sent), missing

    def interleaved(self, hops: RawHops, samples: int, period: float = 0.1) -> tuple[list[float], list[float], int]:
        """One truck's pose, then a baseline round trip, every ``period`` (localisation's default 10 Hz; the plc
        loops at its default 20 Hz): (latencies, baseline, poses unanswered)."""
        name = self.names[0]
        publisher = self.publishers[name]
        latencies, baseline, missing = [], [], 0
        for k in range(samples):
            code = code_at(k)
            payload = pose_for(code)  # encoded before the clock starts, as the baseline's payload is
            sent = time.time()
            publisher.put(payload)
            time.sleep(period / 2)
            written = self.emulators.arrival(name, code, after=sent)
            if written is None:
                missing += 1
            else:
                latencies.append(written - sent)
            hop = hops.ping()
            if hop is not None:
                baseline.append(hop)
            time.sleep(period / 2)
        return latencies, baseline, missing

    def close(self) -> None:
        """Stop the trucks' processes and emulators (the bench's router and session stay)."""
        for pub in self.publishers.values():
            pub.undeclare()
        self.bench.stop(self.procs)
        self.emulators.close()


def truck_groups(names: list[str], per_process: int) -> dict[str, list[str]]:
    """The trucks each controller and plc process serves, by group name."""
    return {f"group-{i // per_process + 1}": names[i : i + per_process] for i in range(0, len(names), per_process)}


def make_security(folder: Path, vehicles: tuple[str, ...], per_process: int = 1) -> Path:
    """Certificates and the router's ACL for ``vehicles`` (and their groups of ``per_process``, when more than
    one) and the bench's own identity, in ``folder/security``."""
    from schemas.acl import Fleet
    from tools.security import folder as security

    groups = truck_groups(list(vehicles), per_process) if per_process > 1 else {}
    fleet = Fleet(vehicles, groups=tuple((name, tuple(members)) for name, members in groups.items()), bench=True)
    out = folder / "security"
    security.make(out, fleet)
    return out


def pose_for(code: int) -> bytes:
    """A pose whose speed setpoint is ``code`` counts (ρ = 2 code mm, straight at the goal: v = k_v ρ)."""
    rho = 2.0 * code / 1000.0
    return Pose2D(stamp=now_ns(), x=-rho, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200").to_json()


WARMUP_POSES = 20


@dataclass(frozen=True)
class Timings:
    latencies: list[float]
    baseline: list[float]
    missing: int

    def note(self, what: str) -> str:
        return (
            f"{what}: {len(self.latencies)} poses timed, {self.missing} without a matching write; "
            f"{len(self.baseline)} baseline round trips interleaved with them, median "
            f"{statistics.median(self.baseline) * 1e3:.2f} ms"
        )


def secure_truck(folder: Path, args: argparse.Namespace) -> Timings:
    """The real services' truck again, every process on a secured router as its own identity."""
    secure_folder = folder / "secured"
    secure_folder.mkdir()
    bench = Bench(secure_folder, secure=True)
    try:
        hops = RawHops(bench)
        timings = timed_truck(bench, hops, args)
        hops.close()
    finally:
        bench.close()
    return timings


def timed_truck(bench: Bench, hops: RawHops, args: argparse.Namespace, pass_through: bool = False) -> Timings:
    """One truck (real services, or the pass-through stand-ins) timed pose by pose against interleaved raw
    hops; the first ``WARMUP_POSES`` of each are dropped."""
    trucks = Trucks(bench, 1, pass_through=pass_through)
    try:
        latencies, baseline, missing = trucks.interleaved(
            hops, args.latency_samples + WARMUP_POSES, period=1.0 / args.pose_rate
        )
    finally:
        trucks.close()
    return Timings(latencies[WARMUP_POSES:], baseline[WARMUP_POSES:], missing)


def run_latency(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("latency")
    with tempfile.TemporaryDirectory() as tmp:
        bench = Bench(Path(tmp))
        try:
            hops = RawHops(bench)
            stack = timed_truck(bench, hops, args)
            floor = timed_truck(bench, hops, args, pass_through=True) if args.floor else None
            hops.close()
        finally:
            bench.close()
        secured = secure_truck(Path(tmp), args) if args.latency_tls else None
    for q in (50, 99):
        value, base = percentile(stack.latencies, q) * 1e3, percentile(stack.baseline, q) * 1e3
        limit = 1.5 if q == 50 else 2.0
        report.figures[f"pose_to_setpoint_p{q}"] = Figure(
            value,
            "ms",
            baseline="two raw Zenoh hops (relay)",
            baseline_value=base,
            target=f"ratio <= {limit}",
            met=value / base <= limit,
        )
    report.notes.append(stack.note("controller and plc"))
    if floor is not None:
        for q in (50, 99):
            report.figures[f"pass_through_floor_p{q}"] = Figure(
                percentile(floor.latencies, q) * 1e3,
                "ms",
                baseline="two raw Zenoh hops (relay)",
                baseline_value=percentile(floor.baseline, q) * 1e3,
            )
        report.notes.append(floor.note("pass-through stand-ins (tools.bench.passthrough), after them"))
        over = statistics.median(stack.latencies) / statistics.median(floor.latencies)
        report.notes.append(f"the controller and plc take {over:.2f}× the stand-ins' time at p50 (their logic)")
    if secured is not None:
        for q in (50, 99):
            value, base = percentile(secured.latencies, q) * 1e3, percentile(stack.latencies, q) * 1e3
            report.figures[f"tls_cost_p{q}"] = Figure(
                value,
                "ms",
                baseline="the same truck without TLS, same run",
                baseline_value=base,
                target="ratio <= 1.1" if q == 50 else None,
                met=value / base <= 1.1 if q == 50 else None,
            )
        report.notes.append(secured.note("secured (mutual TLS, the ACL), after the others"))
    report.notes.append(
        f"poses at {args.pose_rate:g} Hz; a setpoint is timed by the kernel's receive stamp on the emulator's socket"
    )
    report.notes.append(cache_note(pause=1.0 / args.pose_rate))
    return report


run = run_latency
