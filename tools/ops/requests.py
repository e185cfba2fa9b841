"""``forkfleet cancel | estop | mission | status``: operator requests to the dispatcher.

Examples::

    forkfleet cancel forklift-1
    forkfleet estop forklift-2            # engage; the dispatcher holds it until released
    forkfleet estop --all --release
    forkfleet mission rounds.json
    forkfleet status --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from pydantic import ValidationError

from schemas import DispatchReply, DispatchRequest, FleetStatus, Mission, now_ns
from schemas.keys import DISPATCH_MISSION, DISPATCH_REQUEST, DISPATCH_STATUS
from services.common.numeric import wrap_angle
from tools.args import positive_float
from tools.ops.client import Bus, OperatorError, add_arguments, fail
from tools.ops.goal import target


def cancel_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="forkfleet cancel")
    parser.add_argument("vehicle", type=target, help="vehicle whose goal (and queue and mission) to cancel")
    add_arguments(parser)
    return parser


def run_cancel(args: argparse.Namespace) -> int:
    request = DispatchRequest(
        stamp=now_ns(), action="cancel", vehicle=args.vehicle, reason="canceled by operator", max_age=args.timeout
    )
    try:
        with Bus(args) as bus:
            answer = bus.query(DISPATCH_REQUEST, request, DispatchReply)
    except OperatorError as error:
        return fail("cancel", error)
    print(f"{args.vehicle}: {'canceled' if answer.accepted else 'not canceled'} ({answer.reason})")
    return 0 if answer.accepted else 1


def estop_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="forkfleet estop")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("vehicle", nargs="?", type=target, help="vehicle id")
    which.add_argument("--all", action="store_true", help="every truck the dispatcher knows")
    parser.add_argument("--release", action="store_true", help="release (and reset) instead of engaging")
    parser.add_argument("--reason", default="", help="reason recorded with the e-stop")
    add_arguments(parser)
    return parser


def run_estop(args: argparse.Namespace) -> int:
    vehicle = "any" if args.all else args.vehicle
    request = DispatchRequest(
        stamp=now_ns(),
        action="release" if args.release else "estop",
        vehicle=vehicle,
        source="cli",
        reason=args.reason,
        max_age=args.timeout,
    )
    try:
        with Bus(args) as bus:
            answer = bus.query(DISPATCH_REQUEST, request, DispatchReply)
    except OperatorError as error:
        return fail("estop", error)
    if not answer.accepted:
        print(f"forkfleet estop: {answer.reason}", file=sys.stderr)
        return 1
    print(f"{answer.reason}: {', '.join(answer.vehicles) or 'no trucks'}")
    return 0


def mission_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="forkfleet mission")
    parser.add_argument(
        "file", type=Path, help='JSON: {"mission_id", "vehicle", "steps": [{"x", "y", "theta", "dwell"}...]}'
    )
    add_arguments(parser)
    return parser


def run_mission(args: argparse.Namespace) -> int:
    try:
        data = json.loads(args.file.read_text())
        data.setdefault("stamp", now_ns())
        for step in data.get("steps", []):
            if isinstance(step.get("theta"), str):
                from tools.args import parse_angle

                step["theta"] = float(wrap_angle(parse_angle(step["theta"])))
        mission = Mission.model_validate(data)
    except (OSError, ValueError, ValidationError, argparse.ArgumentTypeError) as error:
        print(f"forkfleet mission: {args.file}: {error}", file=sys.stderr)
        return 2
    try:
        with Bus(args) as bus:
            answer = bus.query(DISPATCH_MISSION, mission, DispatchReply)
    except OperatorError as error:
        return fail("mission", error)
    if not answer.accepted:
        print(f"forkfleet mission: {mission.mission_id} rejected: {answer.reason}", file=sys.stderr)
        return 1
    print(f"mission {mission.mission_id} started on {answer.vehicle} ({len(mission.steps)} steps)")
    return 0


def status_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="forkfleet status")
    parser.add_argument(
        "--json", action="store_true", help="the dispatcher's FleetStatus as JSON (one line with --watch)"
    )
    parser.add_argument("--watch", type=positive_float, metavar="S", help="ask again every S seconds until interrupted")
    add_arguments(parser)
    return parser


def run_status(args: argparse.Namespace) -> int:
    try:
        with Bus(args) as bus:
            if args.watch is None:
                return _show(bus.query(DISPATCH_STATUS, None, FleetStatus), args.json)
            while True:  # until Ctrl-C; a dispatcher that does not answer is said, and asked again
                try:
                    _show(bus.query(DISPATCH_STATUS, None, FleetStatus), args.json, compact=True)
                except OperatorError as error:
                    print(f"{time.strftime('%H:%M:%S')} forkfleet status: {error}", flush=True)
                time.sleep(args.watch)
    except OperatorError as error:
        return fail("status", error)
    except KeyboardInterrupt:
        return 0


def _since(stamp: int | None) -> str:
    return "" if stamp is None else " since " + time.strftime("%H:%M:%S", time.localtime(stamp / 1e9))


def _show(fleet: FleetStatus, as_json: bool, compact: bool = False) -> int:
    if as_json:
        print(fleet.model_dump_json() if compact else fleet.model_dump_json(indent=2), flush=True)
        return 0
    rows: list[tuple[str, ...]] = [
        ("vehicle", "link", "services", "pose (x, y, θ°)", "mode", "goal", "error (m, °)", "last fault")
    ]
    traffic = any(v.traffic for v in fleet.vehicles)
    if traffic:
        rows[0] += ("traffic",)
    for v in fleet.vehicles:
        pose = "—" if v.pose is None else f"{v.pose[0]:.2f}, {v.pose[1]:.2f}, {math.degrees(v.pose[2]):.1f}"
        if v.pose_stamp is not None and (late := (now_ns() - v.pose_stamp) / 1e9) > 1.0:
            pose += f" ({late:.0f} s old)"
        err = (
            "—"
            if v.error_position is None
            else (f"{v.error_position:.3f}, {math.degrees(v.error_heading or 0.0):+.2f}")
        )
        goal = "—" if v.goal_id is None else f"{v.goal_id} {v.goal_state}" + (f" +{v.queued}" if v.queued else "")
        link = ("online" if v.online else f"OFFLINE ({v.offline_reason})") + _since(v.since)
        cells = (v.vehicle, link, ",".join(v.services) or "—", pose, v.mode or "—", goal, err, v.last_fault or "—")
        rows.append(cells + ((v.traffic or "—",) if traffic else ()))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    if not fleet.vehicles:
        print("(no trucks known to the dispatcher)")
    sys.stdout.flush()
    return 0
