"""``forkfleet bench step``: every controller and the robust floor timed on the same poses, in turns."""

from __future__ import annotations

import argparse

from services.controller.modes import ControllerKind
from tools.bench import step


def test_bench_step_times_every_controller_against_the_hybrid_in_the_same_run() -> None:
    report = step.run(argparse.Namespace(step_samples=3, step_pause=0.001))
    names = {f"{kind.value}_{label}" for kind in ControllerKind if kind is not ControllerKind.HYBRID
             for label in ("warm", "cold")}  # fmt: skip
    assert names | {f"{step.FLOOR}_warm", f"{step.FLOOR}_cold"} == set(report.figures)
    for name, figure in report.figures.items():
        assert figure.ratio is not None and figure.ratio > 0.0, name
    assert report.figures["robust_warm"].met is not None  # the robust step is held to its target
    assert any(f"its {step.ROBUST_NAVIGATIONS} evaluations" in note for note in report.notes)
