"""``forkfleet goal``: send a truck (or the nearest idle one) to a pose, or on a site's layout to a node or a
station (routed, under traffic control).

Examples::

    forkfleet goal forklift-1 --pose=0,0,0 --wait
    forkfleet goal any --pose=12.5,-3,90deg --tolerance=0.02,1deg --json
    forkfleet goal forklift-2 --pose=4,2,180deg --queue enqueue
    forkfleet goal forklift-1 --node M05 --wait
    forkfleet goal any --station S-B3 --wait

Exit codes: 0 accepted (or, with --wait, succeeded); 1 rejected, aborted or canceled; 2 bad arguments;
3 no router or dispatcher; 4 timed out waiting.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
import uuid
from typing import Any

from schemas import (
    ControllerKind,
    ControllerState,
    DispatchReply,
    Goal,
    GoalStatus,
    MessageRejected,
    PlaceGoal,
    decode,
    now_ns,
)
from schemas.keys import DISPATCH_GOAL, DISPATCH_PLACE, GOAL_STATUS, STATE, KeySpec
from tools.args import parse_pose, parse_tolerance, positive_float
from tools.ops.client import Bus, OperatorError, add_arguments, fail


def target(text: str) -> str:
    from schemas.keys import check_vehicle

    if text == "any":
        return text
    try:
        return check_vehicle(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def layout_id(text: str) -> str:
    if not text or len(text) > 128 or any(c.isspace() or c == "/" for c in text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a layout id (1–128 characters, no spaces or slashes)")
    return text


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet goal", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("vehicle", type=target, help="vehicle id, or 'any' for the nearest idle truck")
    place = parser.add_mutually_exclusive_group(required=True)
    place.add_argument("--pose", type=parse_pose, metavar="X,Y,THETA", help="goal pose (m, m, rad|deg)")
    place.add_argument("--node", type=layout_id, metavar="ID", help="a node of the site's layout (routed)")
    place.add_argument("--station", type=layout_id, metavar="ID", help="a station of the site's layout (routed)")
    parser.add_argument(
        "--tolerance",
        type=parse_tolerance,
        default=(0.05, 0.02),
        metavar="M,RAD",
        help="position and heading tolerance (default 0.05,0.02)",
    )
    parser.add_argument("--queue", choices=("replace", "enqueue"), default="replace")
    parser.add_argument(
        "--controller", choices=[kind.value for kind in ControllerKind], help="controller for this goal"
    )
    parser.add_argument("--id", dest="goal_id", help="goal id (default: generated)")
    parser.add_argument("--goal-timeout", type=float, help="abort the goal after S seconds")
    parser.add_argument("--max-speed", type=positive_float, metavar="M/S", help="a speed limit for this goal")
    parser.add_argument("--wait", action="store_true", help="follow the goal to its end, with a progress line")
    parser.add_argument("--wait-timeout", type=float, default=600.0, help="give up waiting after S seconds")
    parser.add_argument("--json", action="store_true", help="print JSON")
    add_arguments(parser)
    return parser


class Follower:
    """Follows one goal's status and the controller's state."""

    def __init__(self) -> None:
        self.final: GoalStatus | None = None
        self.state: ControllerState | None = None
        self.done = threading.Event()
        self.goal_id = ""

    def on_status(self, sample: Any) -> None:
        try:
            status = decode(GoalStatus, sample.payload.to_bytes())
        except MessageRejected:
            return
        if status.goal_id == self.goal_id and status.state in ("succeeded", "aborted", "canceled"):
            self.final = status
            self.done.set()

    def on_state(self, sample: Any) -> None:
        try:
            state = decode(ControllerState, sample.payload.to_bytes())
        except MessageRejected:
            return
        if state.goal_id == self.goal_id:
            self.state = state


def place_goal(args: argparse.Namespace) -> PlaceGoal:
    return PlaceGoal(
        stamp=now_ns(),
        goal_id=args.goal_id or f"g-{uuid.uuid4().hex[:8]}",
        vehicle=args.vehicle,
        node=args.node,
        station=args.station,
        tolerance_position=args.tolerance[0],
        tolerance_heading=args.tolerance[1],
        controller=args.controller,
        max_speed=args.max_speed,
        max_age=args.timeout,
    )


def run(args: argparse.Namespace) -> int:
    if args.pose is None:
        if args.vehicle == "any" and args.station is None:
            print("forkfleet goal: 'any' truck goes to a station (--station), not to a node", file=sys.stderr)
            return 2
        if args.queue != "replace":
            print("forkfleet goal: --queue enqueue is for --pose goals", file=sys.stderr)
            return 2
        place = place_goal(args)
        return _send(args, place, DISPATCH_PLACE, place.goal_id)
    x, y, theta = args.pose
    goal = Goal(
        stamp=now_ns(),
        goal_id=args.goal_id or f"g-{uuid.uuid4().hex[:8]}",
        vehicle=args.vehicle,
        x=x,
        y=y,
        theta=theta,
        tolerance_position=args.tolerance[0],
        tolerance_heading=args.tolerance[1],
        queue=args.queue,
        controller=args.controller,
        timeout=args.goal_timeout,
        max_speed=args.max_speed,
        max_age=args.timeout,
    )
    return _send(args, goal, DISPATCH_GOAL, goal.goal_id)


def _send(args: argparse.Namespace, request: Goal | PlaceGoal, spec: KeySpec, goal_id: str) -> int:
    follower = Follower()
    follower.goal_id = goal_id
    goal = request
    try:
        with Bus(args) as bus:
            subs = []
            if args.wait and args.vehicle != "any":
                subs = _follow(bus, follower, args.vehicle)
            answer = bus.query(spec, request, DispatchReply)
            if not answer.accepted:
                _print(
                    args,
                    {"goal_id": goal.goal_id, "accepted": False, "reason": answer.reason},
                    f"goal {goal.goal_id} rejected: {answer.reason}",
                )
                return 1
            vehicle = answer.vehicle or args.vehicle
            if not args.wait:
                _print(
                    args,
                    {"goal_id": goal.goal_id, "accepted": True, "vehicle": vehicle, "reason": answer.reason},
                    f"goal {goal.goal_id} accepted by {vehicle} ({answer.reason})",
                )
                return 0
            if not subs:
                subs = _follow(bus, follower, vehicle)
            return _wait(args, follower, goal, vehicle)
    except OperatorError as error:
        return fail("goal", error)


NOT_MOVING_AFTER = 2.0
"""The live line says a truck is not moving once its commanded speed has been zero this long, s."""


def live_line(vehicle: str, goal_id: str, state: ControllerState, still_for: float) -> str:
    """The ``--wait`` progress line; it says so when the truck has not been commanded to move for a while."""
    line = (
        f"{vehicle} {goal_id}: distance {state.rho:.3f} m, heading error {math.degrees(state.theta_e):+.2f}°, "
        f"mode {state.mode}"
    )
    if still_for >= NOT_MOVING_AFTER:
        line += f", not moving for {still_for:.0f} s"
    return line


def _follow(bus: Bus, follower: Follower, vehicle: str) -> list[Any]:
    return [
        bus.session.declare_subscriber(GOAL_STATUS.key(vehicle, root=bus.root), follower.on_status),
        bus.session.declare_subscriber(STATE.key(vehicle, root=bus.root), follower.on_state),
    ]


def _wait(args: argparse.Namespace, follower: Follower, goal: Goal | PlaceGoal, vehicle: str) -> int:
    end = time.monotonic() + args.wait_timeout
    interactive = sys.stdout.isatty() and not args.json
    moved_at = time.monotonic()
    while not follower.done.wait(0.5):
        state = follower.state
        now = time.monotonic()
        if state is None or state.v != 0.0:
            moved_at = now
        if state is not None and not args.json:
            line = live_line(vehicle, goal.goal_id, state, now - moved_at)
            print(("\r" + line + "   ") if interactive else line, end="" if interactive else "\n", flush=True)
        if time.monotonic() > end:
            if interactive:
                print()
            print(
                f"forkfleet goal: timed out after {args.wait_timeout:g} s waiting for {goal.goal_id}", file=sys.stderr
            )
            return 4
    if interactive:
        print()
    final = follower.final
    assert final is not None
    result = {
        "goal_id": goal.goal_id,
        "vehicle": vehicle,
        "state": final.state,
        "reason": final.reason,
        "error_position": final.error_position,
        "error_heading": final.error_heading,
        "duration": None
        if final.started_at is None or final.ended_at is None
        else (final.ended_at - final.started_at) / 1e9,
    }
    text = f"goal {goal.goal_id} {final.state} on {vehicle}"
    if final.error_position is not None and final.error_heading is not None:
        text += f": error {final.error_position:.3f} m, {math.degrees(final.error_heading):+.2f}°"
    if final.reason:
        text += f" ({final.reason})"
    _print(args, result, text)
    return 0 if final.state == "succeeded" else 1


def _print(args: argparse.Namespace, data: dict[str, Any], text: str) -> None:
    print(json.dumps(data) if args.json else text, flush=True)


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
