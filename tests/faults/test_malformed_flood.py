"""10,000 malformed payloads on every key a service subscribes to and every queryable it serves, on the running
stack of one truck: no service crashes, every payload is counted as rejected by every service that received it
(exactly: one count each), none is used (the truck never moves, no request is accepted)."""

from __future__ import annotations

import json
import random
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from schemas import DriveCommand, EStop, Health, Pose2D, decode, now_ns
from tools.bench.faultlab import VEHICLE, FaultLab

PER_KEY = 10_000
V = VEHICLE
SUBSCRIBERS: dict[str, tuple[str, ...]] = {
    f"fleet/{V}/pose": ("controller", "dispatcher"),
    f"fleet/{V}/cmd": ("plc",),
    f"fleet/{V}/estop": ("controller", "plc"),
    f"fleet/{V}/feedback": ("controller", "dispatcher", "localisation"),
    f"fleet/{V}/goal/status": ("dispatcher",),
    f"fleet/{V}/state": ("dispatcher",),
}
QUERYABLES: dict[str, str] = {
    f"fleet/{V}/goal": "controller",
    f"fleet/{V}/goal/cancel": "controller",
    "fleet/_/dispatcher/goal": "dispatcher",
    "fleet/_/dispatcher/mission": "dispatcher",
    "fleet/_/dispatcher/request": "dispatcher",
}


def malformed(rng: random.Random, n: int, valid: bytes) -> Iterator[bytes]:
    """``n`` payloads that must all be refused, of every kind seen in the wild (``valid`` is a good message of the
    key, for the near misses)."""
    good = json.loads(valid)
    kinds = [
        lambda: bytes(rng.randrange(256) for _ in range(rng.randint(0, 64))),
        lambda: valid[: rng.randint(1, len(valid) - 2)],
        lambda: Health(stamp=now_ns(), service="x", vehicle=V).to_json(),
        lambda: json.dumps({**good, "stamp": rng.choice([-1, "soon", 1.5, None, 2**64])}).encode(),
        lambda: json.dumps({**good, rng.choice(["a b", "ü/ñ", "x" * 200, "__proto__", ""]): 1}).encode(),
        lambda: json.dumps({**good, "schema": "forkfleet." + "Z" * rng.randint(1, 300)}).encode(),
        lambda: b"[" * 1000 + b"]" * 1000,
        lambda: rng.choice([b"", b"null", b"42", b'"text"', b"[]", b"{}"]),
        lambda: json.dumps({**good, "version": 99}).encode(),
        lambda: valid.replace(b'"stamp":', b'"stamp":NaN,"x_":', 1),
    ]
    for i in range(n):
        yield kinds[i % len(kinds)]()


VALID: dict[str, bytes] = {
    "pose": Pose2D(stamp=1, x=0.0, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200").to_json(),
    "cmd": DriveCommand(stamp=1, vehicle=V, epoch=1, seq=1, v=1.0, delta=0.0, mode="global", pose_stamp=1).to_json(),
    "estop": EStop(stamp=1, vehicle=V, engaged=False, source="x").to_json(),
}


LOAD_REASONS = frozenset({"stale_pose", "stale"})


class HealthWatch:
    def __init__(self, session: Any) -> None:
        self.latest: dict[str, Health] = {}
        self.sub = session.declare_subscriber("fleet/*/health/*", self._on)

    def _on(self, sample: Any) -> None:
        health = decode(Health, sample.payload.to_bytes())
        self.latest[health.service] = health

    def rejected(self, service: str) -> int:
        """Rejections of the flood's kinds (a real pose or command that the flood's load made late is refused as
        stale: counted too, but not the flood's)."""
        health = self.latest.get(service)
        if health is None:
            return -1
        return sum(v for k, v in health.rejected.items() if k not in LOAD_REASONS)

    def wait_settled(self, services: set[str], timeout: float = 60.0) -> dict[str, int]:
        """Each service's rejection total once it has stopped changing for two health periods."""
        end = time.monotonic() + timeout
        last: dict[str, int] = {}
        stable_since = time.monotonic()
        while time.monotonic() < end:
            now = {s: self.rejected(s) for s in services}
            if now != last:
                last, stable_since = now, time.monotonic()
            elif time.monotonic() - stable_since > 2.5 and all(v >= 0 for v in now.values()):
                return now
            time.sleep(0.1)
        raise AssertionError(f"health did not settle: {last}")


class QueryBurst:
    """Queries to one key, at most 100 outstanding (below the dispatcher's queue of 256: every one is answered)."""

    def __init__(self, session: Any, key: str) -> None:
        self.session, self.key = session, key
        self.replies: list[bytes] = []
        self.finished = 0
        self.done = threading.Event()
        self._outstanding = threading.Semaphore(100)
        self._lock = threading.Lock()

    def ask(self, payload: bytes) -> None:
        import zenoh

        self._outstanding.acquire()
        self.session.get(self.key, zenoh.handlers.Callback(self._reply, self._finish), payload=payload, timeout=10.0)

    def _reply(self, reply: Any) -> None:
        if reply.ok is not None:
            with self._lock:
                self.replies.append(reply.ok.payload.to_bytes())

    def _finish(self) -> None:
        self._outstanding.release()
        with self._lock:
            self.finished += 1
            if self.finished == PER_KEY:
                self.done.set()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultLab]:
    with FaultLab(Path(tmp_path_factory.mktemp("flood"))) as lab:
        yield lab


@pytest.mark.timeout(300)
def test_every_subscribed_key_and_queryable_counts_and_drops_10k_malformed_payloads(lab: FaultLab) -> None:
    import zenoh

    watch = HealthWatch(lab.session)
    services = {"controller", "plc", "dispatcher", "localisation"}
    before = watch.wait_settled(services)
    rng = random.Random(13)
    expected = dict.fromkeys(services, 0)
    for key, receivers in SUBSCRIBERS.items():
        valid = VALID.get(key.rsplit("/", 1)[-1], VALID["pose"])
        publisher = lab.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        for payload in malformed(rng, PER_KEY, valid):
            publisher.put(payload)
        publisher.undeclare()
        for service in receivers:
            expected[service] += PER_KEY
    replies: dict[str, list[bytes]] = {}
    for key, service in QUERYABLES.items():
        burst = QueryBurst(lab.session, key)
        for payload in malformed(rng, PER_KEY, VALID["pose"]):
            burst.ask(payload)
        assert burst.done.wait(60), f"{key}: {burst.finished} of {PER_KEY} queries finished"
        replies[key] = burst.replies
        expected[service] += PER_KEY
    after = watch.wait_settled(services)
    for service in services:
        reasons = {
            k: v for k, v in watch.latest[service].rejected.items() if not k.startswith(("invalid", "malformed"))
        }
        assert after[service] - before[service] == expected[service], (service, after[service], reasons)
    for key, answers in replies.items():
        assert len(answers) == PER_KEY, f"{key}: {len(answers)} replies"
        assert not any(b'"accepted":true' in a for a in answers), key
    assert lab.tokens() <= lab.alive(), "a service went away"
    assert max((abs(s.setpoint) for s in lab.between(0.0)), default=0.0) == 0.0, "the truck was commanded to move"
    assert all(lab.procs[name].poll() is None for name in ("localisation", "controller", "plc", "dispatcher"))
