"""Messages: JSON round trips, the validation rules of docs/design.md §2, and the key table."""

from __future__ import annotations

import json
import math

import pytest
from pydantic import ValidationError

from schemas import (
    ALL_MODELS,
    KEY_TABLE,
    ActuatorFeedback,
    Collision,
    ControllerParams,
    ControllerState,
    DispatchReply,
    DispatchRequest,
    DriveCommand,
    EStop,
    FleetHeartbeat,
    FleetStatus,
    Goal,
    GoalCancel,
    GoalReply,
    GoalStatus,
    Grant,
    GrantStep,
    Health,
    LayoutArea,
    LayoutEdge,
    LayoutPoint,
    Message,
    MessageRejected,
    Mission,
    MissionStep,
    PlaceGoal,
    Pose2D,
    SiteLayout,
    StatusBits,
    TrafficEvent,
    TrafficView,
    TruckTraffic,
    VehicleStatus,
    decode,
    match_key,
    model_for_key,
)

EXAMPLES: dict[type[Message], dict[str, object]] = {
    Pose2D: dict(
        stamp=1_700_000_000_000_000_000,
        x=-5.47,
        y=2.19,
        theta=-1.414,
        quality=85,
        reflectors=4,
        source="nav200",
    ),
    DriveCommand: dict(stamp=2, vehicle="forklift-1", epoch=3, seq=7, v=0.5, delta=-0.3, mode="global", pose_stamp=1),
    ControllerState: dict(
        stamp=3,
        vehicle="forklift-1",
        rho=1.0,
        phi=0.1,
        alpha=-0.2,
        theta_e=0.3,
        V_g=1.2,
        V_l=0.6,
        v=0.4,
        delta=0.1,
        mode="local",
        goal_id="g-1",
        reason="entered local set",
    ),
    Goal: dict(
        stamp=4,
        goal_id="g-1",
        vehicle="any",
        x=1.0,
        y=2.0,
        theta=math.pi,
        tolerance_position=0.02,
        tolerance_heading=0.01,
        queue="enqueue",
        controller="hybrid",
        timeout=120.0,
    ),
    GoalReply: dict(stamp=5, goal_id="g-1", accepted=False, reason="goal outside the workspace"),
    GoalStatus: dict(
        stamp=6,
        vehicle="forklift-2",
        goal_id="g-1",
        state="succeeded",
        error_position=0.01,
        error_heading=-0.004,
        accepted_at=1,
        started_at=2,
        ended_at=6,
    ),
    StatusBits: dict(ready=True, enabled=True, estop=False),
    ActuatorFeedback: dict(
        stamp=7,
        vehicle="forklift-1",
        v=0.3,
        delta=0.2,
        v_setpoint=0.31,
        delta_setpoint=0.21,
        status={"ready": True, "enabled": True},
        faults=["drive_fault"],
        heartbeat_echo=65535,
        odometer=1234.5,
    ),
    EStop: dict(stamp=8, vehicle="forklift-1", engaged=True, source="cli", reason="operator"),
    FleetHeartbeat: dict(stamp=9, source="dispatcher", seq=3),
    Health: dict(
        stamp=9,
        service="localisation",
        vehicle="_",
        rx=10,
        tx=9,
        rejected={"malformed_json": 1},
        overruns=0,
        counters={"polls": 10},
        uptime=3.5,
    ),
    GoalCancel: dict(stamp=10, goal_id="g-1", reason="operator"),
    MissionStep: dict(x=1.0, y=2.0, theta=0.5, dwell=3.0),
    Mission: dict(stamp=11, mission_id="m-1", vehicle="any", steps=[{"x": 1.0, "y": 2.0, "theta": 0.5}]),
    DispatchRequest: dict(stamp=12, action="estop", vehicle="any", source="cli", reason="drill"),
    DispatchReply: dict(
        stamp=13, accepted=True, reason="ok", vehicle="forklift-1", goal_id="g-1", vehicles=["forklift-1"]
    ),
    VehicleStatus: dict(vehicle="forklift-1", services=["plc"], pose=[1.0, 2.0, 0.1], mode="local", idle=False),
    FleetStatus: dict(stamp=14, vehicles=[{"vehicle": "forklift-1"}]),
    ControllerParams: dict(
        stamp=15,
        vehicle="forklift-1",
        controller="hybrid",
        settings={"gains.k_v": 0.5, "gains.steering_form": "derived", "options.settle": False},
    ),
    GrantStep: dict(edge="A1-A2", node="A2", x=5.1, y=12.0, heading=1.5708, reverse=False, max_speed=1.0, turn=0.0),
    Grant: dict(
        stamp=16,
        vehicle="forklift-1",
        goal_id="g-1",
        revision="g-1.3",
        start="A1",
        start_x=5.1,
        start_y=9.2,
        steps=[dict(edge="A1-A2", node="A2", x=5.1, y=12.0, heading=1.5708, reverse=False, max_speed=1.0, turn=0.0)],
        final_turn=0.0,
        granted=1,
        reason="",
    ),
    PlaceGoal: dict(stamp=17, goal_id="g-2", vehicle="any", station="S-A1", heading=None),
    TruckTraffic: dict(
        vehicle="forklift-1",
        route=["A1", "A2"],
        granted_to="A2",
        holds=["A1", "edge A1-A2"],
        state="granted to A2 of A2",
        waiting_for=[],
    ),
    TrafficView: dict(stamp=18, layout="warehouse", trucks=[dict(vehicle="forklift-1")], counters={"evictions": 1}),
    TrafficEvent: dict(stamp=19, kind="deadlock", vehicle="forklift-2", text="deadlock of forklift-1, forklift-2"),
    LayoutPoint: dict(id="A1", x=5.1, y=9.2, theta=None),
    LayoutEdge: dict(id="A1-A2", start="A1", end="A2", reverse=False),
    LayoutArea: dict(id="R0", kind="rack", polygon=[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]),
    SiteLayout: dict(
        stamp=20,
        layout="warehouse",
        vehicle_type="paper-truck",
        nodes=[dict(id="A1", x=5.1, y=9.2)],
        edges=[dict(id="A1-A2", start="A1", end="A2")],
        stations={"S-A1": ["A1D"]},
        parking=["P1"],
        keep_out=[dict(id="R0", polygon=[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)])],
    ),
    Collision: dict(stamp=21, vehicle="forklift-1", kind="truck", other="forklift-2", x=1.0, y=2.0),
}


