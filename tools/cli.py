"""``forkfleet``: one command, with a subcommand per tool.

Examples::

    forkfleet sim --scenario paper-experiment --json
    forkfleet montecarlo --scenario ring --runs 864
    forkfleet paper --out paper-out
    forkfleet tune --noise-position 0.008 --noise-heading 0.1deg --noise-speed 0.01 --noise-steer 0.01 \\
        --gains paper-experiment
    forkfleet bench sim
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
from collections.abc import Sequence

VIEWER_MODULES = ("rerun", "matplotlib", "pyarrow")
"""What the ``viewer`` extra brings (replay, report, plots, what-if); the services and the runtime image do
without them."""
# subcommand -> (module, one-line help); modules are imported only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("tools.simulate", "run one offline closed-loop simulation"),
    "montecarlo": ("tools.montecarlo", "run many simulations at once (numpy batch)"),
    "paper": ("tools.paper", "reproduce the paper's figures and claims"),
    "floor": ("tools.floor", "the time-optimal arrival (CasADi), against T* and a controller"),
    "tune": ("tools.tune", "derive Ω_l thresholds from noise bounds"),
    "bench": ("tools.bench", "run a benchmark and write bench-results/NAME.json"),
    "nav200": ("tools.nav200_cmd", "NAV200 tools: decode telegrams, probe a sensor, run the emulator"),
    "router": ("tools.router", "a Zenoh router in a Python session"),
    "security": ("tools.security.main", "identities, certificates and the router's ACL for a fleet"),
    "layout": ("tools.layout_cmd", "check or draw a site's layout (LIF 1.0), or write the reference warehouse"),
    "profile": ("tools.profile_cmd", "show or check a vehicle profile (geometry, limits, NAV200 mount, register map)"),
    "plc": ("services.plc.main", "the PLC actuation service (drive command → Modbus RTU setpoints)"),
    "check": ("tools.check", "exit 0 when liveliness tokens are up (health checks)"),
    "demo": ("tools.demo", "the whole stack on the simulator: two goals, recorded, converted for Rerun"),
    "up": ("tools.launcher", "the whole stack on this machine (router, simulator, trucks, dispatcher)"),
    "lab": ("tools.lab.main", "a site across network namespaces, each truck its own host; impair its Wi-Fi (root)"),
    "goal": ("tools.ops.goal", "send a truck (or 'any') to a pose"),
    "mission": ("tools.ops.mission_cmd", "run a mission (poses with dwell times) from a JSON file"),
    "cancel": ("tools.ops.cancel_cmd", "cancel a truck's goal, queue and mission"),
    "estop": ("tools.ops.estop_cmd", "engage or release the e-stop of a truck or of all"),
    "status": ("tools.ops.status_cmd", "the fleet: services, poses, modes, goals, faults"),
    "record": ("services.recorder.main", "record every topic to MCAP"),
    "replay": ("tools.replay.main", "MCAP recordings into Rerun (.rrd, a viewer, or a web viewer)"),
    "report": ("tools.report", "per-goal report of a recording (Markdown, JSON, plots)"),
    "what-if": ("tools.whatif", "re-simulate a recording's goals with a changed controller"),
    "dispatcher": ("services.dispatcher.main", "the fleet dispatcher"),
    "vda5050": ("services.vda5050.main", "the VDA 5050 gateway: MQTT master controls drive the trucks"),
    "broker": ("tools.broker", "an MQTT broker (amqtt) for VDA 5050, where the site has none"),
    "controller": ("services.controller.main", "the controller service (pose → drive command)"),
    "localisation": ("services.localisation.main", "the localisation service (NAV200 → pose)"),
}


ACTIONS: dict[str, dict[str, tuple[str, str]]] = {
    "sim": {"serve": ("tools.sim_serve", "the online simulator: each truck's NAV200 and PLC emulators on TCP ports")},
    "plc": {
        "emulate": ("tools.plc_emulate", "a PLC emulator (Modbus RTU) on a pty or a TCP port"),
        "probe": ("tools.plc_probe", "read (and, lifted, bench-test) a PLC for commissioning"),
    },
}
"""``forkfleet COMMAND ACTION``: a second word naming another tool of the same family. Every command and action
is a module with ``build_parser(parser)`` and ``run(args)``."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="forkfleet", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("command", choices=sorted(COMMANDS), help="subcommand")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        parser = build_parser()
        parser.print_help()
        print("\ncommands:")
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:12s} {text}")
            for action, (_, action_text) in ACTIONS.get(name, {}).items():
                print(f"  {name + ' ' + action:12s} {action_text}")
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"forkfleet: unknown command {name!r}; commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    target = COMMANDS[name][0]
    if rest and rest[0] in ACTIONS.get(name, {}):
        target, name, rest = ACTIONS[name][rest[0]][0], f"{name} {rest[0]}", rest[1:]
    module = importlib.import_module(target)
    sub = module.build_parser(
        argparse.ArgumentParser(
            prog=f"forkfleet {name}",
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
    )
    try:
        code: int = module.run(sub.parse_args(rest))
    except ModuleNotFoundError as error:
        if error.name and error.name.split(".")[0] in VIEWER_MODULES:
            print(
                f"forkfleet {name}: needs {error.name}, which the slim install leaves out: "
                "pip install 'forkfleet[viewer]'",
                file=sys.stderr,
            )
            return 2
        raise
    return code


def entry() -> None:
    """The process's entry point (the ``forkfleet`` script, ``python -m tools.cli``): run the command, flush, and
    leave without Python's interpreter finalisation.

    Every command has closed its sessions, files and recordings by the time ``main`` returns. Zenoh's own
    (native) threads may still be finishing a callback then; a native thread that asks for the GIL while Python
    finalises is ended mid-call, which aborts the whole process (SIGABRT: a clean SIGTERM seen as a crash, under
    CPU load). Leaving with ``os._exit`` skips only that finalisation."""
    code = main()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing left to say
            stream.flush()
    logging.shutdown()
    os._exit(code)


if __name__ == "__main__":
    entry()
