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


@pytest.mark.timeout(180)
def test_latency_bench_times_every_pose_of_the_stack_and_of_its_floor() -> None:
    report = run_latency(bench_args("latency", "--latency-samples", "20", "--pose-rate", "20"))
    assert set(report.figures) == {
        "pose_to_setpoint_p50",
        "pose_to_setpoint_p99",
        "pass_through_floor_p50",
        "pass_through_floor_p99",
        "tls_cost_p50",
        "tls_cost_p99",
    }
    for figure in report.figures.values():
        assert figure.value is not None and figure.value > 0
        assert figure.baseline_value is not None and figure.baseline_value > 0
    assert report.figures["pose_to_setpoint_p50"].target == "ratio <= 1.5"
    assert report.figures["pass_through_floor_p50"].met is None  # the floor explains the figure, it has no target
    timed = "20 poses timed, 0 without a matching write; 20 baseline round trips"
    assert report.notes[0].startswith(f"controller and plc: {timed}"), report.notes[0]
    assert report.notes[1].startswith("pass-through stand-ins") and timed in report.notes[1], report.notes[1]
    assert report.notes[2].startswith("the controller and plc take "), report.notes[2]
    assert report.notes[3].startswith(f"secured (mutual TLS, the ACL), after the others: {timed}"), report.notes[3]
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


@pytest.mark.timeout(120)
def test_fleet_bench_drives_the_trucks_it_is_asked_for() -> None:
    args = bench_args("fleet", "--vehicles", "3", "--per-process", "2", "--fleet-seconds", "1")
    report = run_fleet(args)
    row = report.notes[0]
    assert row.startswith("3 trucks: p99 ") and "0/30 poses without a setpoint" in row, row
    assert "2 trucks per controller process" in report.notes[-1]
    p99 = float(row.split("p99 ")[1].split(" ms")[0])
    figure = report.figures["trucks_at_10hz"]
    assert figure.value == (3.0 if p99 <= 20.0 else 0.0)
    assert figure.met is False  # 3 trucks are short of the 50 aimed for
    secured = next(n for n in report.notes if n.startswith("secured: 3 trucks: p99 "))
    assert "0/30 poses without a setpoint" in secured, "a group identity per two trucks, one of its own for the third"
    assert report.figures["trucks_at_10hz_secured"].baseline_value == (figure.value or None)


def test_fleet_sizes_are_increasing_counts() -> None:
    assert fleet_sizes("10,20,50") == [10, 20, 50]
    for bad in ("", "10,x", "0,10", "20,10", "10,10"):
        with pytest.raises(argparse.ArgumentTypeError):
            fleet_sizes(bad)