def test_every_model_has_an_example() -> None:
    assert set(EXAMPLES) == set(ALL_MODELS)


@pytest.mark.parametrize("model", ALL_MODELS, ids=lambda m: m.__name__)
def test_round_trip_through_json(model: type[Message]) -> None:
    message = model(**EXAMPLES[model])
    payload = message.to_json()
    data = json.loads(payload)
    assert data["schema"] == model.SCHEMA
    assert data["version"] == model.VERSION
    assert decode(model, payload) == message


@pytest.mark.parametrize("model", ALL_MODELS, ids=lambda m: m.__name__)
def test_json_schema_pins_name_and_version(model: type[Message]) -> None:
    schema = model.model_json_schema()
    assert schema["properties"]["schema"]["const"] == model.SCHEMA
    assert schema["properties"]["version"]["const"] == model.VERSION
    assert schema["additionalProperties"] is False


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_floats_are_rejected(bad: float) -> None:
    with pytest.raises(ValidationError, match="finite"):
        Pose2D(**{**EXAMPLES[Pose2D], "x": bad})
    payload = json.dumps({**EXAMPLES[DriveCommand], "v": "NaN"})
    with pytest.raises(MessageRejected) as info:
        decode(DriveCommand, payload.encode())
    assert info.value.reason.startswith("invalid:v")


