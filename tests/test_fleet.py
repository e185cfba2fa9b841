"""End to end: ``forkfleet up`` (router, simulator, two trucks, dispatcher, recorder as real processes) driven
through the operator CLI, then the recording read back and replayed into Rerun."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from schemas import ActuatorFeedback, GoalStatus, decode, model_for_key
from services.common.zenoh_config import client_config, free_port_block
from tests.conftest import Process, free_port, wait_for
from tools import cli

TRUCKS = {"forklift-1": (0.0, 0.0, 0.0), "forklift-2": (0.0, 6.0, 0.0)}


def _holds(router: str) -> list[str] | None:
    """forklift-1's e-stop holds as ``forkfleet status`` shows them (``None``: not seen yet)."""
    done = subprocess.run([sys.executable, "-m", "tools.cli", "status", "--json", "--connect", router],
                          capture_output=True, text=True, check=False, timeout=30)  # fmt: skip
    if done.returncode != 0:
        return None
    vehicles = {v["vehicle"]: v for v in json.loads(done.stdout)["vehicles"]}
    return list(vehicles["forklift-1"]["estop_holds"]) if "forklift-1" in vehicles else None


def operator(capsys: pytest.CaptureFixture[str], router: str, *argv: str) -> tuple[int, str, str]:
    code = cli.main([*argv, "--connect", router])
    out, err = capsys.readouterr()
    return code, out, err


class Watch:
    def __init__(self, session: Any) -> None:
        self.status: list[GoalStatus] = []
        self.feedback: dict[str, ActuatorFeedback] = {}
        self.subs = [
            session.declare_subscriber("fleet/*/goal/status", self._status),
            session.declare_subscriber("fleet/*/feedback", self._feedback),
        ]

    def _status(self, sample: Any) -> None:
        self.status.append(decode(GoalStatus, sample.payload.to_bytes()))

    def _feedback(self, sample: Any) -> None:
        message = decode(ActuatorFeedback, sample.payload.to_bytes())
        self.feedback[message.vehicle] = message

    def final(self, goal_id: str) -> GoalStatus | None:
        return next(
            (s for s in self.status if s.goal_id == goal_id and s.state in ("succeeded", "aborted", "canceled")), None
        )

    def speed(self, vehicle: str) -> float:
        fb = self.feedback.get(vehicle)
        return abs(fb.v) if fb else 0.0


@pytest.fixture
def fleet(tmp_path: Path, spawn: Callable[..., Process]) -> tuple[str, Path, Process]:
    router = f"tcp/127.0.0.1:{free_port()}"
    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps({"vehicles": [{"vehicle": v, "start": list(p)} for v, p in TRUCKS.items()]}))
    config = tmp_path / "site.json"
    config.write_text(
        json.dumps(
            {
                "vehicles": list(TRUCKS),
                "router": router,
                "base_port": free_port_block(8),
                "scenario": str(scenario),
                "controller": {"workspace": [-20, 20, -20, 20]},
            }
        )
    )
    up = spawn("up", "--site", str(config), "--record", str(tmp_path / "rec"), "--logs", str(tmp_path / "logs"))
    up.wait_output("fleet up in", timeout=60)
    return router, tmp_path, up


