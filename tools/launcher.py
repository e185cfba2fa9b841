"""``forkfleet up``: the whole fleet stack on this machine, each part its own process.

Examples::

    forkfleet up                                  # router, simulator, 2 trucks, dispatcher
    forkfleet up --vehicles 3 --record recordings
    forkfleet up --site site.json --logs /var/log/forkfleet
    forkfleet up --secure                         # mutual TLS and the fleet's ACL (certificates in ./security)

Starts a Zenoh router, the simulator, per truck the localisation, controller and plc services, the dispatcher
and (with ``--record``) the recorder; waits until every liveliness token is up and the dispatcher sees every
truck with a pose, and says so; restarts a process
that dies, with backoff; stops everything on Ctrl-C or SIGTERM. Each process logs to its own file.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import IO, Any

from schemas.keys import ALIVE, check_vehicle
from services.common.profile import BUILT_IN, load_profile
from services.common.zenoh_config import client_config

PR_SET_PDEATHSIG = 1
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_SECURE_ROUTER = "tls/127.0.0.1:7447"
STABLE_AFTER = 30.0
"""s a process must run for its restart backoff to start again from 1 s."""
FAST_FAILURE = 10.0
"""s: a process that exits sooner than this after starting failed fast ..."""
GIVE_UP_AFTER = 5
"""... and after this many fast failures in a row it is not restarted again."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


DEFAULT_MQTT = "127.0.0.1:1883"


@dataclass
class ProcessSpec:
    name: str
    args: list[str]
    tokens: list[str] = field(default_factory=list)
    """Liveliness keys this process declares when it is up."""


@dataclass
class FleetPlan:
    vehicles: list[str]
    router: str = DEFAULT_ROUTER
    base_port: int = 4000
    record: Path | None = None
    scenario: Path | None = None
    controller_config: Path | None = None
    root: str = "fleet"
    profiles: dict[str, str] = field(default_factory=dict)
    """vehicle → its profile (a built-in name or a file); a truck not named gets the paper's truck."""
    security: Path | None = None
    """A security folder: every process connects with mutual TLS as its own identity, the router enforces the
    fleet's ACL."""
    vda5050: str | None = None
    """Run the VDA 5050 gateway against this broker URL."""
    broker_listen: str | None = None
    """Run an MQTT broker (``forkfleet broker``) on this HOST:PORT, for the gateway."""
    layout_site: Path | None = None
    """A site file naming a LIF layout: the dispatcher runs traffic control on it, the trucks start on it."""
    estop_keys: Path | None = None
    """Where the dispatcher keeps the keys of the e-stops it holds, so that one restarted after a crash can still
    release them (``forkfleet up`` puts it in the run's log folder)."""

    def processes(self) -> list[ProcessSpec]:
        connect = ["--connect", self.router, "--root", self.root]
        if self.security is not None:
            connect += ["--tls", str(self.security)]
        sim = ["sim", "serve", "--names", ",".join(self.vehicles), "--base-port", str(self.base_port), *connect]
        if self.scenario:
            sim += ["--scenario", str(self.scenario)]
        if self.layout_site:
            sim += ["--site", str(self.layout_site)]
        for vehicle, source in self.profiles.items():
            sim += ["--profile", f"{vehicle}={source}"]
        specs = [
            ProcessSpec("router", ["router", *self._secure_router(), "--listen", self.router]),
            ProcessSpec("sim", sim, [ALIVE.key("_", "sim", self.root)]),
        ]
        for i, vehicle in enumerate(self.vehicles):
            nav, plc = self.base_port + 2 * i, self.base_port + 2 * i + 1
            profile = ["--profile", self.profiles[vehicle]] if vehicle in self.profiles else []
            controller = ["controller", "--vehicle", vehicle, *profile, *connect]
            if self.controller_config:
                controller += ["--settings", str(self.controller_config)]
            specs += [
                ProcessSpec(
                    f"localisation-{vehicle}",
                    [
                        "localisation",
                        "--vehicle",
                        vehicle,
                        "--port",
                        f"socket://127.0.0.1:{nav}",
                        "--speed-input",
                        *profile,
                        *connect,
                    ],
                    [ALIVE.key(vehicle, "localisation", self.root)],
                ),
                ProcessSpec(f"controller-{vehicle}", controller, [ALIVE.key(vehicle, "controller", self.root)]),
                ProcessSpec(
                    f"plc-{vehicle}",
                    ["plc", "--vehicle", vehicle, "--port", f"socket://127.0.0.1:{plc}", *profile, *connect],
                    [ALIVE.key(vehicle, "plc", self.root)],
                ),
            ]
        dispatcher = ["dispatcher", *connect] + (["--site", str(self.layout_site)] if self.layout_site else [])
        dispatcher += ["--estop-keys", str(self.estop_keys)] if self.estop_keys else []
        specs.append(ProcessSpec("dispatcher", dispatcher, [ALIVE.key("_", "dispatcher", self.root)]))
        if self.broker_listen is not None:
            specs.append(ProcessSpec("broker", ["broker", "--listen", self.broker_listen]))
        if self.vda5050 is not None:
            gateway = ["vda5050", "--broker", self.vda5050, *connect]
            for vehicle, source in self.profiles.items():
                gateway += ["--profile", f"{vehicle}={source}"]
            specs.append(ProcessSpec("vda5050", gateway, [ALIVE.key("_", "vda5050", self.root)]))
        if self.record is not None:
            specs.append(
                ProcessSpec(
                    "recorder", ["record", "--out", str(self.record), *connect], [ALIVE.key("_", "recorder", self.root)]
                )
            )
        return specs

    def _secure_router(self) -> list[str]:
        return [] if self.security is None else ["--secure", str(self.security)]

    def session_config(self) -> Any:
        """A session on the fleet's router for the launcher's own checks (an operator's rights when secure)."""
        if self.security is None:
            return client_config(self.router)
        from services.common.zenoh_config import ZenohSettings
        from tools.ops.client import OPERATOR

        return ZenohSettings(connect=(self.router,), tls=self.security, identity=OPERATOR, root=self.root).build()