def test_nan_literal_in_json_is_rejected() -> None:
    text = Pose2D(**EXAMPLES[Pose2D]).to_json().replace(b"-5.47", b"NaN")
    with pytest.raises(MessageRejected):
        decode(Pose2D, text)


def test_wrong_types_are_rejected_with_field_name() -> None:
    with pytest.raises(MessageRejected) as info:
        decode(Pose2D, json.dumps({**EXAMPLES[Pose2D], "quality": "high"}).encode())
    assert "quality" in info.value.reason
    with pytest.raises(ValidationError):
        Pose2D(**{**EXAMPLES[Pose2D], "stamp": 1.5})  # stamps are integer nanoseconds


def test_unknown_fields_are_rejected() -> None:
    with pytest.raises(MessageRejected) as info:
        decode(Goal, json.dumps({**EXAMPLES[Goal], "speed": 3}).encode())
    assert "extra_forbidden" in info.value.reason


@pytest.mark.parametrize("angle", [math.pi + 1e-9, -math.pi, 4.0, -7.0])
def test_out_of_range_angles_are_rejected(angle: float) -> None:
    with pytest.raises(ValidationError, match="theta"):
        Goal(**{**EXAMPLES[Goal], "theta": angle})
    with pytest.raises(MessageRejected, match=r"theta: angle .* rad is outside \(-pi, pi\]; wrap it before sending"):
        decode(Goal, json.dumps({**EXAMPLES[Goal], "theta": angle}).encode())


def test_pi_itself_is_a_valid_angle() -> None:
    assert Goal(**{**EXAMPLES[Goal], "theta": math.pi}).theta == math.pi


def test_oversize_identifiers_are_rejected_and_reasons_cut() -> None:
    """An identifier too long is an error; a reason too long (one quoting a bad payload, say) is cut, so building
    a reply or a status from it can never fail."""
    with pytest.raises(ValidationError):
        DriveCommand(**{**EXAMPLES[DriveCommand], "vehicle": "a" * 64})
    reply = GoalReply(**{**EXAMPLES[GoalReply], "reason": "x" * 5000})
    assert len(reply.reason) == 256 and reply.reason.endswith("…")
    assert decode(GoalReply, reply.to_json()) == reply


@pytest.mark.parametrize("value", [1e200, -1e6, 100_001.0])
def test_coordinates_beyond_any_site_are_rejected(value: float) -> None:
    with pytest.raises(MessageRejected, match="invalid:x"):
        decode(Pose2D, json.dumps({**EXAMPLES[Pose2D], "x": value}).encode())
    with pytest.raises(MessageRejected, match="invalid:y"):
        decode(Goal, json.dumps({**EXAMPLES[Goal], "y": value}).encode())


def test_a_mission_step_and_a_goal_share_their_tolerances() -> None:
    """A step valid as a mission step is valid as a goal (a mission can never crash the dispatcher mid-way)."""
    step = MissionStep.model_json_schema()["properties"]
    goal = Goal.model_json_schema()["properties"]
    for name in ("tolerance_position", "tolerance_heading", "x", "y", "theta", "node"):
        # (a step's pose has defaults: a step to a node or a station does not use it)
        assert {k: v for k, v in step[name].items() if k not in ("title", "default")} == {
            k: v for k, v in goal[name].items() if k not in ("title", "default")
        }, name


@pytest.mark.parametrize("vehicle", ["Forklift", "-x", "", "a/b", "fork lift"])
def test_bad_vehicle_ids_are_rejected(vehicle: str) -> None:
    with pytest.raises(ValidationError, match="pattern"):
        EStop(**{**EXAMPLES[EStop], "vehicle": vehicle})


def test_a_payload_of_one_type_does_not_validate_as_another() -> None:
    payload = EStop(**EXAMPLES[EStop]).to_json()
    with pytest.raises(MessageRejected):
        decode(Goal, payload)
    forged = json.dumps({**EXAMPLES[Pose2D], "schema": "forkfleet.Truth"}).encode()
    with pytest.raises(MessageRejected, match=r"expected 'forkfleet\.Pose2D'"):
        decode(Pose2D, forged)
    newer = json.dumps({**EXAMPLES[Pose2D], "version": 2}).encode()
    with pytest.raises(MessageRejected, match="version 2 is not supported"):
        decode(Pose2D, newer)


