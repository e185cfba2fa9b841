"""The real stack's part of ``forkfleet bench traffic``: ``forkfleet up --site`` with 4 trucks, 3 minutes of random
station tasks sent through the CLI (the fast simulation's task stream and rule: a free truck takes the first task
of the stream it may, to a station no other truck stands at or is going to, docks, stays 5 s), then the recording
read back — collisions from the simulator's bumpers and fields, deadlocks from the ground truth (a truck with a
goal unmoved for 60 s) — and the task count against what the fast simulation predicts for the same tasks."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from services.common.site.layout import load_site
from services.common.zenoh_config import free_port, free_port_block
from tools.bench.report import BenchReport, Figure

TRUCKS = 4
SECONDS = 180.0
DWELL = 5.0
WITHIN = 0.2
"""The real stack's throughput is to be within this share of the fast simulation's prediction."""


def _cli(router: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args, "--connect", router],
                          capture_output=True, text=True, check=False, timeout=30)  # fmt: skip


def _status(router: str) -> dict[str, dict[str, Any]]:
    out = _cli(router, "status", "--json")
    if out.returncode != 0:
        return {}
    return {v["vehicle"]: v for v in json.loads(out.stdout)["vehicles"]}


def drive(router: str, stations: list[str], seed: int, seconds: float) -> list[tuple[float, str, str]]:
    """Random station tasks for ``seconds``: the stream of ``sim.traffic_sim`` (same seed), each free truck taking
    the first task of it the dispatcher accepts. The (time, truck, station) of every task sent."""
    stream = np.random.default_rng(seed + 7919)
    queue: deque[str] = deque()
    busy_until: dict[str, float] = {}
    current: dict[str, str] = {}
    standing: dict[str, str] = {}
    """The station each truck stands at since its task there ended (no task to it until the truck has gone)."""
    sent: list[tuple[float, str, str]] = []
    start = time.monotonic()
    while (now := time.monotonic() - start) < seconds:
        status = _status(router)
        for truck, v in sorted(status.items()):
            if v.get("goal_state") in ("accepted", "active"):
                continue
            if truck in current:  # its task just ended: it stays at the station (the forks' work)
                busy_until[truck] = now + DWELL
                standing[truck] = current.pop(truck)
            if now < busy_until.get(truck, 0.0):
                continue
            while len(queue) < 2 * TRUCKS:
                queue.append(stations[int(stream.integers(len(stations)))])
            for station in list(queue):
                if station in standing.values():
                    continue  # a truck stands there (this one: not its task): for later, as in the fast simulation
                answer = _cli(router, "goal", truck, "--station", station)
                if answer.returncode == 0:
                    queue.remove(station)
                    current[truck] = station
                    standing.pop(truck, None)
                    sent.append((now, truck, station))
                    break
        time.sleep(0.5)
    return sent


def read(folder: Path) -> dict[str, list[tuple[float, dict[str, Any]]]]:
    out: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    for path in sorted(folder.glob("*.mcap")):
        with path.open("rb") as f:
            for _, channel, message in make_reader(f).iter_messages():
                out.setdefault(channel.topic, []).append((message.log_time / 1e9, json.loads(message.data)))
    return out


def unmoved(recorded: dict[str, list[tuple[float, dict[str, Any]]]], truck: str) -> float:
    """The longest s the truck stood (truth within 5 cm) while it had a goal it was driving (not waiting for
    others at a station: a goal ``active``)."""
    active: list[tuple[float, float]] = []
    began = None
    for t, status in recorded.get(f"fleet/{truck}/goal/status", []):
        if status["state"] == "active" and began is None:
            began = t
        elif status["state"] in ("succeeded", "aborted", "canceled") and began is not None:
            active.append((began, t))
            began = None
    if began is not None:
        active.append((began, math.inf))
    longest, since, at = 0.0, None, None
    for t, pose in recorded.get(f"fleet/{truck}/truth", []):
        driving = any(a <= t <= b for a, b in active)
        here = (pose["x"], pose["y"])
        if not driving or at is None or math.hypot(here[0] - at[0], here[1] - at[1]) > 0.05:
            since, at = t, here
            continue
        assert since is not None
        longest = max(longest, t - since)
    return longest


def stack_figures(args: argparse.Namespace, report: BenchReport) -> None:
    from sim.traffic_sim import FloorConfig, run_floor

    site = load_site(args.site)
    data = json.loads(args.site.read_text())
    folder = Path(tempfile.mkdtemp(prefix="bench-traffic-"))
    router = f"tcp/127.0.0.1:{free_port()}"
    layout = (args.site.parent / data["layout"]).resolve()
    data |= {"vehicles": TRUCKS, "layout": str(layout), "router": router, "base_port": free_port_block(2 * TRUCKS)}
    (folder / "site.json").write_text(json.dumps(data))
    log = (folder / "up.log").open("wb")
    up = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "up", "--site", str(folder / "site.json"), "--record",
         str(folder / "rec"), "--logs", str(folder / "logs")],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while b"fleet up in" not in (folder / "up.log").read_bytes():
            if time.monotonic() > deadline or up.poll() is not None:
                report.figures["stack_tasks"] = Figure(None, "tasks", why=f"the stack did not come up ({folder})")
                return
            time.sleep(0.5)
        time.sleep(3.0)  # every truck's first pose at the dispatcher
        sent = drive(router, sorted(site.map_for(site.file.profile or "paper-truck").stations), 0, SECONDS)
        time.sleep(1.0)
    finally:
        os.killpg(up.pid, signal.SIGINT)
        up.wait(60)
        log.close()
    recorded = read(folder / "rec")
    done = sum(
        1
        for truck in {s[1] for s in sent}
        for _, status in recorded.get(f"fleet/{truck}/goal/status", [])
        if status["state"] == "succeeded"
    )
    collisions = sum(len(v) for k, v in recorded.items() if k.endswith("/collision"))
    stood = max((unmoved(recorded, f"forklift-{i + 1}") for i in range(TRUCKS)), default=0.0)
    predicted = run_floor(FloorConfig(site, trucks=TRUCKS, seed=0, duration=SECONDS, traffic=True)).tasks
    report.figures["stack_collisions"] = Figure(float(collisions), "bumper or field events", target="0",
                                                met=collisions == 0)  # fmt: skip
    report.figures["stack_longest_unmoved"] = Figure(stood, "s", target="< 60 (no deadlock)", met=stood < 60.0)
    ratio_ok = predicted > 0 and abs(done - predicted) <= WITHIN * predicted
    report.figures["stack_tasks"] = Figure(
        float(done), "tasks in 3 min", baseline="the fast simulation, same tasks", baseline_value=float(predicted),
        target=f"within {WITHIN:.0%} of the prediction", met=ratio_ok,
    )  # fmt: skip
    report.notes.append(f"the real stack's run: {folder} ({len(sent)} tasks sent)")
