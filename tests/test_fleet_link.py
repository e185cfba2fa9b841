"""The comms-loss policy: the fleet heartbeat as the remote e-stop's dead-man (a faked clock)."""

from __future__ import annotations

import pytest

from services.controller.config import ControllerConfig
from services.controller.fleet_link import CommsLoss, CommsLossPolicy, FleetLink
from services.dispatcher.heartbeat import Heartbeat


def test_a_truck_that_never_heard_a_fleet_is_not_held() -> None:
    link = FleetLink(CommsLossPolicy(timeout=1.0), started=0.0)
    assert link.silent_for(100.0) is None
    assert link.hold(100.0) is None


def test_the_stop_policy_holds_once_the_heartbeat_is_missing_for_the_timeout_and_drives_on_when_it_is_back() -> None:
    link = FleetLink(CommsLossPolicy(timeout=1.0), started=0.0)
    assert link.on_heartbeat(10.0) is None
    assert link.hold(10.9) is None and not link.holding
    reason = link.hold(11.05)
    assert reason is not None and "fleet heartbeat lost (silent for 1.1 s)" in reason and link.holding
    assert link.hold(15.0) is not None  # still held, however long
    back = link.on_heartbeat(15.55)
    assert back is not None and "after 4.5 s held" in back and not link.holding
    assert link.hold(15.6) is None


def test_the_continue_policy_never_holds_and_says_when_the_fleet_is_back() -> None:
    link = FleetLink(CommsLossPolicy(CommsLoss.CONTINUE, timeout=0.5), started=0.0)
    link.on_heartbeat(1.0)
    assert link.silent_for(60.0) == pytest.approx(59.0)
    assert link.hold(60.0) is None
    assert link.on_heartbeat(60.0) == "fleet heartbeat back after 59.0 s"  # (the goal's last status is repeated)
    assert link.on_heartbeat(60.2) is None


def test_a_required_heartbeat_holds_the_truck_until_the_fleet_is_heard() -> None:
    link = FleetLink(CommsLossPolicy(timeout=1.0, required=True), started=5.0)
    assert link.hold(5.5) is None  # within the timeout of the start
    reason = link.hold(6.5)
    assert reason is not None and "never heard" in reason
    link.on_heartbeat(7.0)
    assert link.hold(7.1) is None


def test_the_policy_comes_from_the_controller_settings_with_clear_errors() -> None:
    config = ControllerConfig.from_dict({"comms_loss": {"policy": "continue", "timeout": 3}}, "forklift-1")
    assert config.comms_loss == CommsLossPolicy(CommsLoss.CONTINUE, 3.0)
    assert ControllerConfig(vehicle="forklift-1").comms_loss.policy is CommsLoss.STOP  # the default
    with pytest.raises(ValueError, match="unknown comms-loss policy 'drift'; known: stop, continue"):
        ControllerConfig.from_dict({"comms_loss": {"policy": "drift"}}, "forklift-1")
    with pytest.raises(ValueError, match="timeout must be in"):
        CommsLossPolicy(timeout=0.0)
    with pytest.raises(TypeError):
        ControllerConfig.from_dict({"comms_loss": {"grace": 1}}, "forklift-1")


def test_the_dispatcher_beats_once_per_period_with_a_rising_sequence() -> None:
    sent = []
    heartbeat = Heartbeat(sent.append, period=0.25)
    beats = [heartbeat.beat(k * 0.125) for k in range(9)]  # every 125 ms for 1 s
    assert beats == [True, False] * 4 + [True] and [m.seq for m in sent] == [1, 2, 3, 4, 5]
    assert {m.source for m in sent} == {"dispatcher"}
