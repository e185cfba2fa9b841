"""``forkfleet lab``: a site on one machine as it would be across hosts (root only): a network namespace for the
fleet server and one per truck, each truck with its own router and onboard processes, the truck links on a bridge
and impairable like a warehouse's Wi-Fi.

Examples::

    forkfleet lab up --trucks 3                       # builds it, starts the site, runs until Ctrl-C
    forkfleet lab up --trucks 3 --secure              # TLS everywhere, each truck router its identity and ACL
    forkfleet lab exec fleet -- goal forklift-2 --pose=4,1,0 --wait
    forkfleet lab exec fleet -- status --watch 0.5
    forkfleet lab cut forklift-2                      # a full partition of the truck's link
    forkfleet lab loss forklift-2 20                  # 20 % of the packets lost, each way
    forkfleet lab rate forklift-2 64                  # 64 kbit/s each way
    forkfleet lab delay forklift-2 150                # 150 ms each way (with `up --delay-relay`)
    forkfleet lab heal forklift-2                     # all of it lifted
    forkfleet lab down                                # remove a lab left behind by a killed ``up``

Every truck's recorder keeps its own topics on board (``DIR/recordings/<truck>``), the fleet server's recorder
everything it receives (``DIR/recordings/fleet``); process logs are in ``DIR/logs``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from types import FrameType

from tools.args import positive_float, positive_int
from tools.lab.netlab import (
    ROOT,
    LabError,
    NetLab,
    in_namespace,
    missing,
    run_commands,
    secure_environment,
    set_delay,
)
from tools.lab.topology import Topology

STATE_DIR = Path("/run/forkfleet")


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet lab", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tag", default="ff", help="prefix of the lab's namespaces (default ff)")
    actions = parser.add_subparsers(dest="action", required=True)
    up = actions.add_parser("up", help="build the lab and run the site in it until interrupted")
    up.add_argument("--trucks", type=positive_int, default=2, help="trucks, forklift-1 … forklift-N (default 2)")
    up.add_argument("--dir", type=Path, default=Path("lab"), help="logs and recordings (default ./lab)")
    up.add_argument("--settings", type=Path, help="controller settings for every truck (e.g. the comms-loss policy)")
    up.add_argument(
        "--delay-relay", action="store_true", help="route each truck through a relay on the fleet server (`delay`)"
    )
    up.add_argument(
        "--secure",
        action="store_true",
        help="a site CA in DIR/security; mutual TLS between routers and processes, the fleet's and each truck's ACL",
    )
    for name, text in (("cut", "drop everything on a truck's link"), ("heal", "lift a cut, a loss or a rate")):
        actions.add_parser(name, help=text).add_argument("truck")
    loss = actions.add_parser("loss", help="drop a share of a truck's packets, each way")
    loss.add_argument("truck")
    loss.add_argument("percent", type=positive_float)
    rate = actions.add_parser("rate", help="limit a truck's link, each way")
    rate.add_argument("truck")
    rate.add_argument("kbit", type=positive_float, help="kbit/s")
    delay = actions.add_parser("delay", help="hold a truck's traffic each way (needs `up --delay-relay`)")
    delay.add_argument("truck")
    delay.add_argument("ms", type=float, help="one-way delay, ms (0: none)")
    run_in = actions.add_parser("exec", help="run a forkfleet command in a node's namespace")
    run_in.add_argument("node", help="fleet or a truck")
    run_in.add_argument("command", nargs=argparse.REMAINDER, help="after --: the forkfleet command and its flags")
    actions.add_parser("down", help="remove the lab's namespaces")
    return parser


def _state(tag: str) -> Path:
    return STATE_DIR / f"lab-{tag}.json"


def _running(tag: str) -> Topology:
    """The topology of the lab ``forkfleet lab up`` is running under ``tag``."""
    try:
        data = json.loads(_state(tag).read_text())
        return Topology(tuple(data["trucks"]), tag)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise LabError(f"no lab {tag!r} is up ({_state(tag)}: {error})") from None


def run(args: argparse.Namespace) -> int:
    if (why := missing()) is not None:
        print(f"forkfleet lab: {why}", file=sys.stderr)
        return 2
    try:
        if args.action == "up":
            return _up(args)
        if args.action == "down":
            topology = Topology(("forklift-1",), args.tag)
            run_commands(topology.teardown(), tolerate=True)
            _state(args.tag).unlink(missing_ok=True)
            print(f"lab {args.tag!r}: namespaces removed")
            return 0
        topology = _running(args.tag)
        if args.action == "exec":
            command = args.command[1:] if args.command[:1] == ["--"] else args.command
            node = topology.fleet if args.node == "fleet" else topology.truck(args.node)
            state = json.loads(_state(args.tag).read_text())
            env = secure_environment(Path(state["dir"])) if state.get("secure") else None
            return subprocess.run(in_namespace(node, command), check=False, cwd=ROOT, env=env).returncode
        if args.action == "delay":
            topology.truck(args.truck)
            set_delay(Path(json.loads(_state(args.tag).read_text())["dir"]), args.truck, args.ms)
            print(f"{args.truck}: delay {args.ms:g} ms each way")
            return 0
        commands = {
            "cut": lambda: topology.cut(args.truck),
            "heal": lambda: topology.heal(args.truck),
            "loss": lambda: topology.loss(args.truck, args.percent / 100.0),
            "rate": lambda: topology.rate(args.truck, args.kbit),
        }[args.action]()
        run_commands(commands)
        if args.action == "heal":
            run_commands(topology.unlimit(args.truck), tolerate=True)
            state = json.loads(_state(args.tag).read_text())
            if state.get("delay_relay"):
                set_delay(Path(state["dir"]), args.truck, 0.0)
        print(f"{args.truck}: {args.action} {getattr(args, 'percent', '') or getattr(args, 'kbit', '')}".rstrip())
        return 0
    except (LabError, ValueError, KeyError, OSError) as error:
        print(f"forkfleet lab: {error}", file=sys.stderr)
        return 2


def _up(args: argparse.Namespace) -> int:
    topology = Topology(tuple(f"forklift-{i}" for i in range(1, args.trucks + 1)), args.tag)
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    workdir = args.dir.resolve()
    lab = NetLab(topology, workdir, controller_settings=args.settings, delay_relay=args.delay_relay, secure=args.secure)
    with lab:
        STATE_DIR.mkdir(parents=True, exist_ok=True)
        state = {
            "trucks": list(topology.trucks),
            "pid": os.getpid(),
            "dir": str(workdir),
            "delay_relay": lab.delay_relay,
            "secure": lab.secure,
        }
        _state(args.tag).write_text(json.dumps(state))
        try:
            lab.start()
            fleet = topology.fleet
            print(f"lab {args.tag!r} up: fleet server {fleet.address} ({fleet.netns})", flush=True)
            for vehicle in topology.trucks:
                truck = topology.truck(vehicle)
                print(f"  {vehicle}: {truck.address} ({truck.netns}), its router connected to the fleet's", flush=True)
            if lab.secure:
                print(f"TLS only: the site's CA and identities in {lab.security} (lab exec uses them)", flush=True)
            print(f"logs and recordings in {args.dir}; Ctrl-C tears it down", flush=True)
            while not stop.wait(1.0):
                if dead := lab.dead():
                    print(f"forkfleet lab: exited: {', '.join(dead)} (see {args.dir / 'logs'})", file=sys.stderr)
                    return 1
        finally:
            _state(args.tag).unlink(missing_ok=True)  # (leaving the lab's block tears the namespaces down)
    return 0
