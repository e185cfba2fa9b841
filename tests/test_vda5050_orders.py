"""The VDA 5050 order book and reports as pure logic: the standard's order rules, its errors with their
references, the goals an order becomes, and what the gateway publishes checked against the standard's schemas."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from pydantic import ValidationError

from schemas.vda5050 import InstantActions, Order, iso_now
from schemas.vehicle import PAPER_TRUCK
from services.vda5050.orders import DEFAULT_TOLERANCE_HEADING, DEFAULT_TOLERANCE_POSITION, OrderBook, Site
from services.vda5050.report import TruckView, build_factsheet, build_state, build_visualization
from tests.vda5050_harness import header, needs_schemas, node, order, schema_errors

SITE = Site("site", (-20.0, 20.0, -20.0, 20.0))
AT_ORIGIN = (0.0, 0.0, 0.0)


def parse(data: dict[str, Any]) -> Order:
    return Order.model_validate({**header(), **data})


def three(order_id: str = "o1", **first: Any) -> Order:
    return parse(order(order_id, [node("a", 0, 0, 0, **first), node("b", 2, 3, 0, 0.0, allowedDeviationXY=0.1),
                                  node("c", 4, 3, 2, math.pi / 2)]))  # fmt: skip


def refs(error: Any) -> dict[str, str]:
    return {r.referenceKey: r.referenceValue for r in error.errorReferences}


def test_an_order_becomes_goals_one_edge_at_a_time() -> None:
    book = OrderBook()
    assert book.receive(three(), SITE, AT_ORIGIN, "NONE") == ("accepted", [])
    assert (book.last_node_id, book.last_node_sequence_id) == ("a", 0)  # the first node is where the truck is
    assert [n.nodeId for n in book.nodes] == ["b", "c"] and [e.edgeId for e in book.edges] == ["a-b", "b-c"]
    target = book.next_target(AT_ORIGIN)
    assert target is not None and (target.node_id, target.x, target.y, target.theta) == ("b", 3, 0, 0.0)
    assert target.tolerance_position == pytest.approx(0.05)  # half the node's 0.1 m: well inside it
    assert target.tolerance_heading == DEFAULT_TOLERANCE_HEADING
    book.reached("b", 2)
    assert [n.nodeId for n in book.nodes] == ["c"] and [e.edgeId for e in book.edges] == ["b-c"]
    target = book.next_target((3.0, 0.0, 0.0))
    assert target is not None and target.node_id == "c" and target.tolerance_position == DEFAULT_TOLERANCE_POSITION
    book.reached("c", 4)
    assert not book.active and book.next_target(None) is None and book.last_node_id == "c"


def test_an_intermediate_node_with_room_is_passed_through() -> None:
    book = OrderBook()
    nodes = [node("a", 0, 0, 0), node("b", 2, 3, 0, allowedDeviationXY=0.5, allowedDeviationTheta=0.4),
             node("c", 4, 6, 0, 0.0, allowedDeviationXY=0.5), node("d", 6, 9, 0, 0.0, released=False)]  # fmt: skip
    assert book.receive(parse(order("o1", nodes)), SITE, AT_ORIGIN, "NONE")[0] == "accepted"
    target = book.next_target(AT_ORIGIN)
    assert target is not None and (target.pass_radius, target.pass_heading) == (0.25, 0.2)
    book.reached("b", 2)
    last = book.next_target((3.0, 0.0, 0.0))  # the base ends at c: the truck stops there (the horizon waits)
    assert last is not None and last.node_id == "c" and last.pass_radius is None
    tight = [node("a", 0, 0, 0), node("b", 2, 3, 0, allowedDeviationXY=0.1), node("c", 4, 6, 0, 0.0)]
    book = OrderBook()
    book.receive(parse(order("o2", tight)), SITE, AT_ORIGIN, "NONE")
    target = book.next_target(AT_ORIGIN)
    assert target is not None and target.pass_radius is None  # 0.1 m: a stop


def test_a_node_without_theta_is_approached_along_its_edge() -> None:
    book = OrderBook()
    data = order("o1", [node("a", 0, 1, 1), node("b", 2, 1, 4)])
    assert book.receive(parse(data), SITE, (1.0, 1.0, 0.0), "NONE")[0] == "accepted"
    target = book.next_target((1.0, 1.0, 0.0))
    assert target is not None and target.theta == pytest.approx(math.pi / 2)


def test_both_spellings_of_the_deviation_and_unknown_properties_are_accepted() -> None:
    for spelling in ("allowedDeviationXY", "allowedDeviationXy"):
        data = order("o1", [node("a", 0, 0, 0), node("b", 2, 1, 0, 0.0, **{spelling: 0.04})], vendorNote="kept")
        parsed = parse(data)
        assert parsed.nodes[1].nodePosition is not None and parsed.nodes[1].nodePosition.allowedDeviationXY == 0.04
        assert parsed.model_extra == {"vendorNote": "kept"}
    for name in ("actions", "instantActions"):
        message = InstantActions.model_validate({**header(), name: [{"actionId": "x", "actionType": "stateRequest",
                                                                     "blockingType": "NONE"}]})  # fmt: skip
        assert [a.actionType for a in message.actions] == ["stateRequest"]


@pytest.mark.parametrize(
    ("change", "kind", "text"),
    [
        (lambda d: d["edges"].pop(), "validationError", "need 2 edges"),
        (lambda d: d["nodes"][1].update(sequenceId=3), "validationError", "expected 2"),
        (lambda d: d["edges"][0].update(endNodeId="c"), "validationError", "must join"),
        (lambda d: d["nodes"][1].update(released=False), "validationError", "released"),
        (lambda d: d["nodes"][1].pop("nodePosition"), "validationError", "no nodePosition"),
        (lambda d: d["nodes"][2]["nodePosition"].update(mapId="hall-2"), "noRouteError", "map 'hall-2'"),
        (lambda d: d["nodes"][2]["nodePosition"].update(x=250.0), "noRouteError", "outside the workspace"),
        (lambda d: d["nodes"][1]["nodePosition"].update(allowedDeviationXY=0.004), "orderError", "≥ 0.01 m"),
        (
            lambda d: d["nodes"][1]["actions"].append({"actionId": "p1", "actionType": "pick", "blockingType": "HARD"}),
            "orderError",
            "'pick' cannot be done",
        ),
    ],
)
def test_a_bad_order_is_refused_with_the_standards_error_and_its_references(change: Any, kind: str, text: str) -> None:
    data = order("o7", [node("a", 0, 0, 0), node("b", 2, 3, 0, 0.0), node("c", 4, 3, 2, 1.0)], update=3)
    change(data)
    book = OrderBook()
    outcome, errors = book.receive(parse(data), SITE, AT_ORIGIN, "NONE")
    assert outcome == "rejected" and errors, errors
    assert errors[0].errorType == kind and text in (errors[0].errorDescription or "")
    assert {"orderId": "o7", "orderUpdateId": "3"}.items() <= refs(errors[0]).items()
    assert book.order_id == "" and not book.active  # nothing taken


def test_an_edges_max_speed_is_the_goals_speed_limit() -> None:
    data = order("o1", [node("a", 0, 0, 0), node("b", 2, 3, 0, 0.0)])
    data["edges"][0]["maxSpeed"] = 0.4
    book = OrderBook()
    assert book.receive(parse(data), SITE, AT_ORIGIN, "NONE")[0] == "accepted"
    target = book.next_target(AT_ORIGIN)
    assert target is not None and target.max_speed == 0.4
    data["edges"][0]["maxSpeed"] = 0.01
    outcome, errors = OrderBook().receive(parse(data), SITE, AT_ORIGIN, "NONE")
    assert outcome == "rejected" and errors[0].errorType == "orderError" and refs(errors[0])["edgeId"] == "a-b"


def test_the_action_refusal_names_the_action() -> None:
    data = order("o1", [node("a", 0, 0, 0), node("b", 2, 3, 0, 0.0)])
    data["edges"][0]["actions"].append({"actionId": "lift", "actionType": "liftFork", "blockingType": "SOFT"})
    _, errors = OrderBook().receive(parse(data), SITE, AT_ORIGIN, "NONE")
    assert refs(errors[0])["actionId"] == "lift" and refs(errors[0])["actionType"] == "liftFork"


def test_a_new_order_must_start_where_the_truck_is() -> None:
    book = OrderBook()
    outcome, errors = book.receive(three(), SITE, (2.0, 0.0, 0.0), "NONE")
    assert outcome == "rejected" and errors[0].errorType == "noRouteError" and refs(errors[0])["nodeId"] == "a"
    outcome, errors = book.receive(three(), SITE, None, "NONE")
    assert outcome == "rejected" and "not known" in (errors[0].errorDescription or "")
    assert book.receive(three(allowedDeviationXY=2.5), SITE, (2.0, 0.0, 0.0), "NONE")[0] == "accepted"


def test_no_order_is_taken_while_the_estop_is_engaged() -> None:
    outcome, errors = OrderBook().receive(three(), SITE, AT_ORIGIN, "REMOTE")
    assert outcome == "rejected" and errors[0].errorType == "orderError" and "REMOTE" in str(errors[0].errorDescription)


def test_updates_follow_the_order_update_rules() -> None:
    book = OrderBook()
    base = order("o1", [node("a", 0, 0, 0), node("b", 2, 3, 0, 0.0), node("c", 4, 6, 0, 0.0, released=False)])
    assert book.receive(parse(base), SITE, AT_ORIGIN, "NONE")[0] == "accepted"
    assert [(n.nodeId, n.released) for n in book.nodes] == [("b", True), ("c", False)]  # the horizon is shown
    assert book.base_end() == ("b", 2)
    book.reached("b", 2)
    assert book.next_target((3.0, 0.0, 0.0)) is None  # the horizon is not driven
    assert not book.active
    # the same update again: ignored; an older one: refused
    assert book.receive(parse(base), SITE, AT_ORIGIN, "NONE") == ("ignored", [])
    book.order_update_id = 2
    outcome, errors = book.receive(parse({**base, "orderUpdateId": 1}), SITE, AT_ORIGIN, "NONE")
    assert outcome == "rejected" and errors[0].errorType == "orderUpdateError"
    # an update that does not start at the last node reached: refused
    wrong = order("o1", [node("a", 0, 0, 0), node("c", 2, 6, 0, 0.0)], update=3)
    outcome, errors = book.receive(parse(wrong), SITE, AT_ORIGIN, "NONE")
    assert outcome == "rejected" and errors[0].errorType == "orderUpdateError" and refs(errors[0])["nodeId"] == "a"
    # stitching on at b releases c
    update = order("o1", [node("b", 2, 3, 0, 0.0), node("c", 4, 6, 0, 0.0), node("d", 6, 6, 3, 1.5)], update=3)
    assert book.receive(parse(update), SITE, (3.0, 0.0, 0.0), "NONE") == ("accepted", [])
    assert [(n.nodeId, n.released) for n in book.nodes] == [("c", True), ("d", True)]
    target = book.next_target((3.0, 0.0, 0.0))
    assert target is not None and target.node_id == "c" and book.order_update_id == 3


def test_an_update_while_driving_extends_the_base_in_place() -> None:
    book = OrderBook()
    book.receive(parse(order("o1", [node("a", 0, 0, 0), node("b", 2, 3, 0, 0.0)])), SITE, AT_ORIGIN, "NONE")
    new = order("o2", [node("b", 2, 3, 0, 0.0), node("c", 4, 6, 0, 0.0)])  # a new order stitched on: allowed
    assert book.receive(parse(new), SITE, AT_ORIGIN, "NONE") == ("accepted", [])
    assert [n.nodeId for n in book.nodes] == ["b", "c"] and [e.edgeId for e in book.edges] == ["a-b", "b-c"]
    assert book.order_id == "o2"
    elsewhere = order("o3", [node("x", 0, 9, 9), node("y", 2, 9, 12, 0.0)])
    outcome, errors = book.receive(parse(elsewhere), SITE, AT_ORIGIN, "NONE")
    assert outcome == "rejected" and errors[0].errorType == "orderUpdateError"


def test_paused_failed_and_cancelled_orders_drive_nothing() -> None:
    book = OrderBook()
    book.receive(three(), SITE, AT_ORIGIN, "NONE")
    book.paused = True
    assert book.next_target(AT_ORIGIN) is None
    book.paused, book.failed = False, "aborted"
    assert book.next_target(AT_ORIGIN) is None
    book.failed, book.cancelling = None, True
    assert book.next_target(AT_ORIGIN) is None and book.active  # the nodes stay until the truck has stopped
    outcome, errors = book.receive(three("o2"), SITE, AT_ORIGIN, "NONE")
    assert outcome == "rejected" and "being cancelled" in str(errors[0].errorDescription)
    book.cancel()
    assert not book.active and book.order_id == "o1" and book.node_states() == [] and book.failed is None


def test_a_message_that_is_not_an_order_fails_validation() -> None:
    with pytest.raises(ValidationError):
        parse({"orderId": "o1", "orderUpdateId": 0, "nodes": [], "edges": []})  # an order needs a node
    with pytest.raises(ValidationError):
        parse(order("o1", [node("a", 0, float("nan"), 0)]))


def test_timestamps_are_iso_8601_utc() -> None:
    stamp = iso_now()
    assert stamp.endswith("Z") and len(stamp) == len("2026-12-21T08:00:00.000Z") and stamp[10] == "T"


@needs_schemas
def test_what_the_gateway_publishes_validates_against_the_standards_schemas() -> None:
    book = OrderBook()
    book.receive(three(), SITE, AT_ORIGIN, "NONE")
    _, errors = OrderBook().receive(three("bad", mapId="elsewhere"), SITE, AT_ORIGIN, "NONE")
    view = TruckView(pose=(0.1, 0.0, 0.2), quality=87, pose_time=9.5, v=0.4, delta=0.2, feedback_time=9.9,
                     estop_holds=("dispatcher",), alive={"controller"})  # fmt: skip
    hdr = {**header(), "timestamp": iso_now()}
    state = json.loads(build_state(book, view, PAPER_TRUCK, "site", 10.0, hdr, errors).to_json())
    assert schema_errors("state", state) == []
    assert state["safetyState"]["eStop"] == "REMOTE" and state["driving"] is True
    assert state["agvPosition"]["localizationScore"] == 0.87 and state["agvPosition"]["positionInitialized"]
    assert state["velocity"]["omega"] == pytest.approx(-(0.4 / PAPER_TRUCK.geometry.wheelbase) * math.sin(0.2))
    kinds = [e["errorType"] for e in state["errors"]]
    assert "noRouteError" in kinds and "vehicleOffline" in kinds and "eStop" in kinds
    assert [n["nodeId"] for n in state["nodeStates"]] == ["b", "c"]
    assert state["nodeStates"][0]["nodePosition"]["allowedDeviationXy"] == 0.1  # the schema's spelling
    empty = json.loads(build_state(OrderBook(), TruckView(), PAPER_TRUCK, "site", 10.0, hdr, []).to_json())
    assert schema_errors("state", empty) == [] and "agvPosition" not in empty
    vis = json.loads(build_visualization(view, PAPER_TRUCK, "site", 10.0, hdr).to_json())
    assert schema_errors("visualization", vis) == []
    sheet = json.loads(build_factsheet(PAPER_TRUCK, hdr).to_json())
    assert schema_errors("factsheet", sheet) == []
    assert sheet["typeSpecification"]["agvKinematic"] == "THREEWHEEL"
    assert sheet["physicalParameters"]["speedMax"] == PAPER_TRUCK.drive.v_max


@needs_schemas
def test_the_schema_check_can_fail() -> None:
    state = {**header(), "orderId": "o1"}  # most of a state missing
    assert any("required" in e for e in schema_errors("state", state))
