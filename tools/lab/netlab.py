"""The network lab, run: namespaces built from a ``Topology``, a site's processes started in them, and the
truck links impaired on request. Root only.

The fleet server's namespace runs its router, the dispatcher and the fleet recorder. Each truck's namespace runs
what its onboard computer would: its own router (connected to the fleet's, with the Wi-Fi link settings), the
simulator of that one truck (its NAV200 and PLC emulators on the truck's loopback, as its serial ports would
be), localisation, controller, plc and an onboard recorder of the truck's own topics (the black box). Nothing
onboard depends on the truck's link: cut it and the loop goes on.

``secure``: one site CA for the lab (``DIR/security``); every router speaks TLS only, each truck's router reaches
the fleet's as ``router/<v>`` and holds the truck's own ACL, every process connects as its own identity (the
environment of every command run in the lab says where the files are).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

from services.common.zenoh_config import ENV_CONNECT, ENV_TLS
from tools.lab.topology import ZENOH_PORT, Node, Topology

LOCAL_ROUTER = f"tcp/127.0.0.1:{ZENOH_PORT}"
"""Every namespace's own router, on its own loopback."""
LOCAL_SECURE_ROUTER = f"tls/127.0.0.1:{ZENOH_PORT}"
SIM_PORT = 4000
BLACK_BOX_MB = 200
"""Disk each truck's black box keeps (its parts rotate every minute; the oldest go beyond this)."""
ROOT = Path(__file__).resolve().parents[2]
"""The checkout the lab's processes run from (``python -m tools.cli`` in it)."""
NEEDED = ("ip", "iptables", "tc")


class LabError(RuntimeError):
    """The lab cannot be built or a command in it failed (the message says which and why)."""


def missing() -> str | None:
    """Why a lab cannot run on this machine (not root, a tool missing), or None."""
    if os.geteuid() != 0:
        return "the network lab needs root (network namespaces, iptables, tc)"
    absent = [tool for tool in NEEDED if shutil.which(tool) is None]
    return f"the network lab needs {', '.join(absent)} (Debian: iproute2, iptables)" if absent else None


def security_folder(workdir: Path) -> Path:
    return workdir / "security"


def secure_environment(workdir: Path) -> dict[str, str]:
    """What a command in a secured lab needs: the security folder, and its namespace's router over TLS."""
    return {**os.environ, ENV_TLS: str(security_folder(workdir)), ENV_CONNECT: LOCAL_SECURE_ROUTER}


def in_namespace(node: Node, args: list[str], module: str = "tools.cli") -> list[str]:
    """``forkfleet ARGS`` (or ``python -m MODULE ARGS``) as run in ``node``'s namespace."""
    return ["ip", "netns", "exec", node.netns, sys.executable, "-m", module, *args]


def run_commands(commands: list[list[str]], tolerate: bool = False) -> None:
    """Run each command; the first failure raises ``LabError`` with its stderr (unless ``tolerate``)."""
    for command in commands:
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0 and not tolerate:
            raise LabError(f"{' '.join(command)}: {done.stderr.strip() or f'exit {done.returncode}'}")


