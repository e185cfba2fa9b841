"""The latency and fleet benches run end to end on a small stack (real router, controller and plc processes, PLC
emulators in a child process): every pose is tied to its own setpoint and the reports carry their figures.
Nothing here asserts a time: the benches measure, the tests check that what they measure is there."""

from __future__ import annotations

import argparse

import pytest

from tools.bench import build_parser, passthrough
from tools.bench.fleet import fleet_sizes
from tools.bench.fleet import run as run_fleet
from tools.bench.latency import run_latency


def bench_args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


@pytest.mark.timeout(300)
def test_latency_bench_times_every_pose_of_both_controllers_and_of_the_floor() -> None:
    report = run_latency(bench_args("latency", "--latency-samples", "20", "--pose-rate", "20"))
    assert set(report.figures) == {
        "pose_to_setpoint_p50",
        "pose_to_setpoint_p99",
        "robust_pose_to_setpoint_p50",
        "robust_pose_to_setpoint_p99",
        "pass_through_floor_p50",
        "pass_through_floor_p99",
        "hybrid_over_floor_p50",
        "robust_over_floor_p50",
        "tls_cost_p50",
        "tls_cost_p99",
    }
    for figure in report.figures.values():
        assert figure.value is not None and figure.value > 0
        assert figure.baseline_value is not None and figure.baseline_value > 0
    assert report.figures["pose_to_setpoint_p50"].target == "ratio <= 1.5"
    assert report.figures["pass_through_floor_p50"].met is None  # the floor explains the figure, it has no target
    floor_p50 = report.figures["pass_through_floor_p50"].value
    for name in ("hybrid", "robust"):
        over = report.figures[f"{name}_over_floor_p50"]
        assert over.target == "ratio <= 1.2" and over.baseline_value == floor_p50
    assert report.figures["hybrid_over_floor_p50"].value == report.figures["pose_to_setpoint_p50"].value
    timed = "20 poses timed, 0 without a matching write, 0 with the same speed"
    assert report.notes[0].startswith(f"controller (hybrid) and plc: {timed}"), report.notes[0]
    # The robust controller holds its speed on some poses of the ramp: those are untimed, none is missing.
    robust = report.notes[1]
    assert robust.startswith("controller (robust) and plc, last: ") and ", 0 without a matching write" in robust
    timed_robust = int(robust.split(": ")[1].split(" poses timed")[0])
    untimed_robust = int(robust.split("write, ")[1].split(" with the same")[0])
    assert timed_robust > 0 and timed_robust + untimed_robust == 20, robust
    assert report.notes[2].startswith("pass-through stand-ins") and timed in report.notes[2], report.notes[2]
    assert report.notes[3].startswith(f"secured (mutual TLS, the ACL; hybrid), after the others: {timed}")
    assert report.figures["tls_cost_p50"].target == "ratio <= 1.1"
    assert report.figures["tls_cost_p50"].baseline_value == report.figures["pose_to_setpoint_p50"].value
    assert "kernel's receive stamp" in report.notes[-2]
    assert report.notes[-1].startswith("this machine's caches: one controller step"), report.notes[-1]


def test_latency_floor_can_be_left_out_and_stand_ins_refuse_a_plc_without_its_port() -> None:
    assert bench_args("latency").floor is True
    assert bench_args("latency", "--no-floor").floor is False
    assert bench_args("latency").latency_tls is True and bench_args("latency", "--no-latency-tls").latency_tls is False
    with pytest.raises(SystemExit) as exit_info:
        passthrough.main(["plc", "--vehicle", "floor-1", "--connect", "tcp/127.0.0.1:9"])
    assert exit_info.value.code == 2


@pytest.mark.timeout(300)
def test_fleet_bench_drives_the_trucks_it_is_asked_for_with_each_controller_and_the_floor() -> None:
    args = bench_args("fleet", "--vehicles", "3", "--per-process", "2", "--fleet-seconds", "1")
    report = run_fleet(args)
    rows = {row.split(", 3 trucks")[0]: row for row in report.notes if ", 3 trucks: p99 " in row}
    assert set(rows) == {"hybrid", "robust", "pass-through", "secured: hybrid"}, report.notes
    for who, row in rows.items():
        assert "0/30 poses without a setpoint" in row, row
        untimed = int(row.split("setpoint, ")[1].split(" untimed")[0])
        assert who == "robust" or untimed == 0, row  # the hybrid's speed changes on every pose of the ramp
    assert "2 trucks per controller process" in report.notes[-1]
    for who, figure_name in (("hybrid", "trucks_at_10hz"), ("robust", "trucks_at_10hz_robust")):
        p99 = float(rows[who].split("p99 ")[1].split(" ms")[0])
        figure = report.figures[figure_name]
        assert figure.value == (3.0 if p99 <= 20.0 else 0.0)
        assert figure.met is False  # 3 trucks are short of the 100 aimed for
        p50 = float(rows[who].split("p50 ")[1].split(" ms")[0])
        over = report.figures[f"{who}_over_floor_p50"]
        assert over.value is not None and round(over.value, 2) == p50 and over.target == "ratio <= 1.2"
        assert over.baseline_value is not None and over.baseline_value > 0
    hybrid = report.figures["trucks_at_10hz"]
    assert report.figures["trucks_at_10hz_secured"].baseline_value == (hybrid.value or None)
    assert "floor_p99_at_target" not in report.figures  # one size asked for: no sweep, no floor at 100 trucks


def test_fleet_controllers_are_named_once_each() -> None:
    assert bench_args("fleet").fleet_controllers == ("hybrid", "robust")
    assert bench_args("fleet", "--fleet-controllers", "robust").fleet_controllers == ("robust",)
    for bad in ("", "pid", "hybrid,hybrid"):
        with pytest.raises(SystemExit):
            bench_args("fleet", "--fleet-controllers", bad)


def test_fleet_sizes_are_increasing_counts() -> None:
    assert fleet_sizes("10,20,50") == [10, 20, 50]
    for bad in ("", "10,x", "0,10", "20,10", "10,10"):
        with pytest.raises(argparse.ArgumentTypeError):
            fleet_sizes(bad)
