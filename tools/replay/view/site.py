"""A site's traffic into Rerun: the layout (``fleet/_/site``: edges, nodes, stations, parking, keep-outs) drawn
once on the map, each truck's grant over time (``<truck>/grant``: the route ahead, the granted part bold), its
waits, and the floor's collisions and protective-field stops (``<truck>/collision``) and traffic control's events
(``_/traffic/event``: deadlocks found and resolved, re-routes) as events."""

from __future__ import annotations

from typing import Any

import numpy as np

from tools.replay.view.collect import Fleet, Rows

Z_LAYOUT = 0.0
Z_GRANT = 0.03
EDGE_COLOUR = (150, 150, 150)
KEEP_OUT_COLOUR = (120, 80, 40)
STATION_COLOUR = (40, 120, 220)
PARKING_COLOUR = (120, 170, 90)
ROUTE_COLOUR = (200, 200, 200)
GRANT_COLOUR = (240, 160, 20)
WAIT_COLOUR = (230, 60, 40)


def layout_entities(rows: Rows | None, root: str) -> list[tuple[str, Any]]:
    """The last ``SiteLayout`` recorded, as static entities (path, archetype)."""
    import rerun as rr

    if rows is None or not rows.rows:
        return []
    site = rows.rows[-1]
    nodes = {n["id"]: (float(n["x"]), float(n["y"])) for n in site.get("nodes", [])}
    strips = [[(*nodes[e["start"]], Z_LAYOUT), (*nodes[e["end"]], Z_LAYOUT)] for e in site.get("edges", [])
              if e["start"] in nodes and e["end"] in nodes]  # fmt: skip
    out: list[tuple[str, Any]] = [
        (f"/{root}/_/site/edges", rr.LineStrips3D(strips, colors=[EDGE_COLOUR], radii=[0.02])),
    ]
    docks = {n for ids in site.get("stations", {}).values() for n in ids}
    parking = set(site.get("parking", []))
    ids = sorted(nodes)
    colours = [STATION_COLOUR if i in docks else PARKING_COLOUR if i in parking else EDGE_COLOUR for i in ids]
    out.append((
        f"/{root}/_/site/nodes",
        rr.Points3D([(*nodes[i], Z_LAYOUT) for i in ids], labels=ids, colors=colours, radii=[0.08],
                    show_labels=False),
    ))  # fmt: skip
    areas = [[(float(x), float(y), Z_LAYOUT) for x, y in [*a["polygon"], a["polygon"][0]]]
             for a in site.get("keep_out", [])]  # fmt: skip
    if areas:
        out.append((f"/{root}/_/site/keep_out", rr.LineStrips3D(areas, colors=[KEEP_OUT_COLOUR], radii=[0.04])))
    return out


def grant_columns(rows: Rows) -> tuple[np.ndarray, list[list[list[tuple[float, float, float]]]], list[str]]:
    """Per grant: its route ahead and its granted part (two strips), and its reason."""
    strips, reasons = [], []
    for g in rows.rows:
        points = [(float(g["start_x"]), float(g["start_y"]), Z_GRANT)]
        points += [(float(s["x"]), float(s["y"]), Z_GRANT) for s in g.get("steps", [])]
        granted = int(g.get("granted", 0))
        strips.append([points, points[: granted + 1] if granted else points[:1]])
        reasons.append(str(g.get("reason", "")))
    return rows.log_time, strips, reasons


def send_site(fleet: Fleet, sender: Any) -> None:
    """The layout once, and every truck's grants, collisions and the traffic events."""
    import rerun as rr

    root = sender.root
    fleet_wide = fleet.trucks.get("_")
    for path, archetype in layout_entities(fleet_wide.get("site") if fleet_wide else None, root):
        sender.static(path, archetype)
    for vehicle in fleet.vehicles():
        truck = fleet.trucks[vehicle]
        grants = truck.get("grant")
        if grants is not None and len(grants):
            times, strips, reasons = grant_columns(grants)
            colours = [[ROUTE_COLOUR, WAIT_COLOUR if reason else GRANT_COLOUR] for reason in reasons]
            sender.columns(
                f"/{root}/{vehicle}/grant",
                times,
                None,
                rr.LineStrips3D.columns(strips=[s for pair in strips for s in pair],
                                        colors=[c for pair in colours for c in pair],
                                        radii=[r for _ in strips for r in (0.03, 0.09)]).partition([2] * len(strips)),
            )  # fmt: skip
        hits = truck.get("collision")
        if hits is not None and len(hits):
            texts = [f"{h['kind']}: {vehicle} and {h['other']} at ({h['x']:.2f}, {h['y']:.2f})" for h in hits.rows]
            levels = ["WARN" if h["kind"] == "field" else "ERROR" for h in hits.rows]
            sender.columns(f"/{root}/{vehicle}/collision", hits.log_time, None,
                           rr.TextLog.columns(text=texts, level=levels))  # fmt: skip
    events = fleet_wide.get("traffic_event") if fleet_wide else None
    if events is not None and len(events):
        texts = [f"{e['kind']}: {e['vehicle']}: {e['text']}" for e in events.rows]
        levels = ["ERROR" if e["kind"] == "deadlock_unresolved" else "WARN" for e in events.rows]
        sender.columns(f"/{root}/_/traffic/event", events.log_time, None, rr.TextLog.columns(text=texts, level=levels))