@dataclass
class NetLab:
    topology: Topology
    workdir: Path
    controller_settings: Path | None = None
    """A controller settings file for every truck (the comms-loss policy, gains) ..."""
    truck_settings: dict[str, Path] = field(default_factory=dict)
    """... or for one truck."""
    starts: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Where a truck's simulator starts it (x, y, θ); default (0, 3 (i − 1), 0) for truck i."""
    uplink: bool = True
    """Thin the trucks' high-rate topics to the fleet (``forkfleet router --uplink eth0``)."""
    delay_relay: bool = False
    """Route each truck's router through a relay on the fleet server that can hold its traffic (``delay``)."""
    secure: bool = False
    """TLS between every router and process, a truck router's identity and ACL of its own (module docstring)."""
    processes: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    commands: dict[str, tuple[Node, list[str], str]] = field(default_factory=dict)
    """How each process was started (``restart`` starts it again)."""

    def __enter__(self) -> NetLab:
        if (why := missing()) is not None:
            raise LabError(why)
        self.remove_stale()
        (self.workdir / "logs").mkdir(parents=True, exist_ok=True)
        try:
            run_commands(self.topology.setup())
            run_commands(self.topology.tuning(), tolerate=True)
        except LabError:
            self.close()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def remove_stale(self) -> None:
        """Namespaces of an earlier lab with this tag (one that was killed before it could clean up)."""
        run_commands(self.topology.teardown(), tolerate=True)

    def close(self) -> None:
        """Stop every process (SIGTERM, then SIGKILL after 5 s) and remove the namespaces."""
        for proc in self.processes.values():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for proc in self.processes.values():
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        self.processes.clear()
        run_commands(self.topology.teardown(), tolerate=True)

    # -- processes -------------------------------------------------------------------------------------------
    @property
    def local(self) -> str:
        """Every namespace's own router, as its processes connect to it."""
        return LOCAL_SECURE_ROUTER if self.secure else LOCAL_ROUTER

    @property
    def security(self) -> Path:
        return security_folder(self.workdir)

    def environment(self) -> dict[str, str] | None:
        return secure_environment(self.workdir) if self.secure else None

    def fleet_endpoint(self, port: int = ZENOH_PORT) -> str:
        """The fleet router (or a truck's relay to it, by ``port``) as the trucks reach it."""
        return f"{'tls' if self.secure else 'tcp'}/{self.topology.fleet.address}:{port}"

    def make_security(self) -> None:
        """The lab's CA, every identity of its site (trucks with routers of their own) and the routers' configs."""
        from schemas.acl import Fleet
        from tools.security import folder

        fleet = Fleet(self.topology.trucks, onboard_routers=True)
        listen = (self.fleet_endpoint(), LOCAL_SECURE_ROUTER)
        upstream = {v: self.fleet_endpoint(self.upstream_port(v)) for v in self.topology.trucks}
        folder.make(self.security, fleet, listen=listen, hosts=(self.topology.fleet.address,), upstream=upstream)

    def upstream_port(self, vehicle: str) -> int:
        """The fleet server's port a truck's router connects to: its delay relay's, with one."""
        return self.topology.relay_port(vehicle) if self.delay_relay else ZENOH_PORT

    def spawn(self, node: Node, name: str, args: list[str], module: str = "tools.cli") -> subprocess.Popen[bytes]:
        """Start ``forkfleet ARGS`` in ``node``'s namespace as ``<node>/<name>``, logging to ``logs/``."""
        key = f"{node.name}/{name}"
        log = (self.workdir / "logs" / f"{node.name}-{name}.log").open("ab")
        proc = subprocess.Popen(
            in_namespace(node, args, module),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=ROOT,
            env=self.environment(),
        )
        log.close()
        self.processes[key] = proc
        self.commands[key] = (node, args, module)
        return proc

    def restart(self, key: str, sig: int = signal.SIGKILL, down: float = 0.0) -> None:
        """Kill one process (``fleet/router``, ``forklift-1/router``, …; SIGKILL: a crash), wait ``down`` s and
        start it again as it was started."""
        proc = self.processes[key]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        proc.wait(10.0)
        time.sleep(down)
        node, args, module = self.commands[key]
        self.spawn(node, key.split("/", 1)[1], args, module)

    def cli(self, node: Node, args: list[str], timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
        """Run ``forkfleet ARGS`` in ``node``'s namespace and wait for it (an operator at that node)."""
        return subprocess.run(
            in_namespace(node, args),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            cwd=ROOT,
            env=self.environment(),
        )

    def signal(self, key: str, sig: int) -> None:
        """Signal one process (``fleet/dispatcher``, ``forklift-1/router``, …)."""
        os.killpg(self.processes[key].pid, sig)

    def start_fleet(self, record: bool = True) -> None:
        fleet = self.topology.fleet
        if self.secure:
            self.make_security()
            served = ["--secure", str(self.security), "--listen", self.fleet_endpoint(), "--listen", self.local]
        else:
            served = ["--listen", fleet.router, "--listen", LOCAL_ROUTER]
        self.spawn(fleet, "router", ["router", "--wifi", *served])
        for vehicle in self.topology.trucks if self.delay_relay else ():
            self.delay_file(vehicle).parent.mkdir(parents=True, exist_ok=True)
            self.delay_file(vehicle).write_text("0\n")
            listen = f"{fleet.address}:{self.topology.relay_port(vehicle)}"
            control = str(self.delay_file(vehicle))
            relay = ["--listen", listen, "--upstream", f"127.0.0.1:{ZENOH_PORT}", "--control", control]
            self.spawn(fleet, f"relay-{vehicle}", relay, module="tools.lab.relay")
        self.spawn(fleet, "dispatcher", ["dispatcher", "--connect", self.local])
        if record:
            self.spawn(fleet, "recorder", ["record", "--out", str(self.recordings("fleet")), "--connect", self.local])

    def start_truck(self, vehicle: str) -> None:
        truck = self.topology.truck(vehicle)
        connect = ["--connect", self.local]
        if self.secure:  # its listener, upstream (the relay's port with one) and ACL are in its config
            from tools.security.config import truck_router_path

            router = ["router", "--config", str(truck_router_path(self.security, vehicle)), "--wifi"]
        else:
            upstream = self.fleet_endpoint(self.upstream_port(vehicle))
            router = ["router", "--wifi", "--listen", LOCAL_ROUTER, "--connect", upstream]
        self.spawn(truck, "router", [*router, *(["--uplink", "eth0"] if self.uplink else [])])
        start = self.starts.get(vehicle, (0.0, 3.0 * self.topology.trucks.index(vehicle), 0.0))
        scenario = self.workdir / f"{vehicle}-scenario.json"
        scenario.write_text(json.dumps({"vehicles": [{"vehicle": vehicle, "start": list(start)}]}))
        sim = ["sim", "serve", "--names", vehicle, "--scenario", str(scenario), "--host", "127.0.0.1",
               "--base-port", str(SIM_PORT), *connect]  # fmt: skip
        self.spawn(truck, "sim", sim)
        ports = {"nav": f"socket://127.0.0.1:{SIM_PORT}", "plc": f"socket://127.0.0.1:{SIM_PORT + 1}"}
        localisation = ["localisation", "--vehicle", vehicle, "--port", ports["nav"], "--speed-input", *connect]
        self.spawn(truck, "localisation", localisation)
        chosen = self.truck_settings.get(vehicle, self.controller_settings)
        settings = ["--settings", str(chosen)] if chosen else []
        self.spawn(truck, "controller", ["controller", "--vehicle", vehicle, *settings, *connect])
        self.spawn(truck, "plc", ["plc", "--vehicle", vehicle, "--port", ports["plc"], *connect])
        black_box = ["record", "--out", str(self.recordings(vehicle)), "--keys", f"{vehicle}/**", "--prefix", vehicle,
                     "--vehicle", vehicle, "--keep-size", str(BLACK_BOX_MB), "--split-duration", "60",
                     *connect]  # fmt: skip
        self.spawn(truck, "recorder", black_box)

    def start(self) -> None:
        """The whole site: the fleet server, then every truck."""
        self.start_fleet()
        for vehicle in self.topology.trucks:
            self.start_truck(vehicle)

    def recordings(self, node: str) -> Path:
        return self.workdir / "recordings" / node

    def dead(self) -> list[str]:
        """Processes that have exited (with their exit codes)."""
        return [f"{key} (exit {proc.returncode})" for key, proc in self.processes.items() if proc.poll() is not None]

    # -- impairments -----------------------------------------------------------------------------------------
    def cut(self, vehicle: str) -> None:
        run_commands(self.topology.cut(vehicle))

    def heal(self, vehicle: str) -> None:
        run_commands(self.topology.heal(vehicle))
        run_commands(self.topology.unlimit(vehicle), tolerate=True)
        if self.delay_relay:
            set_delay(self.workdir, vehicle, 0.0)

    def loss(self, vehicle: str, share: float) -> None:
        run_commands(self.topology.loss(vehicle, share))

    def rate(self, vehicle: str, kbit: float) -> None:
        run_commands(self.topology.rate(vehicle, kbit))

    def delay_file(self, vehicle: str) -> Path:
        return delay_file(self.workdir, vehicle)

    def delay(self, vehicle: str, ms: float) -> None:
        """Hold a truck's traffic ``ms`` each way (0: none); needs ``delay_relay``."""
        if not self.delay_relay:
            raise LabError("this lab routes no truck through a delay relay (start it with one)")
        set_delay(self.workdir, vehicle, ms)


def delay_file(workdir: Path, vehicle: str) -> Path:
    return workdir / "relay" / f"{vehicle}.delay"


def set_delay(workdir: Path, vehicle: str, ms: float) -> None:
    if not 0.0 <= ms <= 10_000.0:
        raise ValueError(f"delay must be 0–10000 ms, got {ms!r}")
    path = delay_file(workdir, vehicle)
    if not path.exists():
        raise LabError(f"{vehicle} has no delay relay in this lab ({path} is missing)")
    path.write_text(f"{ms:g}\n")