def ensure_security(plan: FleetPlan) -> str:
    """The plan's security folder made, or made again for a changed fleet (its CA kept); what was done."""
    assert plan.security is not None
    from schemas.acl import Fleet
    from tools.security import folder
    from tools.security.config import FLEET_FILE, load_fleet

    try:
        operators = load_fleet(plan.security / FLEET_FILE).operators  # the folder's operators are kept
    except ValueError:
        operators = ("default",)
    fleet = Fleet(tuple(plan.vehicles), operators, plan.root)
    if folder.holds(plan.security, fleet):
        return f"security: {plan.security} (existing certificates)"
    folder.make(plan.security, fleet, listen=(plan.router.replace("tls/localhost:", "tls/127.0.0.1:"),))
    return f"security: certificates and the router's ACL made in {plan.security}"


class Supervised:
    def __init__(self, spec: ProcessSpec, logs: Path) -> None:
        self.spec = spec
        self.log_path = logs / f"{spec.name}.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self.restarts = 0
        self.backoff = 1.0
        self.next_start = 0.0
        self.started_at = 0.0
        self.fast_failures = 0
        self.given_up = False
        self._log: IO[bytes] | None = None

    def last_line(self) -> str:
        """The last line the process logged (its reason for exiting, usually)."""
        try:
            lines = self.log_path.read_bytes()[-4096:].decode(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1].strip() if lines else ""

    def exited(self, now: float) -> None:
        """Account for an exit: the backoff starts again after a stable run; fast failures add up."""
        ran = now - self.started_at
        if ran >= STABLE_AFTER:
            self.backoff, self.fast_failures = 1.0, 0
        elif ran < FAST_FAILURE:
            self.fast_failures += 1
        self.given_up = self.fast_failures >= GIVE_UP_AFTER

    def start(self) -> None:
        self.started_at = time.monotonic()
        self._log = self.log_path.open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", *self.spec.args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_die_with_parent,  # noqa: PLW1509 - only prctl, async-signal-safe
        )

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)

    def close(self) -> None:
        if self._log is not None:
            self._log.close()


