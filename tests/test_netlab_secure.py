"""The secured site across hosts: ``NetLab(secure=True)``, two trucks in their namespaces, mutual TLS between
every router and process, the fleet router's ACL and each truck router's own.

A goal is driven across the TLS link; a truck's link is cut and healed (it rejoins over TLS); then forklift-1
is taken over: a process on it holding every one of its keys speaks, as its router, straight to the fleet's
router in forklift-2's name, and, as its plc, on its own router with a drive command. None of it gets through,
while the same session's own truck's message does. Root only (skipped otherwise, with the reason).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from schemas import DriveCommand, FleetHeartbeat, Goal, GoalStatus, Pose2D, now_ns
from tests.test_netlab import latest, liveliness_marks, messages, wait_for
from tools.lab.netlab import ROOT, NetLab, missing
from tools.lab.topology import Node, Topology

WHY = missing()
pytestmark = pytest.mark.skipif(WHY is not None, reason=WHY or "")

SPEAK = r"""
import json, os, sys, time
from pathlib import Path
import zenoh
from services.common.zenoh_config import ZenohSettings
endpoint, folder, identity, plan = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
settings = ZenohSettings(connect=(endpoint,), tls=Path(folder) if folder else None, identity=identity or None)
try:
    session = zenoh.open(settings.build())
except zenoh.ZError as error:
    print(json.dumps({"refused": str(error)[:200]}), flush=True)
    os._exit(0)
time.sleep(1.0)
for key, payload in plan.get("put", []):
    for _ in range(5):
        session.put(key, payload)
        time.sleep(0.05)
