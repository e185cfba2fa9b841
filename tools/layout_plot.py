"""A site drawn from above with matplotlib: keep-outs, edges (arrows one way, plain lines both ways), nodes,
stations, parking, and the trucks' footprints at their start nodes. Used by ``forkfleet layout show`` and the
report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from schemas.vehicle import VehicleProfile
from services.common.site.geometry import outline, placed
from services.common.site.layout import Site, SiteMap
from services.common.site.resources import site_starts

KEEP_OUT_COLOURS = {"rack": "#b9a27a", "wall": "#555555", "column": "#333333"}


def draw_layout(ax: Any, site_map: SiteMap, labels: bool = True) -> None:
    """Keep-outs, edges, nodes and stations of one vehicle type's map on ``ax`` (equal axes, +y up)."""
    for area in site_map.keep_outs:
        ax.fill(
            [p[0] for p in area.polygon],
            [p[1] for p in area.polygon],
            color=KEEP_OUT_COLOURS.get(area.kind, "#999999"),
            alpha=0.8,
            linewidth=0,
            zorder=1,
        )
    pairs = {(e.start, e.end) for e in site_map.edges.values()}
    for edge in site_map.edges.values():
        a, b = site_map.nodes[edge.start], site_map.nodes[edge.end]
        both = (edge.end, edge.start) in pairs
        colour = "#c0392b" if edge.reverse else ("#2c3e50" if not both else "#16a085")
        if both and edge.start > edge.end:
            continue  # one line for the pair
        if both:
            ax.plot([a.x, b.x], [a.y, b.y], color=colour, linewidth=1.6, zorder=2, solid_capstyle="round")
        elif not edge.reverse:
            ax.annotate(
                "",
                xy=(b.x, b.y),
                xytext=(a.x, a.y),
                zorder=2,
                arrowprops={
                    "arrowstyle": "-|>",
                    "color": colour,
                    "linewidth": 1.0,
                    "shrinkA": 2,
                    "shrinkB": 2,
                    "mutation_scale": 8,
                },
            )
    xs = [n.x for n in site_map.nodes.values()]
    ys = [n.y for n in site_map.nodes.values()]
    ax.scatter(xs, ys, s=6, color="#2c3e50", zorder=3)
    for station, nodes in site_map.stations.items():
        for node in nodes:
            n = site_map.nodes[node]
            ax.scatter([n.x], [n.y], marker="s", s=28, color="#e67e22", zorder=4)
            if labels:
                ax.annotate(station, (n.x, n.y), fontsize=5, xytext=(2, -7), textcoords="offset points", zorder=5)
    for node in site_map.parking:
        if node in site_map.nodes:
            n = site_map.nodes[node]
            ax.scatter([n.x], [n.y], marker="P", s=30, color="#2980b9", zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_truck(ax: Any, profile: VehicleProfile, x: float, y: float, theta: float, colour: str, label: str) -> None:
    corners = placed(outline(profile), x, y, theta)
    ax.fill(corners[:, 0], corners[:, 1], color=colour, alpha=0.55, zorder=6)
    ax.annotate(label, (x, y), fontsize=6, ha="center", va="center", zorder=7)


def draw_site(site: Site, profiles: dict[str, VehicleProfile], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vehicle_type, profile = next(iter(profiles.items()))
    site_map = site.map_for(vehicle_type)
    fig, ax = plt.subplots(figsize=(14, 9))
    draw_layout(ax, site_map)
    try:
        starts = site_starts(site, profiles)
    except ValueError:
        starts = {}
    for truck, node in starts.items():
        n = site_map.nodes.get(node)
        if n is not None:
            heading = n.theta if n.theta is not None else (site_map.headings(node) or [0.0])[0]
            draw_truck(ax, profile, n.x, n.y, heading, "#8e44ad", truck.replace("forklift-", "F"))
    ax.set_title(
        f"{site.layout.layoutName or site.layout.layoutId} — {vehicle_type}: {len(site_map.nodes)} nodes, "
        f"{len(site_map.edges)} edges, {len(site_map.stations)} stations"
    )
    ax.grid(True, linewidth=0.3, alpha=0.4)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=140)
    plt.close(fig)
