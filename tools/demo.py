"""``forkfleet demo``: the whole stack on the simulator, two goals driven, recorded, converted for Rerun.

Examples::

    forkfleet demo                     # writes demo-out/
    forkfleet demo --out /tmp/demo --controller-2 global
    forkfleet demo --site deploy/sites/warehouse.site.json    # two trucks to two stations, under traffic control

Truck 1 drives the paper's experiment (from (−5.47, 2.19, −1.414) to the origin); truck 2 gets a goal behind
it. With ``--site``, the trucks start in the site's parking and go to two stations of one aisle, along the same
main aisle: traffic control grants them their routes in turn. Every topic is recorded to MCAP, the recording is
converted to ``demo.rrd`` (open it with ``rerun``), and a summary of final errors is printed, measured on the
simulator's ground truth.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from schemas import DispatchReply, Goal, GoalStatus, MessageRejected, PlaceGoal, decode, now_ns
from schemas.keys import DISPATCH_GOAL, DISPATCH_PLACE
from services.common.numeric import wrap_angle
from services.common.zenoh_config import client_config, free_port
from tools.replay.read import ReadReport, read_files

GOALS = {
    "forklift-1": ((0.0, 0.0, 0.0), "the paper's experiment goal"),
    "forklift-2": ((-2.5, 6.0, 0.0), "a goal 2.5 m behind the truck"),
}


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("demo-out"), help="output folder (default demo-out)")
    parser.add_argument("--controller-1", default="hybrid", help="controller for truck 1 (default hybrid)")
    parser.add_argument(
        "--controller-2",
        default="robust",
        help="controller for truck 2 (default robust: the paper's law cannot reverse onto a goal behind)",
    )
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the goals (150 with --site)")
    parser.add_argument("--site", type=Path, help="a site file with a layout: the trucks go to two of its stations")
    parser.add_argument(
        "--secure", action="store_true", help="the whole demo secured: mutual TLS and the ACL (certificates in OUT)"
    )
    return parser


def _session(endpoint: str, security: Path | None) -> Any:
    import zenoh

    if security is None:
        return zenoh.open(client_config(endpoint))
    from services.common.zenoh_config import ZenohSettings
    from tools.ops.client import OPERATOR

    return zenoh.open(ZenohSettings(connect=(endpoint,), tls=security, identity=OPERATOR).build())


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for old in (out / "recordings").glob("*.mcap"):
        old.unlink()
    security = (out / "security").resolve() if args.secure else None
    router = f"{'tls' if security else 'tcp'}/127.0.0.1:{free_port()}"
    site = _demo_site(args.site, out, router) if args.site else None
    timeout = max(args.timeout, 150.0) if site else args.timeout
    up_log = (out / "up.log").open("wb")
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.cli",
            "up",
            "--router",
            router,
            "--record",
            str(out / "recordings"),
            "--logs",
            str(out / "logs"),
            *(["--secure", str(security)] if security else []),
            *(["--site", str(site)] if site else []),
        ],
        stdout=up_log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    finals: dict[str, GoalStatus] = {}
    controllers = {"forklift-1": args.controller_1, "forklift-2": args.controller_2}
    try:
        deadline = time.monotonic() + 60
        while b"fleet up in" not in (out / "up.log").read_bytes():
            if up.poll() is not None or time.monotonic() > deadline:
                print((out / "up.log").read_text()[-3000:], file=sys.stderr)
                print("forkfleet demo: the stack did not come up", file=sys.stderr)
                return 1
            time.sleep(0.2)
        print(next(line for line in (out / "up.log").read_text().splitlines() if "fleet up in" in line))
        with _session(router, security) as session:

            def on_status(sample: Any) -> None:
                try:
                    status = decode(GoalStatus, sample.payload.to_bytes())
                except MessageRejected:
                    return
                if status.goal_id.startswith("demo-") and status.state in ("succeeded", "aborted", "canceled"):
                    finals[status.vehicle] = status

            sub = session.declare_subscriber("fleet/*/goal/status", on_status)
            if site is not None:
                time.sleep(2.0)  # the trucks' first poses at the dispatcher
                _station_goals(session, controllers, timeout)
            for vehicle, ((x, y, theta), text) in ({} if site else GOALS).items():
                goal = Goal(
                    stamp=now_ns(),
                    goal_id=f"demo-{vehicle}",
                    vehicle=vehicle,
                    x=x,
                    y=y,
                    theta=theta,
                    tolerance_position=0.05,
                    tolerance_heading=0.05,
                    controller=controllers[vehicle],
                    timeout=timeout,
                )
                replies = [r.ok for r in session.get(DISPATCH_GOAL.key("_"), payload=goal.to_json(), timeout=5) if r.ok]
                answer = decode(DispatchReply, replies[0].payload.to_bytes()) if replies else None
                state = "accepted" if answer and answer.accepted else f"refused: {answer.reason if answer else '?'}"
                print(f"{vehicle}: goal ({x:g}, {y:g}, {theta:g}) — {text}, {controllers[vehicle]} controller: {state}")
            end = time.monotonic() + timeout + 10
            while len(finals) < len(GOALS) and time.monotonic() < end:
                time.sleep(0.5)
            time.sleep(1.5)  # a last second of settled data in the recording
            sub.undeclare()
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGINT)
            up.wait(30)
        up_log.close()
    files = sorted((out / "recordings").glob("*.mcap"))
    rrd = out / "demo.rrd"
    subprocess.run([sys.executable, "-m", "tools.cli", "replay", *map(str, files), "--save", str(rrd)], check=False)
    summary = summarize(files, finals)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print()
    print(f"{'vehicle':11s} {'goal':22s} {'state':10s} {'error (truth)':>20s} {'time':>7s}  reason")
    for vehicle, row in summary["vehicles"].items():
        err = row["truth_error"]
        error = "—" if err is None else f"{err['position']:.3f} m, {math.degrees(err['heading']):+.2f}°"
        duration = "—" if row["duration"] is None else f"{row['duration']:.1f} s"
        print(f"{vehicle:11s} {row['goal']:22s} {row['state']:10s} {error:>20s} {duration:>7s}  {row['reason']}")
    print(
        f"\nrecording: {', '.join(map(str, files))}\nrerun:     {rrd} (open with: rerun {rrd})\n"
        f"summary:   {out / 'summary.json'}\nlogs:      {out / 'logs'}"
    )
    rows = summary["vehicles"].values()
    if any(row["state"] != "succeeded" for row in rows):
        print(
            "\nA goal that ends outside its tolerance is reported, not hidden: the paper's hybrid law can leave "
            "the heading off at rest (the robust mode arrives; see forkfleet paper)."
        )
    # The demo succeeds when the stack ran end to end: every goal reached a final state, recorded and converted.
    complete = all(row["state"] in ("succeeded", "aborted", "canceled") for row in rows)
    return 0 if complete and files and rrd.is_file() else 1


STATIONS = {"forklift-1": "S-C1", "forklift-2": "S-C2"}
"""With ``--site``: two stations of one aisle, reached along the same main aisle."""


def _demo_site(site: Path, out: Path, router: str) -> Path:
    """The site file for the demo: two trucks, the demo's router, the layout found from where it is."""
    data = json.loads(site.read_text())
    data |= {"vehicles": list(GOALS), "router": router, "layout": str((site.parent / data["layout"]).resolve())}
    data.pop("base_port", None)
    path = out / "site.json"
    path.write_text(json.dumps(data))
    return path


