"""The controllers' fingerprint: closed-loop results of every controller on the paper's scenarios and a slice of
the ring, single runs (float arithmetic) and batches (numpy), from fixed seeds.

``tests/test_controller_golden.py`` holds today's code to the stored fingerprint (to 1e-9), so a restructuring
that changes behaviour shows up; ``python -m tests.golden.controller --write`` stores a new one after a change
that is meant to alter it.

The batches run numpy's vectorised sin/cos, whose AVX-512 kernels round differently (by an ulp or two) from the
AVX2 ones; a closed loop of thousands of steps carries that into the 1e-9 digits. Both the stored fingerprint and
the test's therefore come from a fresh interpreter with the AVX-512 dispatch switched off (``SIMD_ENVIRONMENT``),
so the fingerprint is the same on every x86-64 machine with AVX2, with or without AVX-512.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sim.closed_loop import Scenario, simulate, simulate_batch
from sim.scenarios import scenario

GOLDEN = Path(__file__).with_name("controller.json")
SIMD_ENVIRONMENT = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}
"""Read by numpy at import: its AVX-512 groups off, its ufuncs take the AVX2 kernels the fingerprint holds."""
CONTROLLERS = ("hybrid", "global", "robust")
PAPER_SCENARIOS = ("paper-experiment", "paper-sim-none", "paper-sim-random", "paper-sim-constant")
RING_RUNS = 96
"""Ring starts in the batch (the first of the ring's 864: all distances and bearings, a few headings)."""
SINGLE_RING_STARTS = (0, 17, 40, 95)
TRAJECTORY_SUMS = ("v_cmd", "delta_cmd", "mode", "rho", "theta_e", "V_g")


def with_controller(s: Scenario, controller: str) -> Scenario:
    return replace(s, params=replace(s.params, controller=controller))  # type: ignore[arg-type]


def _numbers(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _numbers(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [None if np.isnan(v) else float(v) for v in value.astype(float)]
    if isinstance(value, bool | int | float) or value is None:
        return value
    return float(value)


def _single(s: Scenario, seed: int, index: int = 0) -> dict[str, Any]:
    run = simulate(s, seed=seed, index=index)
    metrics = {k: np.atleast_1d(np.asarray(v)) for k, v in run.metrics.items()}
    out: dict[str, Any] = {"metrics": {k: v[0] for k, v in _numbers(metrics).items()}}
    out["trajectory_sums"] = {name: float(np.sum(np.abs(run.trajectory[name]))) for name in TRAJECTORY_SUMS}
    return out


def fingerprint() -> dict[str, Any]:
    result: dict[str, Any] = {}
    for controller in CONTROLLERS:
        for name in PAPER_SCENARIOS:
            result[f"{name}/{controller}"] = _single(with_controller(scenario(name), controller), seed=0)
        ring = with_controller(scenario("ring"), controller)
        batch = simulate_batch(ring, RING_RUNS, seed=1)
        result[f"ring-batch/{controller}"] = _numbers(batch.metrics)
        for index in SINGLE_RING_STARTS:
            result[f"ring-single-{index}/{controller}"] = _single(ring, seed=1, index=index)
    return result


def pinned_fingerprint() -> Any:
    """``fingerprint()`` computed in a fresh interpreter under ``SIMD_ENVIRONMENT``, as JSON values."""
    done = subprocess.run(
        [sys.executable, "-m", "tests.golden.controller", "--json"],
        env={**os.environ, **SIMD_ENVIRONMENT},
        cwd=Path(__file__).parents[2],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--write", action="store_true", help=f"store the fingerprint in {GOLDEN}")
    parser.add_argument("--json", action="store_true", help="print this interpreter's fingerprint as JSON")
    args = parser.parse_args()
    if args.json:
        print(json.dumps(fingerprint()))
        return 0
    text = json.dumps(pinned_fingerprint(), indent=1, sort_keys=True)
    if args.write:
        GOLDEN.write_text(text + "\n")
        print(f"wrote {GOLDEN}")
    else:
        print(text[:2000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
