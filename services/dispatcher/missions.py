"""The dispatcher's missions: a step at a time, the dwell between steps, and what happens when the truck goes
offline (the mission handed to the nearest idle truck, or paused until it is back) and when it comes back (the
step reconciled with what the truck holds, a handed-on goal canceled on it). Mixed into ``DispatcherService``."""

from __future__ import annotations

import logging
from typing import Any

from schemas import DispatchReply, GoalCancel, GoalReply, Mission, decode, now_ns
from schemas.keys import GOAL_CANCEL
from services.dispatcher.fleet import MissionRun, VehicleInfo
from services.dispatcher.parts import DispatcherParts

log = logging.getLogger(__name__)
FORWARD_TIMEOUT = 5.0
"""s the dispatcher waits at most for a controller's answer (less when its own sender waits less): over a truck's
Wi-Fi at 64 kbit/s, a TCP segment lost twice holds an answer back 1–2 s."""
REPLY_MARGIN = 0.5
"""s of its sender's wait the dispatcher keeps for its own reply to cross back."""


def answer_wait(left: float) -> float:
    """s to wait for a truck's answer when the sender waits ``left`` s more: all of it but ``REPLY_MARGIN``, and
    ``FORWARD_TIMEOUT`` at most."""
    return min(FORWARD_TIMEOUT, left - REPLY_MARGIN)


RECONCILE_GRACE = 2.0
"""s after a truck's return before its paused mission's step is checked: its controller repeats the goal's last
status when it hears the fleet's heartbeat again, and publishes its state at the pose rate."""


def reply(accepted: bool, reason: str = "", **fields: Any) -> bytes:
    return DispatchReply(stamp=now_ns(), accepted=accepted, reason=reason, **fields).to_json()


class MissionDesk(DispatcherParts):
    """The mission half of the dispatcher: it calls the service's forwarding, querying and refusing."""

    def _reconcile(self, info: VehicleInfo, now: float) -> tuple[bool, str | None]:
        """Under the lock, each tick of a truck that is online: whether its mission's step must be sent again (its
        controller, heard since the truck came back, does not hold it), and a goal to cancel on it."""
        run, revoke = info.mission, None
        heard = info.state_time >= info.back_at  # a controller state since the truck came back
        if not heard:
            return False, None
        resend = False
        if run is not None and run.reconcile_at is not None and now >= run.reconcile_at:
            run.reconcile_at = None
            if run.dwell_until is None and info.state_goal_id != run.goal_id():
                log.warning("%s lost mission %s's step %d while offline: sent again", info.vehicle,
                            run.mission.mission_id, run.step)  # fmt: skip
                resend = True
        if info.revoke is not None:
            revoke = info.revoke if info.state_goal_id == info.revoke else None
            info.revoke = None
        return resend, revoke

    def handle_mission(self, payload: bytes, waited: float = 0.0) -> bytes:
        mission = self._decode(Mission, payload, waited, "mission")
        if isinstance(mission, bytes):
            return mission
        assert isinstance(mission, Mission)
        run = MissionRun(mission)
        try:
            for step in range(len(mission.steps)):
                run.goal("any", now_ns(), FORWARD_TIMEOUT, step)
        except ValueError as error:
            return self._refuse("invalid_mission", f"mission {mission.mission_id}: {error}")
        first = mission.steps[0]
        with self._lock:
            vehicle = self._choose(mission.vehicle, first.x, first.y)
            if isinstance(vehicle, bytes):
                return vehicle
            info = self.fleet.get(vehicle)
            if not info.idle:
                text = f"vehicle {vehicle} is busy ({info.goal_id} {info.goal_state})"
                return self._refuse("vehicle_busy", text, vehicle=vehicle)
            info.mission = run
        answer = self._send_step(vehicle)
        return reply(answer.accepted, answer.reason, vehicle=vehicle, goal_id=mission.mission_id)

    def _send_step(self, vehicle: str) -> DispatchReply:
        with self._lock:
            info = self.fleet.get(vehicle)
            run = info.mission
            assert run is not None
            run.dwell_until = run.reconcile_at = None
            try:
                goal = run.goal(vehicle, now_ns(), FORWARD_TIMEOUT + 1.0)
            except ValueError as error:
                info.mission = None
                info.last_fault = f"mission {run.mission.mission_id}: {error}"
                self.runtime.health.reject("invalid_mission", info.last_fault)
                return DispatchReply(stamp=now_ns(), accepted=False, reason=info.last_fault)
        step = run.mission.steps[run.step]
        if step.node is not None or step.station is not None:
            answer = decode(DispatchReply, self._route_step(goal, step.node, step.station))
        else:
            answer = decode(DispatchReply, self._send_goal(goal))
        if not answer.accepted:
            with self._lock:
                info.mission = None
                info.last_fault = f"mission {run.mission.mission_id} step {run.step}: {answer.reason}"
        return answer

    def _offline(self, vehicle: str, service: str) -> None:
        """A truck lost an onboard service (or its link): marked offline. A mission that may be reassigned goes
        to the nearest idle truck (its goal on this one is canceled when this one is back, if it still has it);
        otherwise the mission pauses, as does the truck's queue, until it is back. Its goal is left as the truck
        last said: a truck behind a rack may still be driving it, and only the truck may say how it ended (its
        controller repeats the goal's last status when it hears the fleet again)."""
        other = None
        with self._lock:
            info = self.fleet.get(vehicle)
            info.last_fault = f"offline: {service} lost"
            info.offline_at = self.clock()
            run = info.mission
            if run is None:
                return
            if run.mission.reassign:
                step = run.mission.steps[run.step]
                other = self.fleet.nearest_idle(step.x, step.y, exclude={vehicle})
            if other is not None:
                rest = run.mission.model_copy(update={"steps": run.mission.steps[run.step :], "vehicle": other})
                self.fleet.get(other).mission = MissionRun(rest)
                info.mission, info.revoke = None, run.goal_id()
            else:
                run.paused_since, run.reconcile_at = self.clock(), None
                info.last_fault += f"; mission {run.mission.mission_id} paused at step {run.step}"
        if other is not None:
            log.warning("mission %s handed from %s to %s", run.mission.mission_id, vehicle, other)
            self.later(lambda: self._send_step(other))  # not on the liveliness callback's thread
        else:
            log.warning("mission %s paused: %s offline", run.mission.mission_id, vehicle)

    def _back(self, vehicle: str) -> None:
        """A truck whose services are all alive again: its paused mission goes on once its controller has said
        what it is doing (``tick``)."""
        with self._lock:
            info = self.fleet.get(vehicle)
            if not info.online or info.back_at > info.offline_at:
                return
            info.back_at = self.clock()
            run = info.mission
            if run is not None and run.paused_since is not None:
                log.info("mission %s resumed on %s after %.1f s offline", run.mission.mission_id, vehicle,
                         info.back_at - run.paused_since)  # fmt: skip
                run.paused_since, run.reconcile_at = None, info.back_at + RECONCILE_GRACE

    def _revoke(self, vehicle: str, goal_id: str) -> None:
        """Cancel a goal that went to another truck while this one was offline."""
        cancel = GoalCancel(
            stamp=now_ns(), goal_id=goal_id, reason="handed to another truck while this one was offline"
        )
        key = GOAL_CANCEL.key(vehicle, root=self.runtime.root)
        answer = self._query(key, cancel.to_json(), GoalReply, FORWARD_TIMEOUT)
        log.warning("%s: %s canceled on its return (%s)", vehicle, goal_id, answer.reason if answer else "no answer")