class Supervisor:
    def __init__(self, plan: FleetPlan, logs: Path, out: IO[str] = sys.stdout) -> None:
        self.plan = plan
        self.logs = logs
        self.out = out
        self.children = [Supervised(spec, logs) for spec in plan.processes()]
        self.stop_event = threading.Event()

    def say(self, text: str) -> None:
        print(f"[forkfleet up] {text}", file=self.out, flush=True)

    def start(self) -> None:
        self.logs.mkdir(parents=True, exist_ok=True)
        for child in self.children:
            child.start()
        self.say(f"started {len(self.children)} processes; logs in {self.logs}")

    def watch_once(self) -> None:
        now = time.monotonic()
        for child in self.children:
            if child.proc is None or child.proc.poll() is None or child.given_up:
                continue
            if child.next_start == 0.0:
                code = child.proc.returncode
                child.exited(now)
                if child.given_up:
                    self.say(
                        f"{child.spec.name} failed {child.fast_failures} times within {FAST_FAILURE:g} s of "
                        f"starting; not restarting it. Its last words: {child.last_line() or '(nothing)'} "
                        f"(see {child.log_path})"
                    )
                    continue
                child.next_start = now + child.backoff
                self.say(
                    f"{child.spec.name} exited with {code}; restarting in {child.backoff:.0f} s (see {child.log_path})"
                )
            elif now >= child.next_start:
                child.restarts += 1
                child.backoff = min(30.0, child.backoff * 2)
                child.next_start = 0.0
                child.close()
                child.start()
                self.say(f"{child.spec.name} restarted (restart {child.restarts})")

    def wait_up(self, timeout: float) -> float:
        """Seconds until every expected liveliness token is up (``RuntimeError`` after ``timeout``)."""
        import zenoh

        started = time.monotonic()
        expected = {token for child in self.children for token in child.spec.tokens}
        config = self.plan.session_config()
        session: Any = None
        missing = set(expected)
        try:
            while time.monotonic() - started < timeout and not self.stop_event.is_set():
                self.watch_once()
                if failed := [c.spec.name for c in self.children if c.given_up]:
                    raise RuntimeError(f"not up: {', '.join(failed)} kept failing at start (see above)")
                if session is None:
                    try:
                        session = zenoh.open(config)
                    except zenoh.ZError:
                        time.sleep(0.1)
                        continue
                alive = {
                    str(r.ok.key_expr)
                    for r in session.liveliness().get(f"{self.plan.root}/*/alive/*", timeout=1.0)
                    if r.ok
                }
                missing = expected - alive
                if not missing and self._dispatcher_sees_fleet(session):
                    return time.monotonic() - started
                time.sleep(0.1)
        finally:
            if session is not None:
                session.close()
        raise RuntimeError(f"not up after {timeout:g} s: {', '.join(sorted(missing))}")

    def _dispatcher_sees_fleet(self, session: Any) -> bool:
        """True once the dispatcher reports every truck online with a pose (so goals can be sent at once)."""
        from schemas import FleetStatus, MessageRejected, decode
        from schemas.keys import DISPATCH_STATUS

        for reply in session.get(DISPATCH_STATUS.key("_", root=self.plan.root), timeout=1.0):
            if reply.ok is None:
                continue
            try:
                fleet = decode(FleetStatus, reply.ok.payload.to_bytes())
            except MessageRejected:
                return False
            ready = {v.vehicle for v in fleet.vehicles if len(v.services) == 3 and v.pose is not None}
            return set(self.plan.vehicles) <= ready
        return False

    def stop(self) -> None:
        for child in reversed(self.children):
            child.stop()
        end = time.monotonic() + 10.0
        for child in self.children:
            if child.proc is not None:
                try:
                    child.proc.wait(max(0.1, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    child.stop(signal.SIGKILL)
                    child.proc.wait(5)
            child.close()
        self.say("stopped")


def load_plan(args: argparse.Namespace) -> FleetPlan:
    data: dict[str, Any] = json.loads(args.site.read_text()) if args.site else {}
    vehicles = data.get("vehicles", args.vehicles)
    names = [f"forklift-{i + 1}" for i in range(vehicles)] if isinstance(vehicles, int) else list(vehicles)
    if not names or len(set(names)) != len(names):
        raise ValueError("vehicles must be a count ≥ 1 or a list of unique ids")
    for name in names:
        check_vehicle(name)
    plan = FleetPlan(
        names,
        router=data.get("router", args.router),
        base_port=int(data.get("base_port", 4000)),
        record=args.record or (Path(data["record"]) if "record" in data else None),
        scenario=Path(data["scenario"]) if "scenario" in data else None,
        root=data.get("root", "fleet"),
        profiles=_profiles(data, names, args.site.parent if args.site else Path.cwd()),
    )
    if "layout" in data:
        from services.common.site.layout import load_site

        load_site(args.site)  # a broken layout stops the launch before anything starts (LayoutError)
        plan.layout_site = args.site.resolve()
    if args.vda5050 is not None:
        plan.vda5050 = args.broker or f"mqtt://{args.vda5050}"
        plan.broker_listen = None if args.broker else args.vda5050
    elif args.broker:
        raise ValueError("--broker names the VDA 5050 gateway's broker: give --vda5050 with it")
    if args.secure is not None:
        plan.security = args.secure
        if plan.router == DEFAULT_ROUTER:
            plan.router = DEFAULT_SECURE_ROUTER
        if not plan.router.startswith("tls/"):
            raise ValueError(f"--secure needs a tls/ router endpoint, not {plan.router}")
    if "controller" in data:
        from services.controller.config import ControllerConfig

        ControllerConfig.from_dict(data["controller"], names[0])  # validate before starting anything
        path = args.logs / "controller.json"
        args.logs.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data["controller"]))
        plan.controller_config = path
    return plan


