"""``forkfleet bench latency`` (and the stack ``forkfleet bench fleet`` shares): a pose leaving localisation to the
setpoint leaving the plc service (two Zenoh hops plus the controller), against two raw Zenoh hops in the same run.

The bench stands in for localisation (it publishes ``Pose2D`` where the service would) and for the PLCs (PLC
emulators in a child process, ``tools.bench.emulators``); the real ``controller`` and ``plc`` processes run on a
real router. A setpoint has left the plc service when its Modbus frame reaches the emulator's socket:
``bench latency`` takes the kernel's receive stamp there (on loopback, the time of the service's ``send``),
``bench fleet`` the moment the emulator's pymodbus sees the bytes (later by the emulator's wake-up, with no relay
thread per truck). Each setpoint is tied to its pose by the command's ``pose_stamp``: the bench hears every
command on the bus, and the first frame carrying that command's speed after the pose left is its write (a
command whose speed equals the one before it changes no register, and is counted as untimed). The poses approach
the goal 2 mm at a time, straight on its axis, so the speed falls pose by pose under any controller. The
baseline: the same payload sizes bench → a relay process → bench, through the same router;
``bench latency`` takes one baseline sample between every two poses, so both see the same machine (a shared
2-core one) and the same bench process (emulator running). It then times pass-through stand-ins of the controller
and plc the same way (``tools.bench.passthrough``): the floor of such a pipeline, what validation, encoding and
pymodbus cost with none of forkfleet's logic.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from tools.args import positive_float, positive_int
from tools.bench.coldcache import cache_note
from tools.bench.report import BenchReport, Figure
from tools.bench.setpoints import Timings, percentile
from tools.bench.stack import Bench, RawHops, Trucks


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--latency-samples", type=positive_int, default=300)
    parser.add_argument(
        "--floor",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time pass-through stand-ins for the controller and plc (tools.bench.passthrough: decode, "
        "answer, write one Modbus frame; none of forkfleet's logic), the floor of this pipeline (default on)",
    )
    parser.add_argument(
        "--latency-tls",
        dest="latency_tls",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time the same truck secured (mutual TLS, the fleet's ACL) on a secured router, the cost of "
        "access control (default on)",
    )
    parser.add_argument(
        "--pose-rate",
        type=positive_float,
        default=10.0,
        help="poses per second in bench latency (default 10, localisation's rate; each is followed by a baseline "
        "round trip half a period later)",
    )


WARMUP_POSES = 20


def secure_truck(folder: Path, args: argparse.Namespace) -> Timings:
    """The real services' truck again, every process on a secured router as its own identity."""
    secure_folder = folder / "secured"
    secure_folder.mkdir()
    bench = Bench(secure_folder, secure=True)
    try:
        hops = RawHops(bench)
        timings = timed_truck(bench, hops, args)
        hops.close()
    finally:
        bench.close()
    return timings


def timed_truck(
    bench: Bench, hops: RawHops, args: argparse.Namespace, pass_through: bool = False, controller: str = "hybrid"
) -> Timings:
    """One truck (real services running ``controller``, or the pass-through stand-ins) timed pose by pose
    against interleaved raw hops; the first ``WARMUP_POSES`` of each are dropped."""
    trucks = Trucks(bench, 1, pass_through=pass_through, controller=controller)
    try:
        return trucks.interleaved(hops, args.latency_samples, period=1.0 / args.pose_rate, warmup=WARMUP_POSES)
    finally:
        trucks.close()


OVER_FLOOR_LIMIT = 1.2
"""The services' p50 against the pass-through floor's, measured in the same run."""


def hop_figures(report: BenchReport, prefix: str, timings: Timings) -> None:
    """p50 and p99 of ``timings`` against the raw hops interleaved with them (targets 1.5× and 2×)."""
    for q, limit in ((50, 1.5), (99, 2.0)):
        value, base = percentile(timings.latencies, q) * 1e3, percentile(timings.baseline, q) * 1e3
        report.figures[f"{prefix}p{q}"] = Figure(
            value,
            "ms",
            baseline="two raw Zenoh hops (relay)",
            baseline_value=base,
            target=f"ratio <= {limit}",
            met=value / base <= limit,
        )


def run_latency(args: argparse.Namespace) -> BenchReport:
    """The paper's hybrid, the pass-through floor and the robust controller, one after the other on one router,
    each pose by pose against interleaved raw hops; then the hybrid again secured."""
    report = BenchReport("latency")
    with tempfile.TemporaryDirectory() as tmp:
        bench = Bench(Path(tmp))
        try:
            hops = RawHops(bench)
            hybrid = timed_truck(bench, hops, args, controller="hybrid")
            floor = timed_truck(bench, hops, args, pass_through=True) if args.floor else None
            robust = timed_truck(bench, hops, args, controller="robust")
            hops.close()
        finally:
            bench.close()
        secured = secure_truck(Path(tmp), args) if args.latency_tls else None
    hop_figures(report, "pose_to_setpoint_", hybrid)
    hop_figures(report, "robust_pose_to_setpoint_", robust)
    report.notes.append(hybrid.note("controller (hybrid) and plc"))
    report.notes.append(robust.note("controller (robust) and plc, last"))
    if floor is not None:
        for q in (50, 99):
            report.figures[f"pass_through_floor_p{q}"] = Figure(
                percentile(floor.latencies, q) * 1e3,
                "ms",
                baseline="two raw Zenoh hops (relay)",
                baseline_value=percentile(floor.baseline, q) * 1e3,
            )
        floor_p50 = percentile(floor.latencies, 50) * 1e3
        for name, timings in (("hybrid", hybrid), ("robust", robust)):
            value = percentile(timings.latencies, 50) * 1e3
            report.figures[f"{name}_over_floor_p50"] = Figure(
                value,
                "ms",
                baseline="pass-through floor p50, same run",
                baseline_value=floor_p50,
                target=f"ratio <= {OVER_FLOOR_LIMIT}",
                met=value <= OVER_FLOOR_LIMIT * floor_p50,
            )
        report.notes.append(floor.note("pass-through stand-ins (tools.bench.passthrough), between the two"))
    if secured is not None:
        for q in (50, 99):
            value, base = percentile(secured.latencies, q) * 1e3, percentile(hybrid.latencies, q) * 1e3
            report.figures[f"tls_cost_p{q}"] = Figure(
                value,
                "ms",
                baseline="the same truck without TLS, same run",
                baseline_value=base,
                target="ratio <= 1.1" if q == 50 else None,
                met=value / base <= 1.1 if q == 50 else None,
            )
        report.notes.append(secured.note("secured (mutual TLS, the ACL; hybrid), after the others"))
    report.notes.append(
        f"poses at {args.pose_rate:g} Hz; a setpoint is timed by the kernel's receive stamp on the emulator's socket"
    )
    report.notes.append(cache_note(pause=1.0 / args.pose_rate))
    return report


run = run_latency
