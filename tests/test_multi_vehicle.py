"""End to end: one ``controller`` process and one ``plc`` process serving three trucks each (one Zenoh session,
a thread per truck), on a real router, against PLC emulators over TCP: every truck's poses drive its own PLC."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from typing import Any

import pytest

from schemas import Goal, Pose2D, now_ns
from services.plc.registers import DEFAULT_MAP
from sim.plc.model import PlcModel
from sim.plc.server import EventLoopThread, PlcServer
from tests.conftest import Process, free_port, wait_for

TRUCKS = ("truck-a", "truck-b", "truck-c")


def speed_setpoint(model: PlcModel) -> float:
    return float(DEFAULT_MAP.decode("holding", model.holding_block())["speed_setpoint"])


def alive(session: Any) -> set[str]:
    return {str(r.ok.key_expr) for r in session.liveliness().get("fleet/*/alive/*", timeout=1.0) if r.ok}


@pytest.mark.timeout(90)
def test_one_process_per_service_serves_several_trucks(
    router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    loop = EventLoopThread()
    models = {name: PlcModel() for name in TRUCKS}
    servers = {n: PlcServer(m, listen=("127.0.0.1", free_port()), loop=loop, run_cycle=True) for n, m in models.items()}
    for server in servers.values():
        server.start()
    try:
        common = ["--connect", router]
        controller = spawn("controller", *(a for n in TRUCKS for a in ("--vehicle", n)), *common)
        plc = spawn("plc", *(a for n in TRUCKS for a in ("--vehicle", n, "--port", servers[n].url)), *common)
        expected = {f"fleet/{n}/alive/{s}" for n in TRUCKS for s in ("controller", "plc")}
        wait_for(lambda: expected <= alive(zsession), 20, "every truck's controller and plc token")
        # Each truck gets its own goal and poses at its own distance: its own PLC sees its own speed. (The
        # drives are enabled by the first commands: no command, no enable edge.)
        for name in TRUCKS:
            goal = Goal(stamp=now_ns(), goal_id=f"g-{name}", vehicle=name, x=0.0, y=0.0, theta=0.0, controller="hybrid")
            replies = [r.ok for r in zsession.get(f"fleet/{name}/goal", payload=goal.to_json(), timeout=5) if r.ok]
            assert replies and b'"accepted":true' in replies[0].payload.to_bytes()
        distance = {"truck-a": 0.4, "truck-b": 0.8, "truck-c": 1.2}
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            for name in TRUCKS:
                pose = Pose2D(stamp=now_ns(), x=-distance[name], y=0.0, theta=0.0, quality=90, reflectors=6,
                              source="nav200")  # fmt: skip
                zsession.put(f"fleet/{name}/pose", pose.to_json())
            time.sleep(0.1)
        assert all(m.enabled for m in models.values())
        speeds = {name: speed_setpoint(models[name]) for name in TRUCKS}
        # v = k_v ρ cos α with k_v = 0.5 (experiment gains), saturated at 1 m/s.
        assert speeds == {name: pytest.approx(0.5 * distance[name], abs=0.002) for name in TRUCKS}, speeds
        assert controller.stop(signal.SIGTERM) == 0
        assert plc.stop(signal.SIGTERM) == 0
        wait_for(lambda: not (expected & alive(zsession)), 10, "every token withdrawn")
    finally:
        for server in servers.values():
            server.stop()
        loop.stop()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plc", "--vehicle", "a", "--port", "socket://127.0.0.1:1", "--vehicle", "b"], "one --port per --vehicle"),
        (["plc", "--vehicle", "a", "--port", "loop://", "--vehicle", "a", "--port", "loop://"], "named twice"),
        (["controller", "--vehicle", "a", "--vehicle", "a"], "named twice"),
    ],
)
def test_several_trucks_argument_errors(args: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    from tools.cli import main

    assert main(args) == 2
    assert message in capsys.readouterr().err
