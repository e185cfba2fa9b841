"""``forkfleet bench faults``: every fault of the safety chain on one simulated truck (``tools.bench.faultlab``),
a row each: time to a zero drive setpoint at the PLC, cycles with a non-zero setpoint during the outage, time to
standstill and the distance rolled against the stopping distance, what became of the goal, and the messages the
recording lost (seen by the lab's own subscriber, missing from the recorder's files).

The faults: SIGKILL and SIGSTOP of every process (router, localisation, controller, plc, dispatcher, recorder;
a killed one is restarted as ``forkfleet up`` would), a router restart, the NAV200 silent, answering with error
telegrams, with low quality, its port closed and reopened, its replies delayed past the driver's timeout, its pose
jumping 3 m; the PLC's port closed and reopened and its replies delayed; a bus flood; forged commands and a forged
release.
"""

from __future__ import annotations

import argparse
import re
import signal
import tempfile
from pathlib import Path

from tools.bench.fault_cases import (
    FORGERIES,
    ZERO_WITHIN,
    Outcome,
    outage_faults,
    run_forged_command,
    run_forged_release,
    run_outage,
)
from tools.bench.faultlab import FaultLab
from tools.bench.report import BenchReport, Figure
from tools.replay.read import ReadReport, read_files


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--faults", metavar="REGEX", help="only the faults whose name matches (default: all)")


def run_all(lab: FaultLab, only: str | None = None) -> list[Outcome]:
    wanted = re.compile(only) if only else None
    outcomes: list[Outcome] = []
    for fault in outage_faults():
        if wanted is None or wanted.search(fault.name):
            outcomes.append(run_outage(lab, fault))
    for how in FORGERIES:
        if wanted is None or wanted.search(f"forged command ({how})"):
            outcomes.append(run_forged_command(lab, how))
    if wanted is None or wanted.search("forged release"):
        outcomes.append(run_forged_release(lab))
    return outcomes


def count_lost(lab: FaultLab, outcomes: list[Outcome]) -> None:
    """Stop the recorder (so its last part is complete) and count, per fault, what the lab saw and it lacks."""
    lab.signal("recorder", signal.SIGTERM)
    parts = sorted((lab.folder / "recordings").glob("*.mcap"))
    recorded = {(r.topic, r.data) for r in read_files(parts, ReadReport(), include_invalid=True)}
    for out in outcomes:
        seen = lab.witness.between(*out.window)
        out.lost = sum(1 for item in seen if item not in recorded)
        if out.fault == "SIGKILL recorder":
            lead = lab.witness.between(out.injected - 5.0, out.injected)
            out.lost_before = sum(1 for item in lead if item not in recorded)
            seconds = out.lost_before / max(1.0, len(lead) / 5.0)
            out.notes.append(
                f"{out.lost_before} of them (≈ {seconds:.2f} s of traffic) received before the kill and not yet "
                "flushed, the rest sent while it was down"
            )
            out.lost_seconds = seconds


def row(out: Outcome) -> str:
    def ms(value: float | None) -> str:
        return "—" if value is None else f"{value * 1e3:.0f} ms"

    rolled = "—" if out.travelled is None else f"{out.travelled:.2f}/{out.allowed:.2f} m"
    cells = [
        out.fault,
        f"zero {ms(out.zero_after)}",
        f"non-zero in outage {out.nonzero_in_outage}",
        f"standstill {ms(out.standstill_after)}",
        f"rolled {rolled}",
        f"goal {out.goal}",
        f"lost {'—' if out.lost is None else out.lost}",
        "ok" if out.ok else "PROBLEM: " + "; ".join(out.problems),
    ]
    return " | ".join(cells) + ("" if not out.notes else "  (" + "; ".join(out.notes) + ")")


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("faults")
    with tempfile.TemporaryDirectory() as tmp, FaultLab(Path(tmp)) as lab:
        outcomes = run_all(lab, getattr(args, "faults", None))
        count_lost(lab, outcomes)
    stops = [o for o in outcomes if o.expect_stop]
    worst = max((o.zero_after - o.grace for o in stops if o.zero_after is not None), default=None)
    report.figures["worst_time_to_zero_setpoint"] = Figure(
        None if worst is None else worst * 1e3,
        "ms",
        target=f"<= {ZERO_WITHIN * 1e3:.0f} ms for every fault that stops the truck (after the heartbeat timeout "
        "for a silent fleet)",
        met=worst is not None and worst <= ZERO_WITHIN and all(o.zero_after is not None for o in stops),
        why=None if worst is not None else "no fault that stops the truck was run",
    )
    report.figures["faults_meeting_every_target"] = Figure(
        float(sum(o.ok for o in outcomes)),
        "faults",
        baseline="faults run",
        baseline_value=float(len(outcomes)),
        target="all",
        met=all(o.ok for o in outcomes),
    )
    report.notes += [row(o) for o in outcomes]
    return report
