"""``forkfleet bench traffic``: the fast simulation under traffic control against the ghost bound of the same
run, with its figures and targets (a short run: the long one is the benchmark's)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tools.bench import traffic


def test_bench_traffic_measures_the_fleet_against_the_ghost_in_the_same_run(tmp_path: Path) -> None:
    args = argparse.Namespace(
        site=traffic.REFERENCE, traffic_sizes=(2, 3), traffic_seeds=1, traffic_duration=150.0, traffic_jobs=1,
        traffic_stack=False,
    )  # fmt: skip
    report = traffic.run(args)
    figures = report.figures
    assert {"tasks", "collisions", "least_distance", "field_stops_per_1000_tasks", "deadlocks"} <= set(figures)
    assert figures["collisions"].value == 0 and figures["collisions"].met
    assert figures["deadlocks"].met
    least = figures["least_distance"].value
    assert least is not None and least >= 0.3
    for n in (2, 3):
        figure = figures[f"throughput_{n}_trucks"]
        assert figure.value is not None and figure.value > 0  # trucks did tasks ...
        assert figure.baseline_value is not None and figure.baseline_value > 0  # ... and so did the ghost
    assert figures["tasks"].met is False  # 10,000 tasks are the long run's, not this one's
    written = json.loads(report.write(tmp_path).read_text())
    assert written["figures"]["collisions"]["target"] == "0"


def test_bench_traffic_refuses_a_bad_fleet_size() -> None:
    import pytest

    with pytest.raises(argparse.ArgumentTypeError, match="within 1–100"):
        traffic.sizes("0,4")
    with pytest.raises(argparse.ArgumentTypeError, match="integers"):
        traffic.sizes("four")
