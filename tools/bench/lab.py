"""``forkfleet bench lab``: does the onboard loop notice the Wi-Fi? One truck in the network lab (root), driving
goals back and forth, its link undisturbed, then cut, then losing 20 % of its packets; the pose → command time
of its controller in each phase, as an onboard subscriber sees it (``tools.lab.probe``: the arrival of a pose and
of the command that answers it, tied by ``pose_stamp``), against the undisturbed phase of the same run.

The truck runs the ``continue`` comms-loss policy, so it drives through every phase (under ``stop`` it would
hold during the cut, and a standing truck's loop is not the one to compare).
"""

from __future__ import annotations

import argparse
import json
import signal
import tempfile
import time
from pathlib import Path

from tools.bench.report import BenchReport, Figure
from tools.bench.setpoints import percentile
from tools.lab.netlab import NetLab, missing
from tools.lab.topology import Topology

TRUCK = "forklift-1"
PHASES = ("undisturbed", "cut", "loss 20 %")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--lab-phase", type=float, default=40.0, metavar="S", help="s per phase, in 5 s turns (default 40)"
    )


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("lab")
    if (why := missing()) is not None:
        for phase in PHASES[1:]:
            report.figures[f"onboard_p99_{_name(phase)}"] = Figure(None, "ms", why=why)
        return report
    with tempfile.TemporaryDirectory() as tmp:
        latencies = _measure(Path(tmp), args.lab_phase)
    if empty := [phase for phase in PHASES if not latencies[phase]]:
        for phase in PHASES[1:]:
            report.figures[f"onboard_p99_{_name(phase)}"] = Figure(
                None, "ms", why=f"no pose answered in the black box during: {', '.join(empty)}"
            )
        return report
    base = latencies["undisturbed"]
    for phase in PHASES:
        values = latencies[phase]
        report.notes.append(
            f"{phase}: {len(values)} poses answered, p50 {percentile(values, 50):.2f} ms, "
            f"p99 {percentile(values, 99):.2f} ms"
        )
    for phase in PHASES[1:]:
        report.figures[f"onboard_p99_{_name(phase)}"] = Figure(
            percentile(latencies[phase], 99),
            "ms",
            baseline="undisturbed p99, same run",
            baseline_value=percentile(base, 99),
            target="ratio <= 1.1",
            met=percentile(latencies[phase], 99) <= 1.1 * percentile(base, 99),
        )
    report.notes.append(
        "pose → command on the truck: an onboard subscriber's arrival time of the command minus that of its pose; "
        f"{args.lab_phase:g} s per phase in {SLICE:g} s turns, the truck driving 5 m goals back and forth (continue "
        "policy)"
    )
    return report


def _name(phase: str) -> str:
    return phase.split(maxsplit=1)[0]


SLICE = 5.0
"""s of one phase in one round: the phases take turns, so a drift of the machine's speed weighs on all alike."""


def _measure(workdir: Path, seconds: float) -> dict[str, list[float]]:
    settings = workdir / "continue.json"
    settings.write_text(json.dumps({"comms_loss": {"policy": "continue"}}))
    topology = Topology((TRUCK,), tag="ffbench")
    windows: dict[str, list[tuple[int, int]]] = {phase: [] for phase in PHASES}
    pairs = workdir / "probe.jsonl"
    with NetLab(topology, workdir, controller_settings=settings) as lab:
        lab.start()
        wait_online(lab)  # (the truck's router is up: the probe connects to it)
        probe = lab.spawn(topology.truck(TRUCK), "probe", [TRUCK, str(pairs)], module="tools.lab.probe")
        impair = {"undisturbed": lambda: None, "cut": lambda: lab.cut(TRUCK), "loss 20 %": lambda: lab.loss(TRUCK, 0.2)}
        for round_ in range(max(1, round(seconds / SLICE))):
            # A goal sent while the link carries it (5 m one way, then back); the truck drives it through the round.
            lab.heal(TRUCK)
            time.sleep(1.5)  # the truck's router back on the fleet's
            lab.cli(
                topology.fleet, ["goal", TRUCK, f"--pose={5.0 if round_ % 2 == 0 else 0.0},0,0", "--id", f"b-{round_}"]
            )
            time.sleep(0.5)
            for phase in PHASES:
                lab.heal(TRUCK)
                impair[phase]()
                begin = time.monotonic_ns()
                time.sleep(SLICE)
                windows[phase].append((begin, time.monotonic_ns()))
        lab.heal(TRUCK)
        lab.signal(f"{TRUCK}/probe", signal.SIGTERM)
        probe.wait(10.0)
    return _latencies(pairs, windows)


def wait_online(lab: NetLab, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        done = lab.cli(lab.topology.fleet, ["status", "--json"], timeout=10.0)
        if done.returncode == 0 and any(v["online"] and v["pose"] for v in json.loads(done.stdout)["vehicles"]):
            return
        time.sleep(0.5)
    raise RuntimeError(f"the lab's truck did not come online within {timeout:.0f} s: {lab.dead()}")


def _latencies(pairs: Path, windows: dict[str, list[tuple[int, int]]]) -> dict[str, list[float]]:
    """Milliseconds from each pose's arrival to its command's, by the phase the pose arrived in."""
    out: dict[str, list[float]] = {phase: [] for phase in windows}
    for line in pairs.read_text().splitlines():
        pair = json.loads(line)
        for phase, slices in windows.items():
            if any(begin <= pair["pose"] < end for begin, end in slices):
                out[phase].append((pair["cmd"] - pair["pose"]) / 1e6)
    return out
