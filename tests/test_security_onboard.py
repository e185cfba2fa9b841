"""Trucks with routers of their own, secured (``forkfleet security init --truck-routers``): the identities and
rights a truck's router gets at the fleet's router, the ACL it holds itself, and both routers run from the files
the command writes, chained over mutual TLS on loopback: what the truck's processes may say reaches the fleet,
what they may not (another truck's keys, another role's) stops at one router or the other."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from schemas.acl import Fleet, grants, truck_access_control
from services.common.zenoh_config import free_port
from tests.conftest import Process, wait_for
from tests.test_security import Watch, secured
from tools import cli

VEHICLES = ("forklift-1", "forklift-2")


def test_a_truck_router_speaks_for_its_truck_and_no_other() -> None:
    fleet = Fleet(VEHICLES, onboard_routers=True)
    assert {"router/forklift-1", "blackbox/forklift-1", "router/forklift-2"} <= set(fleet.identities())
    assert "router/forklift-1" not in Fleet(VEHICLES).identities()
    router = grants("router/forklift-1", fleet)
    for role in ("localisation", "controller", "plc"):  # everything its processes may do, no more
        own = grants(f"{role}/forklift-1", fleet)
        assert set(own.put) <= set(router.put) and set(own.serve) <= set(router.serve), role
    says = [k for field in (router.put, router.serve, router.query, router.token) for k in field]
    assert not [k for k in says if "forklift-2" in k or k.startswith("fleet/_/")], says  # no heartbeat, no e-stop
    assert not [k for k in router.subscribe if "forklift-2" in k], router.subscribe
    assert "fleet/forklift-1/**" in grants("blackbox/forklift-1", fleet).subscribe

    onboard = truck_access_control(fleet, "forklift-1")
    subjects = {s["id"] for s in onboard["subjects"]}
    onboard_roles = ("localisation", "controller", "plc", "blackbox")
    assert subjects == {f"{r}/forklift-1" for r in onboard_roles} | {"sim", "router"}
    allowed = [(r["id"], k) for r in onboard["rules"] if r["flows"] == ["ingress"] for k in r["key_exprs"]]
    assert not [(who, k) for who, k in allowed if "forklift-2" in k], "the truck's router takes nothing of another's"
    with pytest.raises(ValueError):
        truck_access_control(Fleet(VEHICLES), "forklift-1")


def test_init_with_truck_routers_and_its_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"vehicles": list(VEHICLES)}))
    out = tmp_path / "sec"
    args = ["security", "init", "--fleet", str(site), "--out", str(out)]
    assert cli.main([*args, "--truck-routers", "tcp/10.0.0.1:7447"]) == 2
    assert "tls/ endpoints only" in capsys.readouterr().err
    assert cli.main([*args, "--truck-routers", "tls/10.0.0.1:7447", "--auth", "password"]) == 2
    assert "mutual TLS" in capsys.readouterr().err
    assert cli.main([*args, "--truck-routers", "tls/10.0.0.1:7447", "--host", "10.0.0.1"]) == 0
    config = json.loads((out / "router" / "forklift-2.json5").read_text())
    assert config["connect"]["endpoints"] == ["tls/10.0.0.1:7447"]
    assert config["transport"]["link"]["tls"]["connect_certificate"].endswith("router/forklift-2.pem")
    assert json.loads((out / "fleet.json").read_text())["onboard_routers"] is True
    fleet_acl = json.loads((out / "router.json5").read_text())["access_control"]
    assert "router/forklift-1" in {s["id"] for s in fleet_acl["subjects"]}


def test_chained_routers_carry_the_trucks_own_keys_only(tmp_path: Path) -> None:
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"vehicles": list(VEHICLES)}))
    out = tmp_path / "sec"
    fleet_port, truck_port = free_port(), free_port()
    upstream = f"tls/127.0.0.1:{fleet_port}"
    assert cli.main(["security", "init", "--fleet", str(site), "--out", str(out), "--truck-routers", upstream]) == 0
    fleet_router = Process(["router", "--secure", str(out), "--listen", upstream], tmp_path / "fleet-router.log")
    truck_config = str(out / "router" / "forklift-1.json5")
    truck_router = Process(
        ["router", "--config", truck_config, "--listen", f"tls/127.0.0.1:{truck_port}"], tmp_path / "truck-router.log"
    )
    sessions = []
    try:
        fleet_router.wait_output("listening on")
        truck_router.wait_output("listening on")
        recorder = Watch(secured(out, fleet_port, "recorder"))
        sessions.append(recorder.session)
        plc = secured(out, truck_port, "plc/forklift-1")
        sessions.append(plc)
        attempts = 10
        forged = ("fleet/forklift-2/feedback", "fleet/forklift-1/cmd")  # another truck's key; another role's
        own = "fleet/forklift-1/feedback"
        own_publisher = plc.declare_publisher(own)
        wait_for(lambda: own_publisher.matching_status.matching, 15, "the fleet's subscriber across both routers")
        for _ in range(attempts):
            own_publisher.put(b"{}")
            for key in forged:
                plc.put(key, b"{}")
        wait_for(lambda: recorder.saw(own) == attempts, 10, "the truck's own feedback at the fleet")
        time.sleep(0.5)  # a refused put is an absence: give a stray one time to arrive
        assert {key: recorder.saw(key) for key in forged} == dict.fromkeys(forged, 0)
        # The fleet's router, seen from the truck's as ``router`` by its certificate, is held to this truck too.
        fleet_side = secured(out, fleet_port, "dispatcher")
        sessions.append(fleet_side)
        onboard = Watch(secured(out, truck_port, "controller/forklift-1"), "fleet/forklift-1/estop")
        sessions.append(onboard.session)
        estop = fleet_side.declare_publisher("fleet/forklift-1/estop")
        wait_for(lambda: estop.matching_status.matching, 15, "the controller's subscriber across both routers")
        estop.put(b"{}")
        wait_for(lambda: onboard.saw("fleet/forklift-1/estop") == 1, 10, "the dispatcher's e-stop on board")
    finally:
        for session in sessions:
            session.close()
        truck_router.stop()
        fleet_router.stop()