answers = {key: len([r for r in session.get(key, payload=p, timeout=2.0) if r.ok]) for key, p in plan.get("get", [])}
time.sleep(0.5)
print(json.dumps({"answers": answers}), flush=True)
os._exit(0)
"""
"""Open a session (as ``identity`` with ``folder``'s files, or with none), put and query what ``plan`` says."""


FORGED_EPOCH = 4_242_424_242
"""The forged drive command's epoch, to find it by (controllers draw theirs at random from 2^62)."""


def of(message: dict[str, Any], schema: str) -> bool:
    return bool(message.get("schema") == f"forkfleet.{schema}")


def speak(node: Node, endpoint: str, folder: Path | None, identity: str, plan: dict[str, Any]) -> dict[str, Any]:
    """Run ``SPEAK`` in ``node``'s namespace (its own environment: no lab credentials but those given)."""
    command = ["ip", "netns", "exec", node.netns, sys.executable, "-c", SPEAK, endpoint, str(folder or ""), identity]
    done = subprocess.run(
        [*command, json.dumps(plan)], capture_output=True, text=True, timeout=60, check=False, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-2000:]
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


@pytest.fixture
def secure_lab(tmp_path: Path) -> Iterator[NetLab]:
    topology = Topology(("forklift-1", "forklift-2"), tag="ffs")
    with NetLab(topology, tmp_path, secure=True) as lab:
        lab.start()
        lab.spawn(topology.fleet, "observer", ["status", "--watch", "0.1", "--json"])
        yield lab


def test_a_secured_site_drives_rejoins_and_keeps_a_taken_over_truck_to_itself(secure_lab: NetLab) -> None:
    lab, fleet = secure_lab, secure_lab.topology.fleet
    observed = lab.workdir / "logs" / "fleet-observer.log"

    def last(truck: str) -> dict[str, Any]:
        return latest(observed, truck)

    def online(truck: str) -> bool:
        return bool(last(truck).get("online")) and last(truck).get("pose") is not None

    wait_for(lambda: all(online(t) for t in lab.topology.trucks), 60, "both trucks online over TLS")
    assert "tls/" in (lab.security / "router" / "forklift-1.json5").read_text()
    sent = lab.cli(fleet, ["goal", "forklift-2", "--pose=3,3,0", "--id", "across-tls", "--wait"], timeout=90)
    assert sent.returncode == 0 and "succeeded" in sent.stdout, sent.stdout + sent.stderr

    cut_at = time.time_ns()
    lab.cut("forklift-1")
    wait_for(lambda: not last("forklift-1").get("online"), 10, "forklift-1 offline in the fleet's view")
    healed_at = time.time_ns()
    lab.heal("forklift-1")
    wait_for(lambda: online("forklift-1"), 30, "forklift-1 back over TLS")
    marks = liveliness_marks(lab.workdir / "logs" / "fleet-dispatcher.log")
    gone = min(t for t, v, _, alive in marks if v == "forklift-1" and not alive and t > cut_at)
    back = max(
        min(t for t, v, s, alive in marks if v == "forklift-1" and s == service and alive and t > healed_at)
        for service in ("localisation", "controller", "plc")
    )
    print(f"secured: forklift-1 offline seen {(gone - cut_at) / 1e9:.2f} s after the cut, "
          f"back {(back - healed_at) / 1e9:.2f} s after healing")  # fmt: skip

    # forklift-1 taken over: its router's certificate, used from its own namespace against the fleet's router.
    truck = lab.topology.truck("forklift-1")
    stamp = now_ns()
    own_truth = (
        Pose2D(stamp=stamp, x=42.25, y=0.0, theta=0.0, quality=100, reflectors=0, source="truth").to_json().decode()
    )
    forged = {
        "fleet/forklift-2/pose": Pose2D(
            stamp=stamp, x=77.5, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200"
        ),
        "fleet/forklift-2/goal/status": GoalStatus(
            stamp=stamp, vehicle="forklift-2", goal_id="forged-status", state="succeeded"
        ),
        "fleet/_/heartbeat": FleetHeartbeat(stamp=stamp, source="forged", seq=1),
    }
    goal = Goal(stamp=stamp, goal_id="forged-goal", vehicle="forklift-2", x=1.0, y=1.0, theta=0.0)
    plan = {
        "put": [["fleet/forklift-1/truth", own_truth], *([k, m.to_json().decode()] for k, m in forged.items())],
        "get": [["fleet/forklift-2/goal", goal.to_json().decode()]],
    }
    as_router = speak(truck, lab.fleet_endpoint(), lab.security, "router/forklift-1", plan)
    assert as_router == {"answers": {"fleet/forklift-2/goal": 0}}, as_router
    # ... and its plc's certificate on its own router, commanding its own drive (only its controller may).
    command = DriveCommand(
        stamp=now_ns(), vehicle="forklift-1", epoch=FORGED_EPOCH, seq=1, v=0.5, delta=0.0, mode="global", pose_stamp=1
    )
    drive = {"put": [["fleet/forklift-1/cmd", command.to_json().decode()]]}
    as_plc = speak(truck, lab.local, lab.security, "plc/forklift-1", drive)
    assert as_plc == {"answers": {}}, as_plc
    # Without a certificate the fleet's router takes no session at all.
    assert "refused" in speak(truck, lab.fleet_endpoint(), None, "", {}), "a session without a certificate"

    time.sleep(1.0)
    assert not lab.dead(), lab.dead()
    lab.close()  # the recorders finish their files
    at_fleet = messages(lab.recordings("fleet"), "")
    assert any(of(m, "Pose2D") and m["x"] == 42.25 for _, m in at_fleet), "the taken-over truck's own truth"
    everywhere = [*at_fleet, *(m for v in lab.topology.trucks for m in messages(lab.recordings(v), ""))]
    assert not [m for _, m in everywhere if of(m, "Pose2D") and m["x"] == 77.5], "a pose in forklift-2's name"
    assert not [m for _, m in everywhere if m.get("goal_id") in ("forged-status", "forged-goal")], "forged goal"
    assert not [m for _, m in everywhere if of(m, "FleetHeartbeat") and m["source"] == "forged"], "a truck's beat"
    forged_drive = [m for _, m in everywhere if of(m, "DriveCommand") and m["epoch"] == FORGED_EPOCH]
    assert not forged_drive, "a drive command from the plc's identity"
    statuses = messages(lab.recordings("forklift-2"), "/goal/status")
    assert any(s["goal_id"] == "across-tls" and s["state"] == "succeeded" for _, s in statuses)