@pytest.mark.timeout(300)
def test_fleet_goals_rejections_cancel_estop_any_status_and_the_recording(
    fleet: tuple[str, Path, Process], capsys: pytest.CaptureFixture[str], zsession_factory: Callable[[str], Any]
) -> None:
    router, tmp_path, up = fleet
    session = zsession_factory(router)
    watch = Watch(session)

    def known_poses() -> int:
        code, out, _ = operator(capsys, router, "status", "--json")
        return sum(v["pose"] is not None for v in json.loads(out)["vehicles"]) if code == 0 else 0

    wait_for(lambda: known_poses() == 2, 10, "the dispatcher to know both trucks' poses")
    code, out, _ = operator(capsys, router, "status", "--json")
    status = json.loads(out)
    assert code == 0 and [v["vehicle"] for v in status["vehicles"]] == ["forklift-1", "forklift-2"]
    assert all(v["services"] == ["controller", "localisation", "plc"] for v in status["vehicles"])

    code, out, _ = operator(capsys, router, "goal", "forklift-1", "--pose=500,0,0")
    assert code == 1 and "outside the workspace" in out
    code, out, _ = operator(capsys, router, "goal", "forklift-1", "--pose=1,0,0", "--tolerance=0.001,0.01")
    assert code == 1 and "tighter than the sensor can see" in out
    code, out, _ = operator(capsys, router, "goal", "forklift-9", "--pose=1,0,0")
    assert code == 1 and "unknown vehicle" in out

    # `any` picks the nearest idle truck: the goal is beside forklift-2.
    code, out, _ = operator(
        capsys, router, "goal", "any", "--pose=2.5,6.4,0", "--tolerance=0.05,0.05", "--json", "--id", "near-2"
    )
    assert code == 0 and json.loads(out)["vehicle"] == "forklift-2"

    # Both trucks reach their goals; the CLI waits for forklift-1's and exits 0 with the final errors.
    code, out, _ = operator(
        capsys,
        router,
        "goal",
        "forklift-1",
        "--pose=2.5,0.4,0",
        "--tolerance=0.05,0.05",
        "--wait",
        "--json",
        "--id",
        "reach-1",
        "--wait-timeout",
        "90",
    )
    result = json.loads(out.strip().splitlines()[-1])
    assert code == 0 and result["state"] == "succeeded", out
    assert result["error_position"] <= 0.05 and abs(result["error_heading"]) <= 0.05
    wait_for(lambda: watch.final("near-2") is not None, 60, "forklift-2's goal to end")
    near = watch.final("near-2")
    assert near is not None and near.state == "succeeded", near
    assert near.error_position is not None and near.error_position <= 0.05

    # Cancel stops a moving truck.
    operator(capsys, router, "goal", "forklift-1", "--pose=8,0.4,0", "--id", "far-1")
    wait_for(lambda: watch.speed("forklift-1") > 0.2, 20, "forklift-1 moving")
    code, out, _ = operator(capsys, router, "cancel", "forklift-1")
    assert code == 0 and "canceled" in out
    wait_for(lambda: watch.speed("forklift-1") == 0.0, 5, "forklift-1 stopped after the cancel")
    assert (final := watch.final("far-1")) is not None and final.state == "canceled"

    # E-stop stops a moving truck, holds it and is released.
    operator(capsys, router, "goal", "forklift-2", "--pose=8,6.4,0", "--id", "far-2")
    wait_for(lambda: watch.speed("forklift-2") > 0.2, 20, "forklift-2 moving")
    code, out, _ = operator(capsys, router, "estop", "forklift-2")
    assert code == 0 and "engaged" in out
    wait_for(lambda: watch.speed("forklift-2") == 0.0, 5, "forklift-2 stopped by the e-stop")
    assert watch.feedback["forklift-2"].status.estop
    assert (final := watch.final("far-2")) is not None and final.state == "aborted" and "e-stop" in final.reason
    code, _, _ = operator(capsys, router, "goal", "forklift-2", "--pose=3,6,0")
    assert code == 1
    code, out, _ = operator(capsys, router, "estop", "forklift-2", "--release")
    assert code == 0 and "released" in out
    wait_for(lambda: watch.feedback["forklift-2"].status.enabled, 5, "forklift-2 enabled after the release")

    for sub in watch.subs:
        sub.undeclare()
    assert up.stop() == 0, up.output()[-3000:]
    assert "stopped" in up.output()

    # The recording: one channel per key, JSON Schemas that parse, payloads that validate.
    files = sorted((tmp_path / "rec").glob("*.mcap"))
    assert files
    topics: dict[str, int] = {}
    with files[0].open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema" and json.loads(schema.data)["properties"]["schema"]["const"]
        for _, channel, message in reader.iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            model = model_for_key(channel.topic)
            if model is not None:
                model.model_validate_json(message.data)
    for vehicle in TRUCKS:
        for suffix in ("pose", "cmd", "state", "feedback", "truth", "goal/status", "health/plc"):
            assert topics.get(f"fleet/{vehicle}/{suffix}", 0) > 0, suffix
    assert topics["fleet/forklift-2/estop"] > 0
    with files[-1].open("rb") as stream:
        metadata = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    params = metadata["forkfleet.controller.forklift-1"]
    assert params["controller"] == "robust" and float(params["gains.k_v"]) == 0.5  # the default controller
    assert {"forkfleet.versions", "forkfleet.recorder", "forkfleet.fleet"} <= set(metadata)

    rrd = tmp_path / "run.rrd"
    code = cli.main(["replay", *map(str, files), "--save", str(rrd)])
    assert code == 0 and "rows sent" in capsys.readouterr().out
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True, check=False
    )
    assert verify.returncode == 0, verify.stderr[-2000:]
    printed = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", str(rrd)], capture_output=True, text=True, check=False
    ).stdout
    for entity in (
        "/fleet/forklift-1/pose",
        "/fleet/forklift-2/truth",
        "/fleet/forklift-1/state/rho",
        "/fleet/forklift-2/events",
        "/fleet/forklift-1/goal",
    ):
        assert entity in printed, entity


