"""Traffic control's hard cases, driven on purpose in the fast simulation (the dispatcher's traffic code, the
controller's route follower, the plant, bodies that collide): two trucks sent to one station, head-on in the
single-lane corridor, four trucks round a loop each wanting the next one's node, a truck e-stopped mid-aisle,
a truck whose Wi-Fi drops mid-route."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from schemas.site import SiteFile
from services.common.site.geometry import footprint, outline
from services.common.site.layout import Site, load_site, parse_lif
from services.dispatcher.traffic.fleet import Destination, covered
from sim import warehouse
from sim.traffic_sim import FloorConfig, FloorResult, FloorSim, Incident

REFERENCE = Path(__file__).resolve().parents[1] / "deploy" / "sites" / "warehouse.site.json"


def reference(starts: dict[str, str]) -> Site:
    site = load_site(REFERENCE)
    return Site(site.path, site.file.model_copy(update={"vehicles": len(starts), "start_nodes": starts}),
                site.lif, site.layout)  # fmt: skip


def run(
    site: Site, script: Mapping[str, tuple[str, ...]], duration: float, incidents: tuple[Incident, ...] = ()
) -> tuple[FloorSim, FloorResult]:
    config = FloorConfig(
        site, trucks=len(script), duration=duration, script=dict(script), trace=0.5, incidents=incidents
    )
    sim = FloorSim(config)
    return sim, sim.run()


def assert_apart(sim: FloorSim, result: FloorResult) -> None:
    """No contact, no protective-field stop, and the footprints never nearer than the configured clearance."""
    assert result.collisions == []
    assert result.field_stops == 0
    assert result.least_distance >= sim.config.site.traffic.clearance
    assert result.deadlocks == 0


def arrived(result: FloorResult, truck: str) -> list[str]:
    return [node for _, name, node in result.arrivals if name == truck]


def test_two_trucks_sent_to_one_station_take_it_in_turn() -> None:
    """The second waits for the first; the first, idle on the station when done, is moved off to park."""
    site = reference({"forklift-1": "P3", "forklift-2": "P6"})
    script = {"forklift-1": ("S-B3",), "forklift-2": ("S-B3",)}
    sim, result = run(site, script, 400.0)
    assert_apart(sim, result)
    first_arrivals = arrived(result, "forklift-1")
    assert first_arrivals[0] == "B3D" and first_arrivals[1] in sim.map.parking
    assert arrived(result, "forklift-2") == ["B3D"]
    assert sim.traffic.ledger.counters["evictions"] >= 1
    first = next(t for t, name, _ in result.arrivals if name == "forklift-1")
    second = next(t for t, name, _ in result.arrivals if name == "forklift-2")
    assert second > first


def test_a_station_taken_as_destination_is_refused_to_a_second_truck_with_the_reason() -> None:
    site = reference({"forklift-1": "P3", "forklift-2": "P6"})
    sim = FloorSim(FloorConfig(site, trucks=2, duration=1.0, script={"forklift-1": ("S-B3",)}))
    sim.run()
    answer = sim.traffic.request("forklift-2", _destination("B3D"), 1.0)
    assert not answer.accepted
    assert answer.reason == "B3D is reserved by forklift-1"


def test_head_on_in_the_single_lane_corridor_neither_waits_inside_it() -> None:
    site = reference({"forklift-1": "Kt", "forklift-2": "Ke"})
    script = {"forklift-1": ("Ke",), "forklift-2": ("Kt",)}
    sim, result = run(site, script, 240.0)
    assert_apart(sim, result)
    assert arrived(result, "forklift-1") == ["Ke"]
    assert arrived(result, "forklift-2") == ["Kt"]
    # Standing still inside the one-lane part (between K1 and K3, off the passing place) while the other truck
    # is in it too: what a single-lane section must never see.
    lane = Polygon([(47.0, 9.5), (48.2, 9.5), (48.2, 24.1), (47.0, 24.1)])
    stood_inside = 0
    for _, poses, speeds in result.trace:
        inside = [lane.contains(footprint(sim.bodies.corners[i], *poses[i])) for i in range(2)]
        stood_inside += any(inside[i] and abs(speeds[i]) < 1e-3 for i in range(2)) and all(
            lane.intersects(footprint(sim.bodies.corners[i], *poses[i])) for i in range(2)
        )
    assert stood_inside == 0


def loop_site() -> Site:
    """Eight nodes round a 12 m square, one way anticlockwise; no parking, nowhere else to go."""
    b = warehouse.LayoutBuilder()
    corners = [(0.0, 0.0), (12.0, 0.0), (12.0, 12.0), (0.0, 12.0)]
    ring: list[str] = []
    for k, (x, y) in enumerate(corners):
        nx, ny = corners[(k + 1) % 4]
        b.node(f"C{k}", x + 5, y + 5, theta=math.atan2(ny - y, nx - x))
        b.node(f"H{k}", (x + nx) / 2 + 5, (y + ny) / 2 + 5)
        ring += [f"C{k}", f"H{k}"]
    b.lane([*ring, ring[0]], 1.0)
    lif = parse_lif(warehouse.lif_document(b, "loop", "loop", "a loop", "test", "2026-12-22T00:00:00.00Z"), "loop")
    starts = {f"forklift-{k + 1}": f"C{k}" for k in range(4)}
    return Site(None, SiteFile(layout="loop.lif.json", vehicles=4, start_nodes=starts), lif, lif.layouts[0])


def test_four_trucks_round_a_loop_each_wanting_the_next_ones_node_all_get_there() -> None:
    script = {f"forklift-{k + 1}": (f"C{(k + 1) % 4}",) for k in range(4)}
    sim, result = run(loop_site(), script, 180.0)
    assert_apart(sim, result)
    for k in range(4):
        assert arrived(result, f"forklift-{k + 1}") == [f"C{(k + 1) % 4}"]


def test_a_truck_e_stopped_mid_aisle_is_waited_for_and_never_driven_into() -> None:
    site = reference({"forklift-1": "Bt", "forklift-2": "Ct"})
    # forklift-1 goes down aisle B and is e-stopped in it; forklift-2 wants a station further down the same aisle.
    script = {"forklift-1": ("S-B1",), "forklift-2": ("S-B2",)}
    sim, result = run(site, script, 150.0, incidents=(Incident("forklift-1", 12.0, "estop"),))
    assert_apart(sim, result)
    assert arrived(result, "forklift-1") == []
    assert arrived(result, "forklift-2") == []
    assert "forklift-1 (e-stopped)" in sim.traffic.describe("forklift-2")
    moved = np.hypot(*(result.trace[-1][1][0, :2] - result.trace[len(result.trace) // 2][1][0, :2]))
    assert moved < 0.05  # it stood


def test_a_truck_whose_wifi_drops_mid_route_stops_at_the_end_of_its_grant() -> None:
    site = reference({"forklift-1": "P1", "forklift-2": "P9"})
    script = {"forklift-1": ("S-F3",), "forklift-2": ()}
    sim, result = run(site, script, 120.0, incidents=(Incident("forklift-1", 15.0, "wifi"),))
    assert_apart(sim, result)
    assert arrived(result, "forklift-1") == []
    state = sim.traffic.trucks["forklift-1"]
    assert state.frozen == "offline"
    assert state.plan is not None and state.granted < state.plan.last  # it was not granted the whole route
    _, poses, speeds = result.trace[-1]
    assert abs(speeds[0]) < 1e-3
    body = footprint(outline(sim.config.profile), *poses[0])
    assert covered(sim.table, body, state.held())  # it stands within what it was granted, and holds it still


def _destination(node: str) -> Destination:
    return Destination(node, goal="probe")


def test_two_trucks_swapping_stations_one_moves_off_to_park_first() -> None:
    """Each stands where the other is going: neither can set off alone, and no order of their plain routes
    works (the first to go would wait in front of the other's dock). One is sent by way of a free parking place
    and waits there until its station is free."""
    site = reference({"forklift-1": "B3D", "forklift-2": "C1D"})
    sim, result = run(site, {"forklift-1": ("S-C1",), "forklift-2": ("S-B3",)}, 240.0)
    assert_apart(sim, result)
    assert arrived(result, "forklift-1") == ["C1D"] and arrived(result, "forklift-2") == ["B3D"]
    assert sim.traffic.ledger.counters["staged"] == 1


def test_a_free_truck_takes_no_task_whose_station_another_truck_stands_on() -> None:
    """Tasks to a station a truck stands on (docked, or waiting there to set off) are left for later: trucks
    each waiting for the next one's station, round a cycle, would otherwise all wait for ever."""
    site = reference({"forklift-1": "P3", "forklift-2": "B3D"})
    sim = FloorSim(FloorConfig(site, trucks=2, duration=1.0))
    sim.traffic.observe("forklift-1", *_pose(sim, "P3"), 0.0)
    sim.traffic.observe("forklift-2", *_pose(sim, "B3D"), 0.0)
    sim.queue.extend([("task-a", "S-B3"), ("task-b", "S-C1")])
    sim._tasks = 1000  # the stream's own tasks come after these two
    first = sim.trucks[0]
    sim._dispatch(first, 0, 0.0)
    assert (first.task, first.node) == ("task-b", sim.map.stations["S-C1"][0])
    assert sim.queue[0][0] == "task-a"  # still there, for when forklift-2 has left


def test_a_truck_standing_with_a_task_is_named_as_waiting_to_set_off_not_as_idle() -> None:
    site = reference({"forklift-1": "P3", "forklift-2": "B3D"})
    sim = FloorSim(FloorConfig(site, trucks=2, duration=1.0))
    for name, node in (("forklift-1", "P3"), ("forklift-2", "B3D")):
        sim.traffic.observe(name, *_pose(sim, node), 0.0)
    sim.traffic.trucks["forklift-2"].pending = _destination("P3")
    said = sim.traffic._blocked_reason(("forklift-2",))
    assert said == "waiting for forklift-2 (standing, waiting to set off for P3)"
    sim.traffic.trucks["forklift-2"].pending = None
    assert sim.traffic._blocked_reason(("forklift-2",)) == "waiting for forklift-2 (standing idle)"


def _pose(sim: FloorSim, node: str) -> tuple[float, float, float]:
    n = sim.map.nodes[node]
    return n.x, n.y, n.theta if n.theta is not None else sim.map.headings(node)[0]
