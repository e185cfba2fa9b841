"""The pieces between the bus and traffic control: the dispatcher's site desk (places, refusals with their
reasons, the messages it publishes), the PLC's protective-field input, and the simulator's floor watch."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from schemas import PlaceGoal
from schemas.fleet import MissionStep
from services.dispatcher.main import load_desk
from services.plc.registers import DEFAULT_MAP
from sim.plc.model import PlcModel

SITE = Path(__file__).resolve().parents[1] / "deploy" / "sites" / "warehouse.site.json"


def test_a_pose_goal_far_from_every_node_is_refused_naming_the_nearest() -> None:
    desk = load_desk(SITE)
    with pytest.raises(KeyError, match=r"more than 0.5 m from every node .* the nearest are D2 \(2.0 m\)"):
        desk.node_near(30.0, 15.0)
    node = desk.map.nodes["M05"]
    assert desk.node_near(node.x + 0.3, node.y) == "M05"


def test_an_order_node_is_checked_by_id_and_position() -> None:
    desk = load_desk(SITE)
    n = desk.map.nodes["B3"]
    assert desk.node_at("B3", n.x, n.y) == "B3"
    with pytest.raises(KeyError, match="not on layout"):
        desk.node_at("Z9", n.x, n.y)
    with pytest.raises(KeyError, match=r"node 'B3' is at \(12.8, 16.9\)"):
        desk.node_at("B3", n.x + 2.0, n.y)


def test_a_place_goal_names_a_node_or_a_station_of_the_layout() -> None:
    desk = load_desk(SITE)
    assert desk.node_of(PlaceGoal(stamp=1, goal_id="g", vehicle="any", station="S-B3")) == "B3D"
    with pytest.raises(KeyError, match="station 'S-Z9' is not on layout 'warehouse'"):
        desk.node_of(PlaceGoal(stamp=1, goal_id="g", vehicle="any", station="S-Z9"))
    with pytest.raises(ValueError, match="'any' truck can be sent to a station only"):
        PlaceGoal(stamp=1, goal_id="g", vehicle="any", node="M05")
    with pytest.raises(ValueError, match="node or a station, not both"):
        MissionStep(node="M05", station="S-B3")


def test_the_free_truck_with_the_least_route_time_is_chosen_and_the_destination_reserved() -> None:
    desk = load_desk(SITE)
    for truck, node in (("forklift-1", "P1"), ("forklift-2", "P9")):
        n = desk.map.nodes[node]
        desk.observe(truck, (n.x, n.y, n.theta or 0.0), 0.0)
    assert desk.choose("B3D", ["forklift-1", "forklift-2"]) == "forklift-1"  # P1 is nearer aisle B
    assert desk.request("forklift-1", "B3D", None, "g1", 0.0).accepted
    refused = desk.request("forklift-2", "B3D", None, "g2", 0.0)
    assert not refused.accepted and refused.reason == "B3D is reserved by forklift-1"
    grant = desk.grant("forklift-1", 5)
    assert grant is not None and grant.goal_id == "g1" and grant.steps[-1].node == "B3D"
    view = desk.view(5)
    assert [t.vehicle for t in view.trucks] == ["forklift-1", "forklift-2"]
    assert view.trucks[0].route[-1] == "B3D" and view.trucks[1].state == "idle"
    desk.ended("forklift-1", "other-goal")  # another goal's end leaves the plan
    assert desk.grant("forklift-1", 6) is not None
    desk.ended("forklift-1", "g1")
    assert desk.grant("forklift-1", 7) is None
    layout = desk.layout_message(8)
    assert len(layout.nodes) == len(desk.map.nodes) and layout.keep_out
    assert all(p.theta is None or -math.pi < p.theta <= math.pi for p in layout.nodes)
    assert abs(math.remainder(desk.arrival_heading("B3D", None) - math.pi, math.tau)) < 1e-5


def test_the_plc_holds_the_drive_at_zero_while_its_protective_field_is_violated() -> None:
    clock = [0.0]
    plc = PlcModel(clock=lambda: clock[0])
    rmap = DEFAULT_MAP
    control = rmap.pack_bits("control", {"enable": True, "fault_reset": False, "estop": False})

    def cycle(seconds: float, heartbeat: list[int]) -> None:
        for _ in range(round(seconds / 0.01)):
            clock[0] += 0.01
            heartbeat[0] = (heartbeat[0] + 1) % 65536
            values = {"control": control, "speed_setpoint": 0.8, "steer_setpoint": 0.0, "heartbeat": heartbeat[0]}
            plc.write_holding(0, rmap.encode("holding", values)[0])
            plc.step()

    beat = [0]
    cycle(3.0, beat)
    assert plc.applied[0] == pytest.approx(0.8, abs=0.01)
    plc.set_field(True)
    cycle(3.0, beat)
    assert plc.applied[0] == pytest.approx(0.0, abs=1e-6)
    status = rmap.unpack_bits("status", plc.input_block()[0])
    assert status["field_violated"] and status["enabled"]  # a stop, not a trip: no reset needed
    plc.set_field(False)
    cycle(3.0, beat)
    assert plc.applied[0] == pytest.approx(0.8, abs=0.01)


def test_the_floor_watch_bumps_trucks_that_touch_and_sets_the_field_of_one_driving_at_another() -> None:
    from schemas.vehicle import PAPER_TRUCK
    from services.common.site.geometry import outline
    from services.common.zenoh_config import free_port_block
    from sim.fleet import FleetScenario, SimFleet
    from sim.floor_watch import BUMPER_HOLD, FloorWatch
    from sim.motors import MotorState

    fleet = SimFleet(FleetScenario.default(["a", "b", "c"], base_port=free_port_block(6)))
    try:
        a, b, c = fleet.vehicles
        a.place(0.0, 0.0, 0.0)
        b.place(0.5, 0.3, 0.0)  # overlapping a
        c.place(10.0, 0.0, 0.0)
        watch = FloorWatch(fleet.vehicles)
        events = watch.step(100.0)
        assert {(e.vehicle, e.kind, e.other) for e in events} == {("a", "truck", "b"), ("b", "truck", "a")}
        assert a.plc.field_violated and b.plc.field_violated and not c.plc.field_violated  # held as by a bumper
        assert watch.step(101.0) == []  # one contact is one event, not one per look
        assert a.plc.field_violated and b.plc.field_violated  # (nothing moved: the last look's bodies, still held)
        b.place(-20.0, 0.0, 0.0)
        watch.step(100.0 + BUMPER_HOLD + 0.1)
        assert not a.plc.field_violated  # released once the hold is over and nothing is in the way
        # c drives at a standing truck 0.3 m ahead of its fork tips: its field sees it, it does not touch.
        corners = outline(PAPER_TRUCK)
        a.place(10.0 + float(corners[:, 0].max()) - float(corners[:, 0].min()) + 0.3, 0.0, 0.0)
        c.plc.motor = MotorState(v=0.8)
        events = watch.step(200.0)
        assert [(e.vehicle, e.kind, e.other) for e in events] == [("c", "field", "a")]
        assert c.plc.field_violated and watch.counts["field_stops"] == 1
    finally:
        fleet.loop.stop()


def test_a_vda5050_state_says_why_traffic_control_holds_the_truck() -> None:
    from services.vda5050.report import TruckView, information

    view = TruckView(battery=80.0)
    assert information(view) == []
    view.traffic = "waiting at M03 for forklift-2 (e-stopped)"
    (info,) = information(view)
    assert info.infoType == "trafficWait" and info.infoDescription == "waiting at M03 for forklift-2 (e-stopped)"
