"""The safety chain's pure logic, each rule on a fake clock: the plc's command gate, e-stop holds, the enable
sequencer, pose plausibility, the plc watch and request ages."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import ActuatorFeedback, DispatchRequest, DriveCommand, EStop, StatusBits
from services.common.estop import EStopHolds, release_digest
from services.common.limits import PAPER_TRUCK, DriveLimits
from services.common.requests import request_age_refusal
from services.controller.plausibility import PlausibilityLimits, PoseCheck
from services.controller.plc_watch import PlcWatch
from services.dispatcher.estops import HeldEStops
from services.plc.gate import CommandGate
from services.plc.sequencer import EnableSequencer

WALL = 1_800_000_000_000_000_000
"""A wall-clock time in ns (the fake clocks below move it together with the monotonic one)."""


def cmd(seq: int, stamp: int = WALL, v: float = 0.5, epoch: int = 7, vehicle: str = "forklift-1") -> DriveCommand:
    return DriveCommand(
        stamp=stamp, vehicle=vehicle, epoch=epoch, seq=seq, v=v, delta=0.1, mode="global", pose_stamp=stamp
    )


def ns(seconds: float) -> int:
    return round(seconds * 1e9)


# -- the command gate ---------------------------------------------------------------------------------------------
def test_a_command_acts_for_the_timeout_after_it_arrived_whatever_its_stamp_says() -> None:
    gate = CommandGate("forklift-1", timeout=0.25)
    assert gate.setpoints(0.0) == (0.0, 0.0, "no_command")
    assert gate.accept(cmd(1), 10.0, WALL) is None
    assert gate.setpoints(10.2) == (0.5, 0.1, "command")
    assert gate.setpoints(10.251) == (0.0, 0.1, "command_timeout")
    # A stamp an hour ahead (a wrong clock, a forger) is refused outright, not obeyed for an hour.
    assert gate.accept(cmd(2, stamp=WALL + ns(3600)), 11.0, WALL + ns(1)) == "future_stamp"
    assert gate.accept(cmd(2, stamp=WALL + ns(1.05)), 11.0, WALL + ns(1)) is None  # within the skew
    # A command delivered late acts only for what is left of its life.
    assert gate.accept(cmd(3, stamp=WALL + ns(1.8)), 12.0, WALL + ns(2)) is None
    assert gate.setpoints(12.04)[2] == "command" and gate.setpoints(12.06)[2] == "command_timeout"
    assert gate.accept(cmd(4, stamp=WALL), 13.0, WALL + ns(3)) == "stale"
    assert gate.accept(cmd(5, vehicle="forklift-2"), 13.0, WALL) == "wrong_vehicle"


def test_the_sequence_orders_commands_within_an_epoch() -> None:
    gate = CommandGate("forklift-1", timeout=0.25, max_gap=100)
    assert gate.accept(cmd(10), 0.0, WALL) is None
    assert gate.accept(cmd(10), 0.05, WALL) == "out_of_sequence"
    assert gate.accept(cmd(9), 0.05, WALL) == "out_of_sequence"
    # A jump far ahead while a command is in force: a forged seq of 2**63 - 1 must not void the next real ones.
    assert gate.accept(cmd(2**63 - 1), 0.1, WALL) == "sequence_jump"
    assert gate.accept(cmd(11), 0.1, WALL) is None
    # Once the held command has expired the sequence may start again (counted as a resync).
    assert gate.accept(cmd(2), 0.5, WALL) is None and gate.resyncs == 1


def test_a_new_epoch_is_taken_only_while_the_truck_is_held_at_zero() -> None:
    gate = CommandGate("forklift-1", timeout=0.25)
    assert gate.accept(cmd(1, v=0.8, epoch=7), 0.0, WALL) is None
    assert gate.accept(cmd(1, v=0.8, epoch=99), 0.1, WALL) == "epoch_busy"  # a stranger cannot take over
    assert gate.accept(cmd(2, v=0.0, epoch=7), 0.1, WALL) is None  # the controller stops the truck ...
    assert gate.accept(cmd(1, v=0.3, epoch=99), 0.15, WALL) is None  # ... and a new epoch is taken
    assert gate.epoch == 99 and gate.epoch_changes == 1
    # A restarted controller (new epoch, seq from 1) drives once the old epoch's command has expired.
    assert gate.accept(cmd(1, v=0.4, epoch=5), 0.2, WALL) == "epoch_busy"
    assert gate.accept(cmd(1, v=0.4, epoch=5), 0.45, WALL) is None and gate.setpoints(0.46)[0] == 0.4


def test_commands_are_clamped_to_the_trucks_limits_in_the_gate() -> None:
    gate = CommandGate("forklift-1", limits=DriveLimits(v_max=1.0, delta_max=1.48))
    command = DriveCommand(
        stamp=WALL, vehicle="forklift-1", epoch=1, seq=1, v=1.5, delta=-1.5, mode="global", pose_stamp=1
    )
    assert gate.accept(command, 0.0, WALL) is None
    assert gate.setpoints(0.01) == (1.0, -1.48, "command") and gate.clamped == 1
    assert PAPER_TRUCK.clamp(math.nan, 0.2) == (0.0, 0.2, True)


def test_clear_voids_the_held_command() -> None:
    gate = CommandGate("forklift-1")
    gate.accept(cmd(1), 0.0, WALL)
    gate.clear()
    assert gate.setpoints(0.01) == (0.0, 0.1, "command_timeout") and gate.expires is None
    assert gate.accept(cmd(1), 0.02, WALL) is None  # the same seq again: the sequence restarts after a clear
    assert gate.setpoints(0.03)[2] == "command"


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 5.0),
            st.sampled_from([7, 1234, 2**62]),
            st.integers(0, 2**63 - 1),
            st.floats(-1.5, 1.5),
            st.integers(-ns(5), ns(5)),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_no_forged_command_acts_past_the_timeout_or_locks_out_the_controller(
    forged: list[tuple[float, int, int, float, int]],
) -> None:
    """The controller (epoch 7) commands at 10 Hz for 6 s; forged commands (any epoch, seq, speed and stamp) arrive
    in between. Whatever they say, none is obeyed longer than the timeout after it arrived, and every real
    command more than a timeout after the last forged one that was accepted is obeyed."""
    timeout = 0.25
    gate = CommandGate("forklift-1", timeout=timeout)
    events = [(0.1 * k, "real", cmd(k + 1, stamp=WALL + ns(0.1 * k), v=0.5)) for k in range(60)]
    for t, epoch, seq, v, skew in forged:
        command = DriveCommand(
            stamp=max(0, WALL + ns(t) + skew), vehicle="forklift-1", epoch=epoch, seq=seq, v=v, delta=0.0,
            mode="global", pose_stamp=1,
        )  # fmt: skip
        events.append((t + 0.0001, "forged", command))
    events.sort(key=lambda e: e[0])
    last_forged = -math.inf
    for t, who, command in events:
        reason = gate.accept(command, t, WALL + ns(t))
        if who == "forged" and reason is None:
            last_forged = t
            assert gate.expires is not None and gate.expires <= t + timeout + 1e-9
        if who == "real" and t > last_forged + timeout + 1e-9:
            assert reason is None, f"the controller's command at {t:.1f} s was refused ({reason})"


# -- e-stop holds ---------------------------------------------------------------------------------------------------
def estop(source: str, engaged: bool, stamp: int = WALL, hold: str | None = None) -> EStop:
    return EStop(stamp=stamp, vehicle="forklift-1", engaged=engaged, source=source, hold=hold)


def test_each_hold_is_released_only_by_its_holder_or_an_operator() -> None:
    holds = EStopHolds()
    assert holds.apply(estop("dispatcher", True), 0.0, WALL).outcome == "engaged"
    assert holds.apply(estop("vda5050", True), 0.1, WALL).outcome == "held"
    assert holds.apply(estop("dispatcher", True), 1.0, WALL).outcome == "held"  # the 1 Hz repeat
    refused = holds.apply(estop("cli", False, hold="dispatcher"), 1.1, WALL)
    assert refused.outcome == "refused" and refused.reason == "release_not_holder"
    assert holds.apply(estop("intruder", False), 1.1, WALL).reason == "release_not_holder"
    assert holds.apply(estop("dispatcher", False), 1.2, WALL).outcome == "still_held"
    assert holds.engaged and holds.names() == ["vda5050"]
    assert holds.apply(estop("operator/alice", False, hold="vda5050"), 1.3, WALL).outcome == "released"
    assert not holds.engaged and holds.releases == 1
    assert holds.apply(estop("dispatcher", False), 1.4, WALL).outcome == "free"


def test_a_hold_engaged_with_a_digest_is_released_only_with_its_key() -> None:
    """On an open bus a release's ``source`` is a claim: a release in the holder's name without the key changes
    nothing, for the plc and the controller alike (both apply this rule); a repeat cannot swap the digest."""
    key, other = "ab" * 32, "cd" * 32
    held = EStop(
        stamp=WALL, vehicle="forklift-1", engaged=True, source="dispatcher", release_digest=release_digest(key)
    )
    receiver = EStopHolds()  # the rule the plc and the controller both apply
    assert receiver.apply(held, 0.0, WALL).outcome == "engaged"
    forged = receiver.apply(estop("dispatcher", False), 0.1, WALL)
    assert forged.outcome == "refused" and forged.reason == "release_not_holder" and receiver.engaged
    # An attacker repeating the engage with a digest of its own does not replace the holder's ...
    swap = held.model_copy(update={"release_digest": release_digest(other)})
    assert receiver.apply(swap, 0.2, WALL).outcome == "held"
    wrong = estop("dispatcher", False).model_copy(update={"release_key": other})
    assert receiver.apply(wrong, 0.3, WALL).reason == "release_not_holder" and receiver.engaged
    # ... nor does an operator's release naming the hold open it without the key.
    assert receiver.apply(estop("operator/eve", False, hold="dispatcher"), 0.4, WALL).reason == "release_not_holder"
    right = estop("dispatcher", False).model_copy(update={"release_key": key})
    assert receiver.apply(right, 0.5, WALL).outcome == "released" and not receiver.engaged


def test_the_dispatcher_engages_with_a_commitment_and_a_restart_keeps_its_keys(tmp_path: Path) -> None:
    sent: list[EStop] = []
    keys = tmp_path / "estop-keys.json"
    first = HeldEStops(lambda vehicle, message: sent.append(message), keys=keys)
    first.set(["forklift-1"], True, "operator")
    truck = EStopHolds()
    truck.apply(sent[-1], 0.0, sent[-1].stamp)
    assert sent[-1].release_digest is not None and oct(keys.stat().st_mode & 0o777) == "0o600"
    # A restarted dispatcher holds the truck again and can release it; the old key is then spent.
    second = HeldEStops(lambda vehicle, message: sent.append(message), keys=keys)
    assert second.held() == {"forklift-1"}
    second.set(["forklift-1"], False, "operator")
    assert truck.apply(sent[-1], 0.1, sent[-1].stamp).outcome == "released"
    assert json.loads(keys.read_text()) == {}
    second.set(["forklift-1"], True, "again")
    assert sent[-1].release_digest != sent[0].release_digest
    # A file that is not a key store is said and ignored, never fatal; one that cannot be written never stops a stop.
    keys.write_text("[1, 2")
    assert HeldEStops(lambda vehicle, message: None, keys=keys).held() == set()
    unwritable = HeldEStops(lambda vehicle, message: sent.append(message), keys=tmp_path / "no-such-dir" / "keys")
    unwritable.set(["forklift-2"], True, "operator")
    assert sent[-1].vehicle == "forklift-2" and sent[-1].engaged and unwritable.held() == {"forklift-2"}


def test_the_hold_set_is_bounded_and_a_stale_release_is_refused() -> None:
    holds = EStopHolds(limit=16)
    for i in range(100_000):
        holds.apply(estop(f"s{i}", True), 0.0, WALL)
    assert len(holds.holds) == 16 and holds.engaged
    assert holds.apply(estop("one-more", True), 0.0, WALL).reason == "estop_holds_full"
    old = holds.apply(estop("s0", False, stamp=WALL - ns(10)), 0.0, WALL)
    assert old.outcome == "refused" and old.reason == "stale_release" and "s0" in holds.holds
    assert holds.apply(estop("s1", False, stamp=WALL + ns(10)), 0.0, WALL).reason == "stale_release"
    # An engage acts however old it is: stopping is always safe.
    assert EStopHolds().apply(estop("x", True, stamp=WALL - ns(60)), 0.0, WALL).outcome == "engaged"


# -- the enable sequencer ---------------------------------------------------------------------------------------------
CLEAN = {"watchdog_tripped": False, "estop": False, "enabled": False}
ENABLED = {**CLEAN, "enabled": True}
TRIPPED = {**CLEAN, "watchdog_tripped": True}
DRIVE_FAULT = {**CLEAN, "drive_fault": True}


def test_enable_needs_a_command_that_arrived_after_the_start() -> None:
    seq = EnableSequencer(pulse=0.05)
    assert seq.control(None, False, False, None, 0.0) == (False, False)
    assert seq.control(CLEAN, False, False, None, 0.01) == (False, False)  # standby: no command yet
    assert seq.control(CLEAN, False, False, None, 5.0) == (False, False)
    assert seq.control(CLEAN, False, False, 5.05, 5.1) == (True, False)  # a fresh command: the edge
    assert seq.control(ENABLED, False, False, 5.15, 5.2) == (True, False)


def test_a_link_reopen_or_a_stall_needs_a_fresh_command_before_the_edge() -> None:
    seq = EnableSequencer(pulse=0.05)
    seq.control(CLEAN, False, False, None, 0.0)
    assert seq.control(CLEAN, False, False, 0.1, 0.2) == (True, False)
    seq.disarm(1.0, "link reopened")
    assert seq.control(ENABLED, False, False, 0.95, 1.01) == (False, False)  # the command is older than that
    assert seq.control(ENABLED, False, False, 0.95, 3.0) == (False, False)
    assert seq.control(CLEAN, False, False, 3.05, 3.1) == (True, False)
    assert seq.disarm_reason == "link reopened"


def test_a_fault_that_clears_by_itself_does_not_re_enable() -> None:
    """A PLC that does not latch its faults: the fault bit goes and comes; only a fresh command makes an edge."""
    seq = EnableSequencer(pulse=0.05)
    seq.control(CLEAN, False, False, None, 0.0)
    assert seq.control(CLEAN, False, False, 0.1, 0.2) == (True, False)
    assert seq.control(DRIVE_FAULT, False, False, 0.3, 0.3) == (False, False)
    assert seq.control(CLEAN, False, False, 0.3, 0.35) == (False, False)  # gone by itself: standby
    assert seq.control(CLEAN, False, False, 0.3, 1.0) == (False, False)  # the commands are older than that
    assert seq.control(CLEAN, False, False, 1.05, 1.1) == (True, False)


def test_a_watchdog_trip_is_reset_by_a_fresh_command_other_faults_only_on_request() -> None:
    seq = EnableSequencer(pulse=0.05, reset_timeout=1.0)
    seq.control(CLEAN, False, False, None, 0.0)
    seq.control(CLEAN, False, False, 0.1, 0.2)
    assert seq.control(TRIPPED, False, False, 0.1, 1.0) == (False, False)  # latched
    assert seq.control(TRIPPED, False, False, 0.1, 1.5) == (False, False)  # no command since: nothing
    assert seq.control(TRIPPED, False, False, 1.6, 1.6) == (False, True)  # the link is back: reset
    assert seq.control(CLEAN, False, False, 1.6, 1.62) == (False, True)  # held a whole pulse
    assert seq.control(CLEAN, False, False, 1.7, 1.7) == (False, False)  # standby again ...
    assert seq.control(CLEAN, False, False, 1.8, 1.8) == (True, False)  # ... until the next fresh command
    # A drive fault is not reset by commands, only by a request (an e-stop release).
    assert seq.control(DRIVE_FAULT, False, False, 1.9, 2.0) == (False, False)
    assert seq.control(DRIVE_FAULT, False, False, 2.1, 2.1) == (False, False)
    assert seq.control(DRIVE_FAULT, False, True, 2.1, 2.2) == (False, True)
    assert seq.control(DRIVE_FAULT, False, True, 2.2, 3.3) == (False, False)  # the cause persists: gave up
    assert seq.retries == 1


def test_an_estop_overrides_everything_and_its_release_needs_a_reset_and_a_fresh_command() -> None:
    seq = EnableSequencer(pulse=0.05)
    seq.control(CLEAN, False, False, None, 0.0)
    seq.control(CLEAN, False, False, 0.1, 0.2)
    assert seq.control(ENABLED, True, False, 0.3, 0.3) == (False, False)
    latched = {**CLEAN, "estop": True}
    assert seq.control(latched, False, True, 0.3, 1.0) == (False, True)
    assert seq.control(CLEAN, False, True, 1.1, 1.1) == (False, False)
    assert seq.control(CLEAN, False, True, 1.05, 1.2) == (False, False)  # older than the reset
    assert seq.control(CLEAN, False, True, 1.25, 1.3) == (True, False)


def test_an_edge_the_plc_misses_is_made_again() -> None:
    seq = EnableSequencer(pulse=0.05, confirm_timeout=0.5, echoes_enabled=True)
    seq.control(CLEAN, False, False, None, 0.0)
    assert seq.control(CLEAN, False, False, 0.06, 0.06) == (True, False)
    assert seq.control(CLEAN, False, False, 0.06, 0.4) == (True, False)  # not confirmed yet: within the timeout
    assert seq.control(CLEAN, False, False, 0.06, 0.6) == (False, False)  # missed: dropped for a pulse ...
    assert seq.control(CLEAN, False, False, 0.06, 0.63) == (False, False)
    assert seq.control(CLEAN, False, False, 0.06, 0.67) == (True, False)  # ... and raised again
    assert seq.retries == 1


# -- pose plausibility -------------------------------------------------------------------------------------------
def test_poses_the_truck_cannot_reach_are_refused() -> None:
    check = PoseCheck(PlausibilityLimits(speed=1.0, yaw_rate=0.8, workspace=(-20, 20, -20, 20)))
    assert check.check(0.0, 0.0, 0.0, WALL, 0.0, WALL) is None
    assert check.check(0.14, 0.0, 0.05, WALL + ns(0.1), 0.1, WALL + ns(0.1)) is None  # 1.4 m/s: within the margin
    assert check.check(50.0, 0.0, 0.0, WALL + ns(0.2), 0.2, WALL + ns(0.2)) == "outside_workspace"
    assert check.check(3.0, 0.0, 0.0, WALL + ns(0.2), 0.2, WALL + ns(0.2)) == "pose_jump"
    assert check.check(0.2, 0.0, 1.5, WALL + ns(0.2), 0.2, WALL + ns(0.2)) == "heading_jump"
    assert check.check(0.2, 0.0, 0.0, WALL + ns(5), 0.3, WALL + ns(0.3)) == "future_pose"
    assert check.run == 4 and not check.run_reached
    assert check.check(0.2, 0.0, 0.05, WALL + ns(0.3), 0.3, WALL + ns(0.3)) is None and check.run == 0
    # Two poses delivered together after a stall: their stamps account for the travel between them.
    assert check.check(0.4, 0.0, 0.05, WALL + ns(0.4), 0.6, WALL + ns(0.6)) is None
    assert check.check(0.55, 0.0, 0.05, WALL + ns(0.5), 0.601, WALL + ns(0.601)) is None
    assert check.check(0.7, 0.0, 0.05, WALL + ns(0.5), 0.602, WALL + ns(0.602)) == "pose_jump"


def test_a_run_of_implausible_poses_is_reported_and_the_reference_restarts() -> None:
    check = PoseCheck(PlausibilityLimits(reject_run=5))
    check.check(0.0, 0.0, 0.0, WALL, 0.0, WALL)
    for i in range(5):
        assert check.check(30.0, 0.0, 0.0, WALL, 0.1 * (i + 1), WALL) == "pose_jump"
    assert check.run_reached
    check.restart()
    assert check.check(30.0, 0.0, 0.0, WALL, 0.7, WALL) is None  # relocalised: a new reference


# -- what the controller learns from the plc ------------------------------------------------------------------------
def feedback(epoch: int | None, reason: str = "command", **bits: bool) -> ActuatorFeedback:
    return ActuatorFeedback(
        stamp=WALL, vehicle="forklift-1", v=0.0, delta=0.0, status=StatusBits(**bits),
        setpoint_reason=reason, command_epoch=epoch,  # type: ignore[arg-type]
    )  # fmt: skip


def test_the_plc_watch_aborts_when_the_plc_is_silent_or_faulted_and_notices_a_foreign_epoch() -> None:
    watch = PlcWatch(epoch=7, silent_after=2.0, fault_after=2.0)
    assert watch.verdict(100.0) is None  # never heard from: nothing to judge
    assert watch.on_feedback(feedback(7), 0.0) is None
    assert watch.verdict(1.9) is None and watch.verdict(2.1) == "plc silent for 2.1 s"
    watch.on_feedback(feedback(7, "disabled", drive_fault=True), 3.0)
    assert watch.verdict(4.0) is None
    watch.on_feedback(feedback(7, "disabled", drive_fault=True), 5.0)
    assert watch.verdict(5.1) == "plc fault for 2.1 s: drive_fault"
    assert watch.on_feedback(feedback(99), 6.0) == "the plc obeys command epoch 99, not this controller's 7"
    assert watch.on_feedback(feedback(99), 6.1) is None  # said once
    assert watch.on_feedback(feedback(99, "command_timeout"), 6.2) is None and watch.foreign_epoch is None


def test_a_request_older_than_its_senders_wait_is_refused() -> None:
    request = DispatchRequest(stamp=WALL, action="estop", vehicle="forklift-1", max_age=3.0)
    assert request_age_refusal(request, WALL + ns(2.9)) is None
    assert "3.5 s old" in (request_age_refusal(request, WALL + ns(3.5)) or "")
    assert "waited only 3 s" in (request_age_refusal(request, WALL + ns(1), waited=4.0) or "")
    assert "future" in (request_age_refusal(request, WALL - ns(2)) or "")


@pytest.mark.parametrize("bad", ["a b", "x" * 300, "ünïcode/&?", ""])
def test_health_stays_publishable_whatever_names_a_payload_brings(bad: str) -> None:
    from schemas import Health, decode
    from services.common.health import HealthTracker

    health = HealthTracker("controller", "forklift-1")
    health.reject(f"invalid:{bad}:extra_forbidden", "detail")
    health.count(bad)
    for i in range(1000):
        health.reject(f"reason-{i}")
    message = health.message()
    assert decode(Health, message.to_json()) == message
    assert len(message.rejected) <= 64 and message.rejected["other"] > 900
