"""``forkfleet bench up``: ``forkfleet up`` with two trucks, from start to every liveliness token up."""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from services.common.zenoh_config import free_port
from tools.bench.report import BenchReport, Figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--up-runs", type=int, default=3, help="launches timed")


def launch_once(folder: Path) -> tuple[float, float]:
    """(seconds the launcher reports, seconds from spawning it to that line)."""
    log = folder / "up.log"
    with log.open("wb") as out:
        begin = time.monotonic()
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tools.cli",
                "up",
                "--vehicles",
                "2",
                "--router",
                f"tcp/127.0.0.1:{free_port()}",
                "--logs",
                str(folder / "logs"),
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        try:
            while True:
                text = log.read_text()
                found = re.search(r"fleet up in ([0-9.]+) s", text)
                if found:
                    return float(found.group(1)), time.monotonic() - begin
                if proc.poll() is not None or time.monotonic() - begin > 60:
                    raise RuntimeError(f"forkfleet up did not come up: {text[-500:]}")
                time.sleep(0.05)
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(30)


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("up")
    reported, wall = [], []
    for _ in range(args.up_runs):
        with tempfile.TemporaryDirectory() as tmp:
            a, b = launch_once(Path(tmp))
            reported.append(a)
            wall.append(b)
    worst = max(wall)
    report.figures["up_to_all_tokens_2_trucks"] = Figure(worst, "s", target="<= 5 s", met=worst <= 5.0)
    report.notes.append(
        f"{args.up_runs} launches; from spawning `forkfleet up` to its 'fleet up' line: "
        f"{', '.join(f'{w:.2f}' for w in wall)} s (the launcher's own count: "
        f"{', '.join(f'{r:.1f}' for r in reported)} s)"
    )
    return report
