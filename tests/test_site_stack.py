"""End to end on the reference warehouse: ``forkfleet up --site`` with two trucks, goals to stations and nodes
through the CLI, traffic control sharing the main aisle between them, refusals with their reasons, and the
recording read back: grants, the traffic view and the layout on the bus, no collision, the footprints (from the
simulator's truth) never nearer than the clearance."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from shapely.geometry import Polygon

from schemas.vehicle import PAPER_TRUCK
from services.common.site.geometry import footprint, outline
from services.common.zenoh_config import free_port, free_port_block
from tests.conftest import wait_for
from tools.bench.traffic_stack import read

SITES = Path(__file__).resolve().parents[1] / "deploy" / "sites"


def cli(*args: str, router: str, timeout: float = 150.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tools.cli", *args, "--connect", router],
        capture_output=True, text=True, check=False, timeout=timeout,
    )  # fmt: skip


@pytest.mark.timeout(300)
def test_two_trucks_share_the_warehouse_under_traffic_control(tmp_path: Path) -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    site = json.loads((SITES / "warehouse.site.json").read_text())
    site |= {"vehicles": 2, "layout": str(SITES / "warehouse.lif.json"), "router": router,
             "base_port": free_port_block(8)}  # fmt: skip
    site_file = tmp_path / "site.json"
    site_file.write_text(json.dumps(site))
    log = (tmp_path / "up.log").open("wb")
    up = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "up", "--site", str(site_file), "--record", str(tmp_path / "rec"),
         "--logs", str(tmp_path / "logs")],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    try:
        wait_for(lambda: b"fleet up in" in (tmp_path / "up.log").read_bytes(), 60, "the stack")
        wait_for(lambda: "idle" in cli("status", router=router).stdout, 20, "the dispatcher's traffic view")
        first = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "goal", "forklift-1", "--station", "S-C1", "--wait",
             "--wait-timeout", "150", "--connect", router, "--id", "to-c1"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        wait_for(lambda: "to-c1" in cli("status", router=router).stdout, 20, "forklift-1's goal")
        same = cli("goal", "forklift-2", "--station", "S-C1", router=router)
        assert same.returncode == 1 and "C1D is reserved by forklift-1" in same.stdout, same.stdout + same.stderr
        off = cli("goal", "forklift-2", "--pose=30,15,0", router=router)
        assert off.returncode == 1 and "more than 0.5 m from every node" in off.stdout and "D2" in off.stdout
        second = cli("goal", "forklift-2", "--station", "S-C2", "--wait", "--wait-timeout", "150", "--id", "to-c2",
                     router=router)  # fmt: skip
        assert second.returncode == 0, second.stdout[-2000:] + second.stderr[-2000:]
        out, _ = first.communicate(timeout=150)
        assert first.returncode == 0, out[-2000:]
        assert "succeeded on forklift-1" in out
        status = cli("status", "--json", router=router)
        vehicles = {v["vehicle"]: v for v in json.loads(status.stdout)["vehicles"]}
        assert vehicles["forklift-1"]["traffic"].startswith("idle")
        time.sleep(1.5)
    finally:
        os.killpg(up.pid, signal.SIGINT)
        up.wait(30)
        log.close()
    recorded = read(tmp_path / "rec")
    assert "fleet/forklift-1/grant" in recorded and "fleet/forklift-2/grant" in recorded
    assert "fleet/_/traffic" in recorded and "fleet/_/site" in recorded
    assert not [t for t in recorded if t.endswith("/collision")], "a collision or a field stop was recorded"
    grants = [g for _, g in recorded["fleet/forklift-2/grant"]]
    assert any(g["granted"] < len(g["steps"]) for g in grants)  # granted a part at a time, not all at once
    assert any("forklift-1" in str(g["reason"]) for g in grants)  # it waited for forklift-1 on the way
    # The footprints from the simulator's truth, sample by sample: never nearer than the clearance.
    corners = outline(PAPER_TRUCK)
    truth = {v: [(t, m) for t, m in recorded[f"fleet/{v}/truth"]] for v in ("forklift-1", "forklift-2")}
    other = truth["forklift-2"]
    least, j = math.inf, 0
    for t, pose in truth["forklift-1"]:
        while j + 1 < len(other) and other[j + 1][0] <= t:
            j += 1
        if abs(other[j][0] - t) > 0.15:  # s
            continue
        a: Polygon = footprint(corners, float(pose["x"]), float(pose["y"]), float(pose["theta"]))
        q = other[j][1]
        b = footprint(corners, float(q["x"]), float(q["y"]), float(q["theta"]))
        least = min(least, a.distance(b))
    assert least >= site.get("traffic", {}).get("clearance", 0.3) - 0.05, least
    # The report and the replay of the run draw its traffic.
    files = sorted(str(p) for p in (tmp_path / "rec").glob("*.mcap"))
    report = subprocess.run([sys.executable, "-m", "tools.cli", "report", *files, "--out", str(tmp_path / "report")],
                            capture_output=True, text=True, check=False)  # fmt: skip
    assert report.returncode == 0, report.stderr
    text = (tmp_path / "report" / "report.md").read_text()
    assert "## Traffic (layout warehouse)" in text and "- collisions: **0**" in text
    assert "| forklift-2 |" in text and (tmp_path / "report" / "traffic.png").is_file()
    rrd = tmp_path / "run.rrd"
    replay = subprocess.run([sys.executable, "-m", "tools.cli", "replay", *files, "--save", str(rrd)],
                            capture_output=True, text=True, check=False)  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    printed = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", str(rrd)], capture_output=True,
                             text=True, check=False)  # fmt: skip
    assert "/fleet/_/site/edges" in printed.stdout and "/fleet/_/site/keep_out" in printed.stdout
    assert "/fleet/forklift-2/grant" in printed.stdout
