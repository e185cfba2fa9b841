"""``forkfleet bench vda5050`` on a few samples and trucks: every figure measured against its baseline, and the
functional ones (nothing missed, nothing lost) hold. The timings themselves are the benchmark's to report."""

from __future__ import annotations

import argparse

import pytest

from tools.bench import vda5050


@pytest.mark.timeout(180)
def test_bench_vda5050_measures_every_figure() -> None:
    report = vda5050.run(argparse.Namespace(vda_samples=10, vda_trucks=3, vda_seconds=3.0))
    assert set(report.figures) == {
        "event_to_state_p50", "event_to_state_p90", "floor_zenoh_to_mqtt_p50", "event_to_state_over_floor_p50",
        "events_missed", "fleet_state_hz_slowest", "fleet_visualization_hz_slowest", "fleet_lost",
        "fleet_gateway_cpu",
    }  # fmt: skip
    for name in ("event_to_state_p50", "floor_zenoh_to_mqtt_p50", "event_to_state_over_floor_p50"):
        assert report.figures[name].ratio is not None and report.figures[name].ratio > 0, name
    assert report.figures["events_missed"].value == 0
    assert report.figures["fleet_lost"].value == 0
    assert report.figures["fleet_visualization_hz_slowest"].value > 0
    assert report.figures["fleet_gateway_cpu"].value is not None
