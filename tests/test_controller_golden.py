"""Every controller's closed-loop results match the stored fingerprint to 1e-9 (see ``tests/golden/controller.py``)."""

from __future__ import annotations

import json
import math
import platform
from typing import Any

import pytest

from tests.golden.controller import GOLDEN, pinned_fingerprint


def _differences(expected: Any, actual: Any, path: str = "") -> list[str]:
    if isinstance(expected, dict):
        missing = sorted(set(expected) ^ set(actual))
        found = [f"{path}/{key}: only in one of them" for key in missing]
        for key in sorted(set(expected) & set(actual)):
            found += _differences(expected[key], actual[key], f"{path}/{key}")
        return found
    if isinstance(expected, list):
        if len(expected) != len(actual):
            return [f"{path}: {len(expected)} values stored, {len(actual)} now"]
        return [
            d for i, (e, a) in enumerate(zip(expected, actual, strict=True)) for d in _differences(e, a, f"{path}[{i}]")
        ]
    if expected is None or actual is None:
        return [] if expected is actual else [f"{path}: {expected!r} stored, {actual!r} now"]
    if math.isclose(float(expected), float(actual), rel_tol=1e-9, abs_tol=1e-9):
        return []
    return [f"{path}: {expected!r} stored, {actual!r} now"]


@pytest.mark.slow
@pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64"),
    reason="the fingerprint holds x86-64 AVX2 rounding of numpy's sin/cos; other instruction sets round otherwise",
)
def test_every_controller_matches_its_stored_fingerprint() -> None:
    stored = json.loads(GOLDEN.read_text())
    differences = _differences(stored, pinned_fingerprint())
    assert not differences, f"{len(differences)} values differ, first: {differences[:10]}"
