"""Shared fixtures: free ports, a real Zenoh router process, client sessions, service processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from services.common.zenoh_config import client_config, free_port, free_port_block

REPO = Path(__file__).resolve().parents[1]


def wait_alive(session: Any, key: str, timeout: float = 10.0) -> None:
    """Wait until ``session`` sees the liveliness token ``key``: a service declares it once its subscriptions are
    up, and the router forwards the declarations in order, so a publisher's interest has arrived too."""

    def seen() -> bool:
        return any(r.ok for r in session.liveliness().get(key, timeout=1.0))

    wait_for(seen, timeout, f"the token {key}")


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, interval: float = 0.02) -> None:
    """Poll ``predicate`` until true; fail the test with ``what`` after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        threading.Event().wait(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Process:
    """A ``forkfleet`` subcommand run as its own process, output captured to a log file."""

    def __init__(self, args: list[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.args = args
        self.log_path = log
        self._log = log.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", *args],
            cwd=REPO,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})},
            start_new_session=True,
        )

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_output(self, text: str, timeout: float = 15.0) -> None:
        try:
            wait_for(lambda: text in self.output() or self.proc.poll() is not None, timeout, f"{text!r} in output")
        except AssertionError as error:
            raise AssertionError(f"{error}; {self.args[0]} said: {self.output()[-3000:]}") from None
        assert text in self.output(), f"{self.args[0]} exited: {self.output()[-2000:]}"

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Callable[..., Process]]:
    procs: list[Process] = []

    def start(*args: str, env: dict[str, str] | None = None, name: str | None = None) -> Process:
        proc = Process(list(args), tmp_path / f"{name or args[0]}-{len(procs)}.log", env)
        procs.append(proc)
        return proc

    yield start
    for proc in reversed(procs):
        proc.stop()


@pytest.fixture
def router(spawn: Callable[..., Process]) -> str:
    """A real Zenoh router process on a free loopback port; returns its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spawn("router", "--listen", endpoint).wait_output("listening on")
    return endpoint


@pytest.fixture
def zsession(router: str) -> Iterator[Any]:
    """A client session on the test's router."""
    import zenoh

    session = zenoh.open(client_config(router))
    yield session
    session.close()


@pytest.fixture(scope="session")
def stack_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short real stack run: forklift-2 reverses onto a goal behind it (robust), forklift-1 drives ahead."""
    out = tmp_path_factory.mktemp("stack")
    scenario = out / "scenario.json"
    scenario.write_text(
        json.dumps(
            {"vehicles": [{"vehicle": "forklift-1", "start": [0, 0, 0]}, {"vehicle": "forklift-2", "start": [0, 6, 0]}]}
        )
    )
    router = f"tcp/127.0.0.1:{free_port()}"
    config = out / "site.json"
    config.write_text(
        json.dumps(
            {
                "vehicles": ["forklift-1", "forklift-2"],
                "router": router,
                "base_port": free_port_block(8),
                "scenario": str(scenario),
            }
        )
    )
    log = (out / "up.log").open("wb")
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.cli",
            "up",
            "--site",
            str(config),
            "--record",
            str(out / "rec"),
            "--logs",
            str(out / "logs"),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        wait_for(lambda: b"fleet up in" in (out / "up.log").read_bytes(), 60, "the stack")
        # The heading the laws leave at rest after reversing is still open (issue 3): the goal behind asks 0.2 rad.
        for vehicle, pose_arg, controller, tolerance in (
            ("forklift-2", "--pose=-2,6,0", "robust", "--tolerance=0.08,0.2"),
            ("forklift-1", "--pose=2.5,0.4,0", "hybrid", "--tolerance=0.08,0.08"),
        ):
            goal = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "tools.cli",
                    "goal",
                    vehicle,
                    pose_arg,
                    tolerance,
                    "--controller",
                    controller,
                    "--wait",
                    "--wait-timeout",
                    "90",
                    "--connect",
                    router,
                    "--id",
                    f"rec-{vehicle}",
                ],
                capture_output=True,
                text=True,
                check=False,
            )
            assert goal.returncode == 0, f"{goal.stdout[-1500:]}\n{goal.stderr[-1500:]}"
        time.sleep(1.0)
    finally:
        import os

        os.killpg(up.pid, signal.SIGINT)
        up.wait(30)
        log.close()
    return out / "rec"
