"""``forkfleet bench lab``'s arithmetic: each pose → command pair counted in the phase its pose arrived in."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.bench.lab import _latencies


def test_pairs_fall_in_the_phase_and_turn_their_pose_arrived_in(tmp_path: Path) -> None:
    pairs = tmp_path / "probe.jsonl"
    rows = [(100, 1_100_000), (250, 2_250_000), (400, 400_500), (900, 901_000)]  # (pose arrival, command arrival)
    pairs.write_text(
        "".join(json.dumps({"pose_stamp": i, "pose": p, "cmd": c}) + "\n" for i, (p, c) in enumerate(rows))
    )
    windows = {"undisturbed": [(0, 200), (800, 1000)], "cut": [(200, 300)], "loss 20 %": [(300, 800)]}
    got = _latencies(pairs, windows)
    expected = {"undisturbed": [1.0999, 0.9001], "cut": [2.24975], "loss 20 %": [0.4001]}
    assert set(got) == set(expected)
    for phase, values in expected.items():
        assert got[phase] == pytest.approx(values), phase
