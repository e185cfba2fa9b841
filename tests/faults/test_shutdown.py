"""Clean shutdown: every service, multi-truck processes included, exits 0 on SIGTERM while two CPU hogs compete
for this machine's two cores (a multi-truck controller once exited -6, SIGABRT, on SIGTERM under load)."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from services.common.zenoh_config import free_port, free_port_block
from tests.conftest import Process, wait_for

TRUCKS = ("forklift-1", "forklift-2")
ROUNDS = 3


@pytest.fixture
def cpu_hogs() -> Iterator[None]:
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for hog in hogs:
        hog.kill()
        hog.wait(5)


def alive(session: Any) -> set[str]:
    return {str(r.ok.key_expr) for r in session.liveliness().get("fleet/*/alive/*", timeout=1.0) if r.ok}


@pytest.mark.timeout(240)
@pytest.mark.parametrize("round_", range(ROUNDS))
def test_every_service_exits_0_on_sigterm_under_cpu_load(
    round_: int,
    cpu_hogs: None,
    router: str,
    zsession: Any,
    spawn: Callable[..., Process],
    tmp_path: Path,
) -> None:
    base = free_port_block(2 * len(TRUCKS))
    common = ["--connect", router, "--log-level", "WARNING"]
    services = {
        "sim": spawn("sim", "serve", "--names", ",".join(TRUCKS), "--base-port", str(base), *common),
        "controller": spawn("controller", *(a for v in TRUCKS for a in ("--vehicle", v)), *common),
        "plc": spawn(
            "plc",
            *(
                a
                for i, v in enumerate(TRUCKS)
                for a in ("--vehicle", v, "--port", f"socket://127.0.0.1:{base + 2 * i + 1}")
            ),
            *common,
        ),
        "dispatcher": spawn("dispatcher", *common),
        "recorder": spawn("record", "--out", str(tmp_path / "rec"), *common),
        "router": spawn("router", "--listen", f"tcp/127.0.0.1:{free_port()}", "--connect", router),
    }
    for i, vehicle in enumerate(TRUCKS):
        services[f"localisation-{vehicle}"] = spawn(
            "localisation", "--vehicle", vehicle, "--port", f"socket://127.0.0.1:{base + 2 * i}", *common
        )
    expected = {f"fleet/{v}/alive/{s}" for v in TRUCKS for s in ("localisation", "controller", "plc")}
    expected |= {f"fleet/_/alive/{s}" for s in ("sim", "dispatcher", "recorder")}
    wait_for(lambda: expected <= alive(zsession), 60, "every service's token")
    # Let them work (poses flowing, commands, recording) for a number of poses that differs from round to round.
    seen: dict[str, int] = dict.fromkeys(TRUCKS, 0)

    def count(sample: Any) -> None:
        seen[str(sample.key_expr).split("/")[1]] += 1

    subscriber = zsession.declare_subscriber("fleet/*/cmd", count)
    wanted = 10 + 7 * round_
    wait_for(lambda: min(seen.values()) >= wanted, 30, f"{wanted} commands for each truck")
    subscriber.undeclare()
    order = ["controller", "plc", *[f"localisation-{v}" for v in TRUCKS], "dispatcher", "recorder", "sim", "router"]
    if round_ % 2:
        order.reverse()
    codes = {name: services[name].stop(signal.SIGTERM, timeout=20.0) for name in order}
    logs = {name: services[name].output()[-1500:] for name, code in codes.items() if code != 0}
    assert codes == dict.fromkeys(order, 0), logs
