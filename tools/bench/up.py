"""``forkfleet bench up``: ``forkfleet up`` with two trucks, from start to every liveliness token up; and
``forkfleet up --secure`` (mutual TLS, the ACL; certificates made beforehand), launches interleaved."""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from services.common.zenoh_config import free_port
from tools.bench.report import BenchReport, Figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--up-runs", type=int, default=3, help="launches timed")


def launch_once(folder: Path, security: Path | None = None) -> tuple[float, float]:
    """(seconds the launcher reports, seconds from spawning it to that line); ``security``: secured, with the
    certificates in that folder."""
    log = folder / "up.log"
    secure = ["--secure", str(security)] if security is not None else []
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
                f"{'tls' if security else 'tcp'}/127.0.0.1:{free_port()}",
                "--logs",
                str(folder / "logs"),
                *secure,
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


def make_certificates(folder: Path) -> float:
    """The certificates ``up --secure --vehicles 2`` uses, made once (s)."""
    from schemas.acl import Fleet
    from tools.security import folder as security

    begin = time.monotonic()
    security.make(folder / "security", Fleet(("forklift-1", "forklift-2")))
    return time.monotonic() - begin


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("up")
    reported, wall, secure_wall = [], [], []
    with tempfile.TemporaryDirectory() as keys:
        made = make_certificates(Path(keys))
        for _ in range(args.up_runs):  # interleaved: the machine is shared
            with tempfile.TemporaryDirectory() as tmp:
                a, b = launch_once(Path(tmp))
                reported.append(a)
                wall.append(b)
            with tempfile.TemporaryDirectory() as tmp:
                secure_wall.append(launch_once(Path(tmp), Path(keys) / "security")[1])
    worst = max(wall)
    report.figures["up_to_all_tokens_2_trucks"] = Figure(worst, "s", target="<= 5 s", met=worst <= 5.0)
    secure, plain = statistics.median(secure_wall), statistics.median(wall)
    report.figures["up_secure_vs_insecure"] = Figure(
        secure, "s", baseline="forkfleet up, insecure (median)", baseline_value=plain, target="ratio <= 1.5",
        met=secure / plain <= 1.5,
    )  # fmt: skip
    report.notes.append(
        f"secure launches: {', '.join(f'{w:.2f}' for w in secure_wall)} s; the certificates for 11 identities "
        f"took {made:.2f} s to make, once, beforehand"
    )
    report.notes.append(
        f"{args.up_runs} launches; from spawning `forkfleet up` to its 'fleet up' line: "
        f"{', '.join(f'{w:.2f}' for w in wall)} s (the launcher's own count: "
        f"{', '.join(f'{r:.1f}' for r in reported)} s)"
    )
    return report
