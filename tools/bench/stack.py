"""The stack under ``forkfleet bench latency`` and ``bench fleet``: a router and the bench's session on it
(``Bench``), the raw-hop baseline (``RawHops``) and N trucks of real services or pass-through stand-ins, PLCs
emulated, poses published from the bench (``Trucks``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from schemas import DriveCommand, Goal, Pose2D, now_ns
from services.common.zenoh_config import ZenohSettings, free_port
from tools.bench.emulators import EmulatedPlcs, Stamps, first_after
from tools.bench.setpoints import UNCHANGED, CommandLog, Timings, code_at, pose_for

LATE = 1.0
"""s: a setpoint written later than this after its pose counts as lost (``Trucks.interleaved``)."""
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
        if args[1:3] == ["-m", "tools.bench.passthrough"]:  # a stand-in counts as the role it stands in for
            return next((role for role in ("controller", "plc") if role in args), "other")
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

    ``pass_through``: the stand-ins of ``tools.bench.passthrough`` instead, grouped ``per_process`` as the services
    are (``plc_rate`` and ``controller`` do not apply).
    """

    def __init__(
        self,
        bench: Bench,
        count: int,
        per_process: int = 1,
        plc_rate: float = 20.0,
        stamps: Stamps = "kernel",
        pass_through: bool = False,
        controller: str = "hybrid",
    ) -> None:
        self.names = [f"{'floor' if pass_through else 'bench'}-{i + 1}" for i in range(count)]
        self.emulators = EmulatedPlcs(self.names, stamps)
        urls = self.emulators.urls
        common = [*bench.connect_args(), "--log-level", "WARNING"]
        self.bench = bench
        spawned = len(bench.procs)
        if pass_through:
            for group in truck_groups(self.names, per_process).values():
                stand_in = [sys.executable, "-m", "tools.bench.passthrough", "--connect", bench.endpoint]
                stand_in += [a for n in group for a in ("--vehicle", n)]
                bench.spawn(raw=[*stand_in, "controller"])
                bench.spawn(raw=[*stand_in, "plc", *(a for n in group for a in ("--port", urls[n]))])
        else:
            for name, group in truck_groups(self.names, per_process).items():
                grouped = bench.tls is not None and len(group) > 1  # a group identity, as the ACL names it
                controller_id = ["--identity", f"controller/{name}"] if grouped else []
                plc_id = ["--identity", f"plc/{name}"] if grouped else []
                bench.spawn("controller", *(a for n in group for a in ("--vehicle", n)), *common, *controller_id)
                links = [a for n in group for a in ("--vehicle", n, "--port", urls[n])]
                bench.spawn("plc", *links, "--rate", f"{plc_rate:g}", *common, *plc_id)
        self.procs = bench.procs[spawned:]
        self.commands = CommandLog(bench.session, self.names)
        bench.wait_tokens({f"fleet/{n}/alive/{s}" for n in self.names for s in ("controller", "plc")})
        self.publishers = {n: bench.session.declare_publisher(f"fleet/{n}/pose") for n in self.names}
        self.controller = "pass-through" if pass_through else controller
        for name in self.names:
            goal = Goal(stamp=now_ns(), goal_id="bench", vehicle=name, x=0.0, y=0.0, theta=0.0, controller=controller)
            list(bench.session.get(f"fleet/{name}/goal", payload=goal.to_json(), timeout=5.0))
        deadline = time.monotonic() + 20
        while not self.emulators.all_enabled():  # the first commands make the enable edges
            if time.monotonic() > deadline:
                raise RuntimeError("the PLC emulators were not enabled")
            for publisher in self.publishers.values():
                publisher.put(pose_for(code_at(0) + 1)[1])  # next to the first timed pose
            time.sleep(0.1)

    def drive(self, seconds: float, rate: float = 10.0, warmup: float = 1.0) -> Timings:
        """Publish poses at ``rate`` per truck for ``warmup`` + ``seconds``; the timings of the last ``seconds``
        (the first second of a goal is the plc's enable sequence and the services' first calls, not the steady
        state measured)."""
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
                stamp, payload = pose_for(code)
                if k >= warmup_rounds:
                    sent.append((name, stamp, time.time()))
                self.publishers[name].put(payload)
            k += 1
            delay = begin + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        time.sleep(0.5)
        arrivals = self.emulators.arrivals()
        timings = Timings([], [], 0)
        for name, stamp, t_sent in sent:
            setpoint = self.commands.setpoint(name, stamp)
            if setpoint == UNCHANGED:
                timings.untimed += 1
                continue
            t_write = None if setpoint is None else first_after(arrivals[name].get(setpoint), t_sent)
            if t_write is None:
                timings.missing += 1
            else:
                timings.latencies.append(t_write - t_sent)
        return timings

    def interleaved(self, hops: RawHops, samples: int, period: float = 0.1, warmup: int = 0) -> Timings:
        """One truck's pose, then a baseline round trip, every ``period`` (localisation's default 10 Hz; the plc
        loops at its default 20 Hz); the first ``warmup`` poses and round trips are not kept. Each pose's write is
        looked up once all are sent, so a slow one is timed as slow, not counted as lost (a write is the pose's
        when it comes before the next pose that sets the same speed, and within ``LATE`` s)."""
        name = self.names[0]
        publisher = self.publishers[name]
        timings = Timings([], [], 0)
        sent: list[tuple[int, float]] = []
        for k in range(warmup + samples):
            stamp, payload = pose_for(code_at(k))  # encoded before the clock starts, as the baseline's payload is
            at = time.time()
            publisher.put(payload)
            time.sleep(period / 2)
            hop = hops.ping()
            if k >= warmup:
                sent.append((stamp, at))
                if hop is not None:
                    timings.baseline.append(hop)
            time.sleep(period / 2)
        time.sleep(LATE)
        arrivals = self.emulators.arrivals()[name]
        codes = [self.commands.setpoint(name, stamp) for stamp, _ in sent]
        for i, ((_, at), code) in enumerate(zip(sent, codes, strict=True)):
            if code == UNCHANGED:
                timings.untimed += 1
                continue
            again = next((t for (_, t), c in zip(sent[i + 1 :], codes[i + 1 :], strict=True) if c == code), None)
            before = min(at + LATE, again) if again is not None else at + LATE
            written = first_after(arrivals.get(code) if code is not None else None, at)
            if written is None or written >= before:
                timings.missing += 1
            else:
                timings.latencies.append(written - at)
        return timings

    def close(self) -> None:
        """Stop the trucks' processes and emulators (the bench's router and session stay)."""
        self.commands.close()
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
