"""docker-compose.yml cannot rot: its services' commands run here as local processes with the compose
environment (host names mapped to 127.0.0.1, the security volume to a folder, the zenohd router replaced by a
local one on the configuration the security service wrote, ports moved to free ones), and a goal is driven
through them with the operator CLI. The file is secure by default; the insecure override is checked too."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from services.common.zenoh_config import DATA_QUEUE_BATCHES, ZenohSettings, free_port, free_port_block
from tests.conftest import REPO, Process, wait_for
from tools import cli

COMPOSE = REPO / "docker-compose.yml"
INSECURE = REPO / "docker-compose.insecure.yml"
ROUTER_SIDE = ("zenohd", "security")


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
        if name not in ROUTER_SIDE and (not svc.get("profiles") or profiles & set(svc["profiles"]))
    }


def test_the_routers_settings_are_forkfleets_secure_or_not(tmp_path: Path) -> None:
    """The secure router runs the file `security init` writes (valid for the Zenoh we ship, TLS only, ACL on,
    forkfleet's queue setting); the insecure override's ``--cfg`` settings are valid and the same."""
    import zenoh

    zenohd = compose()["services"]["zenohd"]
    assert zenohd["command"] == ["-c", "/security/router.json5"]
    folder = _security_init(tmp_path)
    config = zenoh.Config.from_file(str(folder / "router.json5"))  # raises on what this Zenoh does not know
    assert json.loads(config.get_json("transport/link/tx/queue/size/data")) == DATA_QUEUE_BATCHES
    assert json.loads(config.get_json("access_control/enabled")) is True
    assert all(e.startswith("tls/") for e in json.loads(config.get_json("listen/endpoints")))
    command = yaml.safe_load(INSECURE.read_text())["services"]["zenohd"]["command"]
    pairs = dict(command[i + 1].split(":", 1) for i, part in enumerate(command) if part == "--cfg")
    plain = zenoh.Config()
    for key, value in pairs.items():
        plain.insert_json5(key, value)
    assert pairs == {"transport/link/tx/queue/size/data": str(DATA_QUEUE_BATCHES)}


def test_the_compose_file_is_complete_and_secure_by_default() -> None:
    data = compose()
    services = data["services"]
    assert re.fullmatch(r"eclipse/zenoh:1\.\d+\.\d+", services["zenohd"]["image"]), "pin the router image"
    assert services["zenohd"]["ports"] == ["127.0.0.1:7447:7447"], "TLS port on the host's loopback only"
    assert services["zenohd"]["healthcheck"]["test"][0] == "CMD-SHELL"
    default = default_services(data)
    commands = {svc["command"][0] for svc in default.values()}
    assert commands == {"sim", "localisation", "controller", "plc", "dispatcher", "record", "broker", "vda5050"}
    hardware = {n for n, s in services.items() if "hardware" in s.get("profiles", [])}
    assert {services[n]["command"][0] for n in hardware} == {"localisation", "controller", "plc"}
    for name in hardware:
        if services[name]["command"][0] in ("localisation", "plc"):
            assert services[name]["devices"], f"{name} must pass a serial device through"
            assert services[name]["group_add"], f"{name} must join the device's group"
            assert not any("sim:" in part for part in services[name]["command"])
    built = [name for name, svc in services.items() if "build" in svc]
    assert built == ["security"], f"one build of the image, not one per service: {built}"
    for name, svc in services.items():
        if name in ROUTER_SIDE:
            continue
        assert svc["environment"]["FORKFLEET_ZENOH_CONNECT"] == "tls/zenohd:7447", name
        assert svc["environment"]["FORKFLEET_TLS"] == "/security", name
        assert "security:/security:ro" in svc["volumes"], name
        if svc["command"][0] == "broker":  # no bus: its health is its port
            assert svc["healthcheck"]["test"][0] == "CMD-SHELL" and svc["ports"] == ["127.0.0.1:1883:1883"], name
            continue
        assert svc["healthcheck"]["test"][:3] == ["CMD", "forkfleet", "check"], name
    assert "tcp/" not in COMPOSE.read_text().replace("tcp/zenohd", "").split("services:", 1)[1]
    assert {"recordings", "security"} <= set(data["volumes"])
    assert any("/recordings" in v for v in services["recorder"]["volumes"])
    keys = services["dispatcher"]["command"][services["dispatcher"]["command"].index("--estop-keys") + 1]
    assert "dispatcher-state:/state" in services["dispatcher"]["volumes"] and keys.startswith("/state/")
    assert "dispatcher-state" in data["volumes"] and "/state" in dockerfile_text()
    insecure = yaml.safe_load(INSECURE.read_text())["services"]
    assert set(insecure) - {"zenohd"} == set(services) - set(ROUTER_SIDE), "the override covers every service"
    dockerfile = (REPO / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["forkfleet"]' in dockerfile and "pip install --no-compile -c constraints.txt ." in dockerfile
    assert "--groups dialout" in dockerfile


def dockerfile_text() -> str:
    return (REPO / "Dockerfile").read_text()


def _security_init(tmp_path: Path) -> Path:
    """The compose security service's command, its volume and fleet file mapped to local paths."""
    svc = compose()["services"]["security"]
    folder = tmp_path / "security"
    command = [
        str(part)
        .replace("/etc/forkfleet/fleet.json", str(REPO / "deploy" / "fleet.json"))
        .replace("/security", str(folder))
        for part in svc["command"]
    ]
    assert cli.main(command) == 0
    assert cli.main(command) == 0, "a second start keeps the certificates"
    return folder


@pytest.mark.timeout(240)
def test_the_compose_services_drive_a_goal_as_local_processes(
    spawn: Callable[..., Process], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import zenoh

    data = compose()
    folder = _security_init(tmp_path)
    capsys.readouterr()
    router = f"tls/127.0.0.1:{free_port()}"
    spawn("router", "--config", str(folder / "router.json5"), "--listen", router).wait_output("listening on")
    base = free_port_block(8)
    mqtt = free_port()
    sim_command = data["services"]["sim"]["command"]
    compose_base = int(sim_command[sim_command.index("--base-port") + 1])

    def local(part: str) -> str:
        part = re.sub(r"sim:(\d+)", lambda m: f"127.0.0.1:{int(m.group(1)) - compose_base + base}", part)
        part = part.replace("mqtt:1883", f"127.0.0.1:{mqtt}").replace("0.0.0.0:1883", f"127.0.0.1:{mqtt}")
        return part.replace("/recordings", str(tmp_path / "recordings")).replace("/state/", f"{tmp_path}/state/")

    (tmp_path / "state").mkdir()
    procs = []
    for name, svc in default_services(data).items():
        command = [local(str(part)) for part in svc["command"]]
        if command[0] == "sim":
            command[command.index("--base-port") + 1] = str(base)
            command[command.index("--host") + 1] = "127.0.0.1"
        env = {
            key: str(value).replace("tls/zenohd:7447", router).replace("/security", str(folder))
            for key, value in svc["environment"].items()
        }
        procs.append(spawn(*command, env=env, name=name))
    expected = {
        f"fleet/{v}/alive/{svc}" for v in ("forklift-1", "forklift-2") for svc in ("localisation", "controller", "plc")
    }
    expected |= {"fleet/_/alive/sim", "fleet/_/alive/dispatcher", "fleet/_/alive/recorder", "fleet/_/alive/vda5050"}
    session = zenoh.open(ZenohSettings(connect=(router,), tls=folder, identity="viewer").build())
    secure = ["--tls", str(folder), "--connect", router]

    def alive() -> set[str]:
        return {str(r.ok.key_expr) for r in session.liveliness().get("fleet/*/alive/*", timeout=1.0) if r.ok}

    try:
        wait_for(lambda: expected <= alive(), 60, "every compose service's liveliness token")
    finally:
        session.close()

    def dispatcher_ready() -> bool:
        code = cli.main(["status", "--json", *secure])
        out = capsys.readouterr().out
        return (
            code == 0
            and sum(len(v["services"]) == 3 and v["pose"] is not None for v in json.loads(out)["vehicles"]) == 2
        )

    wait_for(dispatcher_ready, 20, "the dispatcher to see both trucks")
    capsys.readouterr()
    code = cli.main(
        ["goal", "forklift-1", "--pose=-5.2,0.4,-1.414", "--tolerance=0.05,0.05", "--wait", "--json",
         "--wait-timeout", "90", *secure]
    )  # fmt: skip
    out = capsys.readouterr().out
    result = json.loads(out.strip().splitlines()[-1])
    assert code == 0 and result["state"] == "succeeded", out
    assert result["error_position"] <= 0.05
    from tests.vda5050_harness import Listener

    listener = Listener(mqtt, "uagv/v2/forkfleet/forklift-1/")
    try:  # the gateway, as its own identity on the secured bus, tells MQTT where the truck is
        wait_for(lambda: "agvPosition" in (listener.latest("state") or {}), 20, "forklift-1's VDA 5050 state")
        position = listener.latest("state")["agvPosition"]  # type: ignore[index]
        assert abs(position["x"] + 5.2) < 0.05 and abs(position["y"] - 0.4) < 0.05, position
    finally:
        listener.close()
    for proc in procs:
        assert proc.proc.poll() is None, f"{proc.args[0]} died: {proc.output()[-2000:]}"
    assert list((tmp_path / "recordings").glob("*.mcap")), "the recorder wrote to the mapped volume"
