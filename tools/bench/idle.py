"""``forkfleet bench idle``: what a standing truck costs. Trucks in the network lab (root), online, no goal; each
of a truck's processes (its router, simulator, localisation, controller, plc and black box) has its CPU time
read from ``/proc`` over the window, and the sum per truck is the figure (target: 5 % of a core).

The baseline, in the same run and the same namespace: a process that opens a Zenoh session on the truck's router
and does nothing — what any one of the truck's processes costs before it does its work.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from tools.bench.lab import wait_online
from tools.bench.report import BenchReport, Figure
from tools.lab.netlab import NetLab, missing
from tools.lab.topology import Topology

ROLES = ("router", "sim", "localisation", "controller", "plc", "recorder")
TARGET = 5.0
"""% of a core an idle truck may take, all its processes together."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--idle-trucks", type=int, default=2, metavar="N", help="trucks in the lab (default 2)")
    parser.add_argument("--idle-seconds", type=float, default=60.0, metavar="S", help="window, s (default 60)")
    parser.add_argument("--idle-settle", type=float, default=10.0, metavar="S", help="wait before it, s (default 10)")


def cpu_seconds(pid: int, children: bool = False) -> float:
    """User and system CPU time of one process (all its threads), s, and with ``children`` that of its children
    alive now; 0 once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split() if children else []
    except OSError:
        return 0.0
    own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return own + sum(cpu_seconds(int(kid), children=True) for kid in kids)


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("idle")
    if (why := missing()) is not None:
        report.figures["idle_truck"] = Figure(None, "% of a core", why=why)
        return report
    trucks = tuple(f"forklift-{i}" for i in range(1, args.idle_trucks + 1))
    with tempfile.TemporaryDirectory() as tmp:
        shares = _measure(Path(tmp), trucks, args.idle_settle, args.idle_seconds)
    summarise(report, shares, trucks)
    report.notes.append(f"{len(trucks)} trucks standing, online, no goal; {args.idle_seconds:g} s after "
                        f"{args.idle_settle:g} s")  # fmt: skip
    return report


def summarise(report: BenchReport, shares: dict[str, float], trucks: tuple[str, ...]) -> None:
    """The figures from each process's share (``<truck>/<role>`` and ``<truck>/session``, % of a core): each
    role's mean over the trucks, and the costliest truck's sum against the target."""
    floor = sum(shares[f"{t}/session"] for t in trucks) / len(trucks)
    per_truck = {t: sum(shares[f"{t}/{role}"] for role in ROLES) for t in trucks}
    for role in ROLES:
        mean = sum(shares[f"{t}/{role}"] for t in trucks) / len(trucks)
        report.figures[f"idle_{role}"] = Figure(
            mean, "% of a core", baseline="an idle Zenoh session", baseline_value=floor
        )
    worst = max(per_truck.values())
    report.figures["idle_truck"] = Figure(
        worst, "% of a core", baseline="an idle Zenoh session, same run", baseline_value=floor,
        target=f"<= {TARGET:g}", met=worst <= TARGET,
    )  # fmt: skip
    report.notes.append("per truck: " + ", ".join(f"{t} {v:.1f} %" for t, v in per_truck.items()))


def _measure(workdir: Path, trucks: tuple[str, ...], settle: float, seconds: float) -> dict[str, float]:
    """% of a core each process took over the window, by ``<truck>/<role>`` (and ``<truck>/session``)."""
    with NetLab(Topology(trucks, tag="ffidle"), workdir) as lab:
        lab.start()
        wait_online(lab)
        for truck in trucks:
            lab.spawn(lab.topology.truck(truck), "session", [lab.local], module="tools.bench.idle_session")
        time.sleep(settle)
        keys = [f"{t}/{role}" for t in trucks for role in (*ROLES, "session")]
        pids = {key: lab.processes[key].pid for key in keys}
        before = {key: cpu_seconds(pid) for key, pid in pids.items()}
        start = time.monotonic()
        time.sleep(seconds)
        elapsed = time.monotonic() - start
        after = {key: cpu_seconds(pid) for key, pid in pids.items()}
        if dead := lab.dead():
            raise RuntimeError(f"exited during the window: {', '.join(dead)}")
    return {key: 100.0 * (after[key] - before[key]) / elapsed for key in keys}
