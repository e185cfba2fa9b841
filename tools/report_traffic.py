"""The traffic part of ``forkfleet report``, for a run on a site: collisions and protective-field stops (errors),
traffic control's events (deadlocks found and resolved, re-routes, trucks moved off), each truck's time spent
waiting for its grant and the reasons, and a figure of the layout with every truck's path."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path
from typing import Any

from tools.analysis import Recording


def traffic_summary(rec: Recording) -> dict[str, Any] | None:
    """``None`` for a run without a site (nothing traffic control recorded)."""
    traffic = rec.traffic
    if traffic.site is None and not traffic.grants and not traffic.collisions:
        return None
    waits: dict[str, Any] = {}
    for vehicle, grants in sorted(traffic.grants.items()):
        waited, reasons = 0.0, Counter[str]()
        for (t0, reason, granted, steps), (t1, *_) in itertools.pairwise(grants):
            if reason and granted < steps:
                waited += t1 - t0
                reasons[reason.split(":")[-1].strip()] += 1
        waits[vehicle] = {"waited": waited, "grants": len(grants), "reasons": dict(reasons.most_common(5))}
    return {
        "layout": traffic.site.layout if traffic.site else None,
        "collisions": [
            {"t": t, "vehicle": c.vehicle, "kind": c.kind, "other": c.other, "x": c.x, "y": c.y}
            for t, c in traffic.collisions
        ],
        "events": [{"t": t, "kind": e.kind, "vehicle": e.vehicle, "text": e.text} for t, e in traffic.events],
        "waits": waits,
    }


def traffic_markdown(summary: dict[str, Any]) -> str:
    contacts = [c for c in summary["collisions"] if c["kind"] != "field"]
    fields = [c for c in summary["collisions"] if c["kind"] == "field"]
    lines = ["", f"## Traffic (layout {summary['layout'] or 'unknown'})", ""]
    lines.append(f"- collisions: **{len(contacts)}**" + (" (errors)" if contacts else ""))
    lines += [f"  - ERROR {c['vehicle']} touched {c['other']} at ({c['x']:.2f}, {c['y']:.2f})" for c in contacts]
    lines.append(f"- protective-field stops: {len(fields)}")
    lines += [f"  - {c['vehicle']}'s field saw {c['other']} at ({c['x']:.2f}, {c['y']:.2f})" for c in fields]
    lines.append(f"- traffic control's events: {len(summary['events'])}")
    lines += [f"  - {'ERROR' if e['kind'] == 'deadlock_unresolved' else e['kind']}: {e['vehicle']}: {e['text']}"
              for e in summary["events"]]  # fmt: skip
    lines += ["", "| vehicle | grants | time waiting for a grant (s) | most frequent reasons |", "|---|---|---|---|"]
    for vehicle, w in summary["waits"].items():
        reasons = "; ".join(f"{r} ({n})" for r, n in w["reasons"].items()) or "—"
        lines.append(f"| {vehicle} | {w['grants']} | {w['waited']:.1f} | {reasons} |")
    return "\n".join(lines) + "\n"


def plot_traffic(rec: Recording, path: Path) -> None:
    """The layout (edges, keep-outs) and every truck's path from the ground truth (or its poses)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 7.5))
    site = rec.traffic.site
    if site is not None:
        nodes = {n.id: (n.x, n.y) for n in site.nodes}
        for area in site.keep_out:
            xs, ys = zip(*[*area.polygon, area.polygon[0]], strict=True)
            ax.fill(xs, ys, color="#d8c3a5", alpha=0.7, zorder=1)
        for e in site.edges:
            (x0, y0), (x1, y1) = nodes[e.start], nodes[e.end]
            ax.plot([x0, x1], [y0, y1], color="#999999", linewidth=0.6, zorder=2)
    for vehicle in sorted(rec.series):
        series = rec.vehicle(vehicle, "truth") or rec.vehicle(vehicle, "pose")
        if series is not None and len(series.t):
            ax.plot(series.values["x"], series.values["y"], linewidth=1.4, label=vehicle, zorder=3)
    for _, c in rec.traffic.collisions:
        ax.plot(c.x, c.y, "x" if c.kind == "field" else "X", color="red", markersize=10, zorder=4)
    ax.set_aspect("equal")
    ax.grid(True, linewidth=0.3, alpha=0.4)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{site.layout if site else 'free space'}: the trucks' paths (collisions and field stops: red)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
