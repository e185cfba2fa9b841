"""The benchmark result format of ``docs/design.md`` §8: figures beside a baseline measured in the same run."""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

KEY_PACKAGES = ("eclipse-zenoh", "numpy", "pydantic", "mcap", "rerun-sdk", "pyserial", "pymodbus")


def machine() -> dict[str, Any]:
    versions: dict[str, str | None] = {}
    for name in KEY_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
    }


@dataclass
class Figure:
    """One figure. ``value`` is None when it could not be measured; ``why`` then says why."""

    value: float | None
    unit: str
    baseline: str | None = None
    baseline_value: float | None = None
    target: str | None = None
    met: bool | None = None
    why: str | None = None

    @property
    def ratio(self) -> float | None:
        if self.value is None or not self.baseline_value:
            return None
        return self.value / self.baseline_value

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "value": self.value,
            "unit": self.unit,
            "baseline": self.baseline,
            "baseline_value": self.baseline_value,
            "ratio": self.ratio,
            "target": self.target,
            "met": self.met,
        }
        if self.why:
            out["why"] = self.why
        return out


@dataclass
class BenchReport:
    name: str
    figures: dict[str, Figure] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "machine": machine(),
            "figures": {k: f.to_dict() for k, f in self.figures.items()},
            "notes": self.notes,
        }

    def write(self, folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.name}.json"
        path.write_text(json.dumps(self.to_dict(), indent=2))
        return path

    def table(self) -> str:
        rows = [("figure", "value", "unit", "baseline", "ratio", "target", "met")]
        for key, f in self.figures.items():
            rows.append(
                (
                    key,
                    f"{f.value:.4g}" if f.value is not None else f"n/a ({f.why})",
                    f.unit,
                    f"{f.baseline} = {f.baseline_value:.4g}" if f.baseline and f.baseline_value is not None else "",
                    f"{f.ratio:.3g}×" if f.ratio is not None else "",
                    f.target or "",
                    "" if f.met is None else ("yes" if f.met else "NO"),
                )
            )
        widths = [max(len(str(row[i])) for row in rows) for i in range(len(rows[0]))]
        lines = [f"== bench {self.name}"]
        for row in rows:
            lines.append("  ".join(str(cell).ljust(width) for cell, width in zip(row, widths, strict=True)))
        lines += [f"   note: {note}" for note in self.notes]
        return "\n".join(lines)