def test_malformed_json_has_its_own_reason() -> None:
    for payload in (b"{", b"\xff\xfe", b""):
        with pytest.raises(MessageRejected) as info:
            decode(Pose2D, payload)
        assert info.value.reason == "malformed_json"


def test_messages_are_immutable() -> None:
    pose = Pose2D(**EXAMPLES[Pose2D])
    with pytest.raises(ValidationError):
        pose.x = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("key", "model", "vehicle", "service"),
    [
        ("fleet/forklift-1/pose", Pose2D, "forklift-1", None),
        ("fleet/forklift-1/cmd", DriveCommand, "forklift-1", None),
        ("fleet/forklift-1/state", ControllerState, "forklift-1", None),
        ("fleet/forklift-1/goal", Goal, "forklift-1", None),
        ("fleet/forklift-1/goal/status", GoalStatus, "forklift-1", None),
        ("fleet/forklift-1/feedback", ActuatorFeedback, "forklift-1", None),
        ("fleet/forklift-1/estop", EStop, "forklift-1", None),
        ("fleet/forklift-1/truth", Pose2D, "forklift-1", None),
        ("fleet/forklift-1/health/plc", Health, "forklift-1", "plc"),
        ("fleet/_/health/recorder", Health, "_", "recorder"),
        ("fleet/forklift-1/goal/cancel", GoalCancel, "forklift-1", None),
        ("fleet/forklift-1/params", ControllerParams, "forklift-1", None),
        ("fleet/_/dispatcher/mission", Mission, "_", None),
        ("fleet/_/dispatcher/status", FleetStatus, "_", None),
        ("fleet/_/heartbeat", FleetHeartbeat, "_", None),
        ("fleet/forklift-1/goal/cancel", GoalCancel, "forklift-1", None),
        ("fleet/forklift-1/params", ControllerParams, "forklift-1", None),
        ("fleet/_/dispatcher/mission", Mission, "_", None),
        ("fleet/_/dispatcher/status", FleetStatus, "_", None),
    ],
)
def test_key_table_resolves_every_key(key: str, model: type[Message], vehicle: str, service: str | None) -> None:
    found = match_key(key)
    assert found is not None
    assert found.spec.model is model
    assert (found.vehicle, found.service) == (vehicle, service)
    assert found.spec.key(vehicle, service) == key


@pytest.mark.parametrize(
    "key",
    [
        "fleet/_/pose",
        "fleet/forklift-1/dispatcher/goal",
        "fleet/forklift-1/heartbeat",
        "fleet/Bad/pose",
        "fleet/forklift-1",
        "other/forklift-1/pose",
        "fleet/forklift-1/x",
    ],
)
def test_key_table_refuses_unknown_keys(key: str) -> None:
    assert model_for_key(key) is None


def test_liveliness_keys_carry_no_model_and_root_is_configurable() -> None:
    found = match_key("site7/forklift-3/alive/controller", root="site7")
    assert found is not None and found.spec.kind == "liveliness" and found.spec.model is None
    assert match_key("site7/forklift-3/pose", root="fleet") is None
    names = [spec.name for spec in KEY_TABLE]
    assert len(names) == len(set(names))
    with pytest.raises(ValueError, match="invalid vehicle id"):
        KEY_TABLE[0].key("Not Valid")


def test_controller_params_carry_every_setting_a_controller_publishes() -> None:
    from schemas import ControllerParams
    from services.controller.config import ControllerConfig
    from services.controller.service import controller_params

    message = controller_params(ControllerConfig(vehicle="f1", controller="robust"), 1)
    assert "robust.creep_speed" in message.settings and "gains.k_v" in message.settings
    assert ControllerParams.model_validate_json(message.to_json()) == message