def _station_goals(session: Any, controllers: dict[str, str], timeout: float) -> None:
    for vehicle, station in STATIONS.items():
        goal = PlaceGoal(stamp=now_ns(), goal_id=f"demo-{vehicle}", vehicle=vehicle, station=station,
                         tolerance_position=0.05, tolerance_heading=0.05, controller=controllers[vehicle])  # fmt: skip
        replies = [r.ok for r in session.get(DISPATCH_PLACE.key("_"), payload=goal.to_json(), timeout=5) if r.ok]
        answer = decode(DispatchReply, replies[0].payload.to_bytes()) if replies else None
        state = (
            f"accepted ({answer.reason})"
            if answer and answer.accepted
            else f"refused: {answer.reason if answer else '?'}"
        )
        print(f"{vehicle}: to station {station}, {controllers[vehicle]} controller: {state}")


def summarize(files: list[Path], finals: dict[str, GoalStatus]) -> dict[str, Any]:
    """Final errors from the recorded ground truth (the last truth pose of each truck)."""
    last_truth: dict[str, tuple[float, float, float]] = {}
    report = ReadReport()
    for record in read_files(files, report):
        if record.topic.endswith("/truth"):
            data = json.loads(record.data)
            last_truth[record.topic.split("/")[1]] = (data["x"], data["y"], data["theta"])
    vehicles: dict[str, Any] = {}
    for vehicle, (planned, _) in GOALS.items():
        final = finals.get(vehicle)
        truth = last_truth.get(vehicle)
        x, y, theta = planned
        if final is not None and final.goal_x is not None and final.goal_y is not None and final.goal_theta is not None:
            x, y, theta = final.goal_x, final.goal_y, final.goal_theta  # the goal as driven (a station's node)
        vehicles[vehicle] = {
            "goal": f"({x:g}, {y:g}, {theta:g})",
            "state": final.state if final else "unfinished",
            "reason": final.reason if final else "no final status",
            "duration": None
            if final is None or final.started_at is None or final.ended_at is None
            else (final.ended_at - final.started_at) / 1e9,
            "truth_error": None
            if truth is None
            else {
                "position": math.hypot(truth[0] - x, truth[1] - y),
                "heading": float(wrap_angle(truth[2] - theta)),
            },
        }
    return {"vehicles": vehicles, "recording": report.describe()}


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
