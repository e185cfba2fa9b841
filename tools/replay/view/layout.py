"""The blueprint: what the replay shows, where. Built from the recording's trucks and services, so that every view
names the entities it shows (Rerun's entity filters take ``**`` only as a path's last part: no pattern here relies
on anything else).

Left, the map seen from above (+Y up, a 1 m grid): every truck's footprint and steered wheel, its path coloured by
mode, its ground truth, its goal. Right, a tab per truck with ρ, θ_e and α (with the goal's tolerances and Ω_l's
bounds), v and δ commanded against measured, the mode and the PLC's state over time, the NAV200's quality; a tab
of every service's health; a tab of each controller's settings; under them the events.
"""

from __future__ import annotations

from typing import Any

from tools.replay.view.collect import Fleet
from tools.replay.view.events import goal_pose

PLOT_HEIGHT = 40.0
"""The eye's height above the map per metre of the map's extent (a 60° field of view sees about 1.15 × it)."""


def map_bounds(fleet: Fleet) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) of every pose, truth and goal in the recording (a 10 m square if none)."""
    xs: list[float] = []
    ys: list[float] = []
    for vehicle in fleet.vehicles():
        truck = fleet.trucks[vehicle]
        for name in ("pose", "truth"):
            rows = truck.get(name)
            if rows is not None and len(rows):
                xs += [float(rows.numbers["x"].min()), float(rows.numbers["x"].max())]
                ys += [float(rows.numbers["y"].min()), float(rows.numbers["y"].max())]
        goals = truck.get("goal_status")
        for row in goals.rows if goals is not None else []:
            pose = goal_pose(row)
            if pose is not None:
                xs.append(pose[0])
                ys.append(pose[1])
    fleet_wide = fleet.trucks.get("_")
    site = fleet_wide.get("site") if fleet_wide is not None else None
    if site is not None and site.rows:  # the whole layout in view
        nodes = site.rows[-1].get("nodes", [])
        xs += [float(n["x"]) for n in nodes]
        ys += [float(n["y"]) for n in nodes]
    if not xs:
        return -5.0, 5.0, -5.0, 5.0
    return min(xs), max(xs), min(ys), max(ys)


def map_view(fleet: Fleet, root: str) -> Any:
    import rerun.blueprint as rrb

    x_min, x_max, y_min, y_max = map_bounds(fleet)
    cx, cy = (x_min + x_max) / 2, (y_min + y_max) / 2
    extent = max(x_max - x_min, (y_max - y_min) * 1.3, 4.0) + 5.0
    parts = ("pose", "path", "truth", "goal", "grant")
    contents = [f"+ /{root}/{v}/{part}/**" for v in fleet.vehicles() for part in parts]
    contents += [f"+ /{root}/_/site/**"]
    return rrb.Spatial3DView(
        origin=f"/{root}",
        name="map (x east, y north; 1 m grid)",
        contents=contents,
        line_grid=rrb.LineGrid3D(visible=True, spacing=1.0),
        eye_controls=rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital,
            position=(cx, cy - 0.001, 1.1 * extent),
            look_target=(cx, cy, 0.0),
            eye_up=(0.0, 1.0, 0.0),
        ),
    )


def truck_tab(fleet: Fleet, vehicle: str, root: str) -> Any:
    import rerun.blueprint as rrb

    base = f"/{root}/{vehicle}"

    def plot(name: str, *paths: str) -> Any:
        return rrb.TimeSeriesView(
            name=f"{vehicle}: {name}",
            origin=base,
            contents=[f"+ {base}/{p}" for p in paths],
            plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop),
        )

    return rrb.Vertical(
        plot("ρ [m]", "state/rho", "state/limits/eps_p", "state/limits/tolerance_position"),
        plot(
            "θ_e, α [rad]",
            "state/theta_e",
            "state/alpha",
            "state/limits/eps_theta/**",
            "state/limits/tolerance_heading/**",
        ),
        plot("v [m/s]: commanded, measured", "cmd/v", "feedback/v"),
        plot("δ [rad]: commanded, measured", "cmd/delta", "feedback/delta"),
        rrb.StateTimelineView(
            name=f"{vehicle}: mode and PLC", origin=base, contents=[f"+ {base}/mode", f"+ {base}/plc"]
        ),
        row_shares=[3, 3, 3, 3, 3],
        name=vehicle,
    )


def health_tab(fleet: Fleet, root: str) -> Any:
    import rerun.blueprint as rrb

    services = [(v, s) for v in sorted(fleet.trucks) for s in sorted(fleet.trucks[v].health)]

    def plot(name: str, counter: str) -> Any:
        return rrb.TimeSeriesView(
            name=name, origin=f"/{root}", contents=[f"+ /{root}/{v}/health/{s}/{counter}" for v, s in services]
        )

    sensors = rrb.TimeSeriesView(
        name="NAV200 quality [%] and reflectors used",
        origin=f"/{root}",
        contents=[f"+ /{root}/{v}/pose/sensor" for v in fleet.vehicles()],
    )
    odometer = rrb.TimeSeriesView(
        name="odometer [m]", origin=f"/{root}", contents=[f"+ /{root}/{v}/feedback/odometer" for v in fleet.vehicles()]
    )
    return rrb.Vertical(
        plot("rejected inputs (every service)", "rejected"),
        plot("messages received", "rx"),
        plot("loop overruns", "overruns"),
        sensors,
        odometer,
        name="health",
    )


def blueprint(fleet: Fleet, root: str = "fleet") -> Any:
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import TextLogColumn, TextLogColumnKind, TimelineColumn

    vehicles = fleet.vehicles()
    tabs = [truck_tab(fleet, v, root) for v in vehicles]
    if any(t.health for t in fleet.trucks.values()):
        tabs.append(health_tab(fleet, root))
    with_params = [v for v in vehicles if fleet.trucks[v].get("params") is not None]
    if with_params:
        tabs.append(
            rrb.Horizontal(
                *[rrb.TextDocumentView(name=f"{v}: settings", origin=f"/{root}/{v}/params") for v in with_params],
                name="settings",
            )
        )
    events = rrb.TextLogView(
        name="events",
        origin=f"/{root}",
        contents=[f"+ /{root}/{v}/events" for v in vehicles],
        columns=rrb.TextLogColumns(
            timeline_columns=[TimelineColumn("wall_time"), TimelineColumn("since_goal")],
            text_log_columns=[TextLogColumn(TextLogColumnKind.LogLevel), TextLogColumn(TextLogColumnKind.Body)],
        ),
    )
    right = rrb.Vertical(rrb.Tabs(*tabs) if tabs else rrb.Vertical(), events, row_shares=[3, 1])
    timeline = "since_goal" if any(t.get("goal_status") is not None for t in fleet.trucks.values()) else "wall_time"
    return rrb.Blueprint(
        rrb.Horizontal(map_view(fleet, root), right, column_shares=[1, 1]),
        rrb.TimePanel(state="collapsed", timeline=timeline),
        collapse_panels=True,
    )
