"""docker-compose.yml cannot rot: its services' commands run here as local processes with the compose
environment (host names mapped to 127.0.0.1, the zenohd router replaced by a local one, ports moved to free
ones), and a goal is driven through them with the operator CLI."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from services.common.zenoh_config import DATA_QUEUE_BATCHES, apply_queue_defaults, free_port_block
from tests.conftest import REPO, Process, wait_for
from tools import cli

COMPOSE = REPO / "docker-compose.yml"


def compose() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return data


def default_services(data: dict[str, Any]) -> dict[str, Any]:
    """What `docker compose up` starts with the .env default profile (sim), the router aside."""
    env = dict(
        line.split("=", 1) for line in (REPO / ".env").read_text().splitlines() if line and not line.startswith("#")
    )
    profiles = set(env["COMPOSE_PROFILES"].split(","))
    return {
        name: svc
        for name, svc in data["services"].items()
        if name != "zenohd" and (not svc.get("profiles") or profiles & set(svc["profiles"]))
    }


def test_the_compose_router_runs_with_forkfleet_transport_settings() -> None:
    """zenohd's ``--cfg KEY:VALUE`` settings are valid for the Zenoh we ship and are the ones our sessions use."""
    import zenoh

    command = compose()["services"]["zenohd"]["command"]
    pairs = [command[i + 1] for i, part in enumerate(command) if part == "--cfg"]
    settings = dict(pair.split(":", 1) for pair in pairs)
    assert settings == {"transport/link/tx/queue/size/data": str(DATA_QUEUE_BATCHES)}
    config = zenoh.Config()
    for key, value in settings.items():
        config.insert_json5(key, value)  # raises on a key or value this Zenoh does not know
    ours = zenoh.Config()
    apply_queue_defaults(ours)
    assert json.loads(ours.get_json("transport/link/tx/queue/size/data")) == DATA_QUEUE_BATCHES


def test_the_compose_file_is_complete() -> None:
    data = compose()
    services = data["services"]
    assert services["zenohd"]["image"].startswith("eclipse/zenoh:1.")
    assert re.fullmatch(r"eclipse/zenoh:1\.\d+\.\d+", services["zenohd"]["image"]), "pin the router image"
    default = default_services(data)
    commands = {svc["command"][0] for svc in default.values()}
    assert commands == {"sim", "localisation", "controller", "plc", "dispatcher", "record"}
    hardware = {n for n, s in services.items() if "hardware" in s.get("profiles", [])}
    assert {services[n]["command"][0] for n in hardware} == {"localisation", "controller", "plc"}
    for name in hardware:
        if services[name]["command"][0] in ("localisation", "plc"):
            assert services[name]["devices"], f"{name} must pass a serial device through"
            assert not any("sim:" in part for part in services[name]["command"])
    for name, svc in services.items():
        if name != "zenohd":
            assert "tcp/zenohd:7447" in svc["environment"]["FORKFLEET_ZENOH_CONNECT"]
            assert svc["healthcheck"]["test"][:3] == ["CMD", "forkfleet", "check"], name
    assert "recordings" in data["volumes"]
    assert any("/recordings" in v for v in services["recorder"]["volumes"])
    dockerfile = (REPO / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["forkfleet"]' in dockerfile and "pip install ." in dockerfile


@pytest.mark.timeout(240)
def test_the_compose_services_drive_a_goal_as_local_processes(
    spawn: Callable[..., Process], router: str, zsession: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = compose()
    base = free_port_block(8)
    sim_command = data["services"]["sim"]["command"]
    compose_base = int(sim_command[sim_command.index("--base-port") + 1])

    def local(part: str) -> str:
        part = re.sub(r"sim:(\d+)", lambda m: f"127.0.0.1:{int(m.group(1)) - compose_base + base}", part)
        return part.replace("/recordings", str(tmp_path / "recordings"))

    procs = []
    for name, svc in default_services(data).items():
        command = [local(str(part)) for part in svc["command"]]
        if command[0] == "sim":
            command[command.index("--base-port") + 1] = str(base)
            command[command.index("--host") + 1] = "127.0.0.1"
        env = {key: str(value).replace("tcp/zenohd:7447", router) for key, value in svc["environment"].items()}
        procs.append(spawn(*command, env=env, name=name))
    expected = {
        f"fleet/{v}/alive/{svc}" for v in ("forklift-1", "forklift-2") for svc in ("localisation", "controller", "plc")
    }
    expected |= {"fleet/_/alive/sim", "fleet/_/alive/dispatcher", "fleet/_/alive/recorder"}

    def alive() -> set[str]:
        return {str(r.ok.key_expr) for r in zsession.liveliness().get("fleet/*/alive/*", timeout=1.0) if r.ok}

    wait_for(lambda: expected <= alive(), 60, "every compose service's liveliness token")

    def dispatcher_ready() -> bool:
        code = cli.main(["status", "--json", "--connect", router])
        out = capsys.readouterr().out
        return (
            code == 0
            and sum(len(v["services"]) == 3 and v["pose"] is not None for v in json.loads(out)["vehicles"]) == 2
        )

    wait_for(dispatcher_ready, 20, "the dispatcher to see both trucks")
    capsys.readouterr()
    code = cli.main(
        [
            "goal",
            "forklift-1",
            "--pose=-5.2,0.4,-1.414",
            "--tolerance=0.05,0.05",
            "--wait",
            "--json",
            "--wait-timeout",
            "90",
            "--connect",
            router,
        ]
    )
    out = capsys.readouterr().out
    result = json.loads(out.strip().splitlines()[-1])
    assert code == 0 and result["state"] == "succeeded", out
    assert result["error_position"] <= 0.05
    for proc in procs:
        assert proc.proc.poll() is None, f"{proc.args[0]} died: {proc.output()[-2000:]}"
    assert list((tmp_path / "recordings").glob("*.mcap")), "the recorder wrote to the mapped volume"