def _profiles(data: dict[str, Any], names: list[str], folder: Path) -> dict[str, str]:
    """The site config's ``profile`` (every truck) and ``profiles`` ({vehicle: profile}), checked now: a built-in
    name, or a file relative to the config's folder."""
    wanted = dict.fromkeys(names, data["profile"]) if "profile" in data else {}
    per_truck = data.get("profiles", {})
    if not isinstance(per_truck, dict) or set(per_truck) - set(names):
        raise ValueError(f"profiles must map vehicles of this fleet ({', '.join(names)}) to profiles")
    wanted |= per_truck
    resolved = {}
    for vehicle, given in wanted.items():
        if not isinstance(given, str):
            raise ValueError(f"{vehicle}: a profile is a name or a file path, not {given!r}")
        source = given if given in BUILT_IN or Path(given).is_absolute() else str(folder / given)
        load_profile(source)  # a bad profile stops the launch before anything starts
        resolved[vehicle] = source
    return resolved


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet up", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--vehicles", type=int, default=2, help="number of simulated trucks (default 2)")
    parser.add_argument("--record", type=Path, metavar="DIR", help="record every topic to MCAP files in DIR")
    parser.add_argument(
        "--site",
        type=Path,
        metavar="FILE",
        help="site JSON: vehicles, router, base_port, controller, scenario, profile(s); a LIF layout with keep-outs, "
        "start nodes and parking (traffic control)",
    )
    parser.add_argument(
        "--router",
        default=DEFAULT_ROUTER,
        help=f"router endpoint (default {DEFAULT_ROUTER}; {DEFAULT_SECURE_ROUTER} with --secure)",
    )
    parser.add_argument(
        "--secure",
        nargs="?",
        const=Path("security"),
        type=Path,
        metavar="DIR",
        help="mutual TLS and the fleet's ACL; certificates made on first use in DIR (default ./security)",
    )
    parser.add_argument(
        "--vda5050",
        nargs="?",
        const=DEFAULT_MQTT,
        metavar="HOST:PORT",
        help=f"the VDA 5050 gateway, with an MQTT broker on HOST:PORT (default {DEFAULT_MQTT}) unless --broker",
    )
    parser.add_argument("--broker", metavar="URL", help="the site's MQTT broker for --vda5050 (mqtt://HOST:PORT)")
    parser.add_argument("--logs", type=Path, help="folder for the process logs (default forkfleet-logs/<time>)")
    parser.add_argument("--up-timeout", type=float, default=60.0, help="seconds to wait for every token")
    return parser


def run(args: argparse.Namespace) -> int:
    if args.logs is None:
        args.logs = Path("forkfleet-logs") / dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    if not 1 <= args.vehicles <= 100:
        print("forkfleet up: --vehicles must be within 1–100", file=sys.stderr)
        return 2
    try:
        plan = load_plan(args)
    except (OSError, ValueError, TypeError, KeyError) as error:
        print(f"forkfleet up: {error}", file=sys.stderr)
        return 2
    if plan.security is not None:
        try:
            print(f"[forkfleet up] {ensure_security(plan)}", flush=True)
        except (OSError, ValueError) as error:
            print(f"forkfleet up: {error}", file=sys.stderr)
            return 2
    plan.estop_keys = args.logs / "estop-keys.json"
    supervisor = Supervisor(plan, args.logs)

    def handler(signum: int, frame: FrameType | None) -> None:
        supervisor.stop_event.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    supervisor.start()
    code = 0
    try:
        seconds = supervisor.wait_up(args.up_timeout)
        tokens = sum(len(c.spec.tokens) for c in supervisor.children)
        supervisor.say(
            f"fleet up in {seconds:.1f} s: {len(plan.vehicles)} trucks ({', '.join(plan.vehicles)}), "
            f"{tokens} services alive, router {plan.router}"
        )
        while not supervisor.stop_event.wait(0.5):
            supervisor.watch_once()
    except RuntimeError as error:
        supervisor.say(str(error))
        code = 1
    finally:
        supervisor.stop()
    return code


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