@pytest.fixture
def zsession_factory() -> Any:
    import zenoh

    sessions: list[Any] = []

    def open_session(endpoint: str) -> Any:
        session = zenoh.open(client_config(endpoint))
        sessions.append(session)
        return session

    yield open_session
    for session in sessions:
        session.close()


def test_cli_says_when_no_router_or_dispatcher_answers(capsys: pytest.CaptureFixture[str], router: str) -> None:
    code, _, err = operator(capsys, router, "status", "--timeout", "0.5")
    assert code == 3 and "no answer on fleet/_/dispatcher/status" in err
    code = cli.main(["status", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "0.5"])
    assert code == 3 and "cannot reach the Zenoh router" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["goal", "forklift-1", "--pose=1,2"], "must be X,Y,THETA"),
        (["goal", "Bad Id", "--pose=1,2,3"], "invalid vehicle id"),
        (["goal", "forklift-1", "--pose=1,2,3", "--tolerance=0.1"], "must be M,RAD"),
        (["estop"], "one of the arguments"),
        (["goal", "forklift-1", "--pose=1,2,3", "--timeout", "0"], "must be > 0"),
        (["cancel", "forklift-1", "--timeout", "61"], "must be at most 60 s"),
    ],
)
def test_operator_argument_errors(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2 and message in capsys.readouterr().err


def _children(marker: str) -> list[int]:
    """PIDs of processes whose command line contains ``marker`` (the test's unique router endpoint)."""
    found = subprocess.run(["pgrep", "-f", marker], capture_output=True, text=True, check=False).stdout.split()
    return [int(pid) for pid in found]


@pytest.mark.timeout(120)
def test_up_restarts_a_crashed_process_and_leaves_no_orphans(
    tmp_path: Path, spawn: Callable[..., Process], capsys: pytest.CaptureFixture[str]
) -> None:
    import os
    import signal

    router = f"tcp/127.0.0.1:{free_port()}"
    up = spawn("up", "--vehicles", "1", "--router", router, "--logs", str(tmp_path / "logs"))
    up.wait_output("fleet up in", timeout=60)
    assert cli.main(["check", "fleet/forklift-1/alive/controller", "--connect", router]) == 0
    assert cli.main(["check", "fleet/forklift-9/alive/controller", "--connect", router, "--timeout", "0.5"]) == 1
    assert "not alive: fleet/forklift-9/alive/controller" in capsys.readouterr().err
    victim = [pid for pid in _children(router) if "controller" in Path(f"/proc/{pid}/cmdline").read_text()]
    assert len(victim) == 1
    os.kill(victim[0], signal.SIGKILL)
    up.wait_output("controller-forklift-1 exited", timeout=10)
    up.wait_output("controller-forklift-1 restarted", timeout=15)
    wait_for(
        lambda: cli.main(["check", "fleet/forklift-1/alive/controller", "--connect", router]) == 0,
        20,
        "the restarted controller's token",
    )
    assert (tmp_path / "logs" / "controller-forklift-1.log").stat().st_size > 0
    # A dispatcher that crashes while it holds an e-stop: the one restarted in its place can release it.
    code, out, _ = operator(capsys, router, "estop", "forklift-1")
    assert code == 0 and "engaged" in out
    wait_for(lambda: _holds(router) == ["dispatcher"], 10, "forklift-1's controller to report the hold")
    (dispatcher,) = [pid for pid in _children(router) if "dispatcher" in Path(f"/proc/{pid}/cmdline").read_text()]
    os.kill(dispatcher, signal.SIGKILL)
    up.wait_output("dispatcher restarted", timeout=15)
    wait_for(lambda: cli.main(["check", "fleet/_/alive/dispatcher", "--connect", router]) == 0, 20, "its token")
    code, out, _ = operator(capsys, router, "estop", "forklift-1", "--release")
    assert code == 0 and "released" in out and "still held" not in out, out
    wait_for(lambda: _holds(router) == [], 10, "forklift-1's hold to be released")
    before = _children(router)
    assert len(before) >= 6  # router, sim, localisation, controller, plc, dispatcher
    assert up.stop(signal.SIGTERM) == 0
    wait_for(lambda: _children(router) == [], 10, "every child of forkfleet up to exit")
