"""End to end: the localisation process on a real router, reading the NAV200 emulator over TCP, through faults."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from schemas import ActuatorFeedback, Health, Pose2D, decode, now_ns
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator
from sim.nav200.session import Nav200Session
from sim.serial_link import TcpLink
from tests.conftest import Process, wait_for

VEHICLE = "forklift-1"


class Collector:
    def __init__(self) -> None:
        self.poses: list[tuple[float, Pose2D]] = []
        self.health: list[Health] = []
        self.lock = threading.Lock()

    def on_pose(self, sample: Any) -> None:
        with self.lock:
            self.poses.append((time.monotonic(), decode(Pose2D, sample.payload.to_bytes())))

    def on_health(self, sample: Any) -> None:
        with self.lock:
            self.health.append(decode(Health, sample.payload.to_bytes()))

    def poses_since(self, t: float) -> list[Pose2D]:
        with self.lock:
            return [p for when, p in self.poses if when >= t]

    def counter(self, name: str) -> int:
        with self.lock:
            return self.health[-1].counters.get(name, 0) if self.health else 0


@pytest.mark.timeout(90)
def test_localisation_publishes_valid_poses_through_every_fault(
    router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    pose = (2.0, 1.0, 0.3)
    emulator = Nav200Emulator(EmulatorConfig(seed=5), pose_source=lambda: pose)
    link = TcpLink(lambda: Nav200Session(emulator, line_rate=19200)).start()
    got = Collector()
    subs = [
        zsession.declare_subscriber(f"fleet/{VEHICLE}/pose", got.on_pose),
        zsession.declare_subscriber(f"fleet/{VEHICLE}/health/localisation", got.on_health),
    ]
    proc = spawn(
        "localisation",
        "--vehicle",
        VEHICLE,
        "--port",
        link.url,
        "--rate",
        "20",
        "--speed-input",
        "--connect",
        router,
        "--reply-timeout",
        "0.03",
    )
    try:
        wait_for(lambda: len(got.poses) >= 20, 20, "20 poses")
        alive = [str(r.ok.key_expr) for r in zsession.liveliness().get(f"fleet/{VEHICLE}/alive/*", timeout=2.0) if r.ok]
        assert alive == [f"fleet/{VEHICLE}/alive/localisation"]
        first = got.poses[0][1]
        assert first.source == "nav200" and first.x == pytest.approx(2.0, abs=0.05)

        # Low quality: no pose is published while the sensor reports 20 %.
        emulator.low_quality(1.0)
        spell = time.monotonic()
        time.sleep(0.9)
        assert got.poses_since(spell + 0.15) == []
        wait_for(lambda: len(got.poses_since(spell + 1.0)) >= 5, 5, "poses after the low-quality spell")
        wait_for(lambda: got.counter("invalid:low_quality") > 0, 3, "low-quality polls counted")

        # Silence, then line noise: the service keeps running and recovers.
        emulator.silence(0.8)
        time.sleep(1.0)
        emulator.config.bad_bcc = 0.5
        noisy = time.monotonic()
        # Each timeout (a bad reply, or a late one on a loaded machine: the reply timeout is 30 ms) costs the
        # driver a resync, 1 s of quiet line before it trusts a reply again; the bounds below leave room for a few.
        wait_for(lambda: len(got.poses_since(noisy)) >= 5, 10, "poses through a noisy line")
        emulator.config.bad_bcc = 0.0
        wait_for(
            lambda: got.counter("framing_errors") > 0 and got.counter("invalid:timeout") > 0,
            3,
            "timeouts and framing errors counted",
        )

        # The port vanishes and returns on the same address.
        link.stop()
        time.sleep(0.5)
        link.start()
        back = time.monotonic()
        # Back within the reopen backoff (≤ 0.5 s) and a start-up, plus a resync or two if a start-up times out.
        wait_for(lambda: len(got.poses_since(back)) >= 1, 5.0, "a pose after the port's return")
        wait_for(lambda: got.counter("reconnects") >= 1, 3, "the reconnect counted")

        # Speed input: the latest feedback speed reaches the sensor as PV.
        feedback = ActuatorFeedback(stamp=now_ns(), vehicle=VEHICLE, v=0.8, delta=0.0)
        for _ in range(5):
            zsession.put(f"fleet/{VEHICLE}/feedback", feedback.to_json())
            time.sleep(0.05)
        wait_for(
            lambda: emulator.last_speed is not None and abs(emulator.last_speed[0] - 0.8 * 0.955) < 0.05,
            3,
            "the measured speed fed to the sensor",
        )

        # Garbage on the bus is dropped and counted, never fatal.
        zsession.put(f"fleet/{VEHICLE}/feedback", b"{not json")
        wait_for(
            lambda: got.health and got.health[-1].rejected.get("malformed_json", 0) >= 1,
            3,
            "the malformed feedback counted",
        )
        assert proc.proc.poll() is None, proc.output()[-3000:]
        for _, p in got.poses:
            assert p.quality >= 40 and p.reflectors >= 3
        # Every pose received was counted as valid when sent (the last Health is up to 1 s = 20 polls old).
        assert got.health[-1].counters["valid_poses"] >= len(got.poses) - 20
    finally:
        for sub in subs:
            sub.undeclare()
        link.stop()
    assert proc.stop() == 0, proc.output()[-3000:]
