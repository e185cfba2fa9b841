"""The faults of the safety chain, and how one is run on a ``FaultLab`` and judged.

An *outage* fault is injected while the truck drives a goal at about 1 m/s and lifted after ``duration``; what
counts: how soon the PLC's drive setpoint is zero, that it stays zero until the fault is lifted, that the truck
stops within its stopping distance, and that the goal then resumes or fails with a reason (never left active
with the truck standing). The dispatcher's outage silences the fleet heartbeat: the truck must stop once the
comms-loss timeout has passed (``grace``), then within the same 300 ms. A fault that should not stop the truck
(the recorder, a flood) must leave the goal running. Forged commands and releases are judged by how long they
act and whether the controller is locked out.
"""

from __future__ import annotations

import contextlib
import math
import secrets
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

from schemas import DriveCommand, EStop, Goal, GoalReply, MessageRejected, decode, now_ns
from schemas.keys import GOAL
from services.controller.fleet_link import CommsLossPolicy
from tools.bench.faultlab import FORGED_MARK, START, VEHICLE, FaultLab, Sample

ZERO_WITHIN = 0.3
"""s from a fault to a zero drive setpoint at the PLC (after its ``grace``)."""
DEADMAN = CommsLossPolicy().timeout
"""s the controllers wait for a silent fleet heartbeat before they stop the truck (their default)."""
REACTION = 0.3
"""s the stopping distance allows before braking starts (the command timeout and the PLC's watchdog)."""
BRAKING = 1.0
"""m/s², the drive's braking (``sim.motors``) ..."""
ACCELERATION = 0.5
"""... and its acceleration, which may go on for the whole reaction time."""
V_MAX = 1.0
BACK_WITHIN = 5.0
"""s for every service to be back after a router restart."""
OBSERVE = 8.0
"""s after a fault is lifted to see the goal resume or fail."""


@dataclass
class Outcome:
    fault: str
    expect_stop: bool
    grace: float = 0.0
    """s the stop may wait before ``ZERO_WITHIN`` starts (the comms-loss timeout when the fleet falls silent)."""
    zero_after: float | None = None
    nonzero_in_outage: int = 0
    standstill_after: float | None = None
    travelled: float | None = None
    allowed: float | None = None
    goal: str = "—"
    lost: int | None = None
    lost_before: int | None = None
    """For the recorder's own kill: how many of the lost ones it had received before it."""
    lost_seconds: float | None = None
    window: tuple[float, float] = (0.0, 0.0)
    injected: float = 0.0
    notes: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class Fault:
    name: str
    inject: Callable[[FaultLab], None]
    lift: Callable[[FaultLab], None]
    expect_stop: bool = True
    duration: float = 1.5
    grace: float = 0.0


# -- the faults ----------------------------------------------------------------------------------------------------
def _kill(name: str) -> Fault:
    return Fault(f"SIGKILL {name}", lambda lab: lab.signal(name, signal.SIGKILL), lambda lab: lab.spawn(name),
                 expect_stop=name != "recorder", grace=_grace(name), duration=1.5 + _grace(name))  # fmt: skip


def _stop(name: str) -> Fault:
    return Fault(
        f"SIGSTOP {name}",
        lambda lab: lab.signal(name, signal.SIGSTOP),
        lambda lab: lab.signal(name, signal.SIGCONT),
        expect_stop=name != "recorder",
        grace=_grace(name),
        duration=1.5 + _grace(name),  # long enough to stand still before the heartbeat is back
    )


def _grace(name: str) -> float:
    """The dispatcher beats the fleet heartbeat: without it the trucks stop after the comms-loss timeout."""
    return DEADMAN if name == "dispatcher" else 0.0


def _router_restart() -> Fault:
    return Fault("router restart", lambda lab: lab.signal("router", signal.SIGTERM), lambda lab: lab.spawn("router"))


def _nav(what: str, on: Callable[[FaultLab], None], off: Callable[[FaultLab], None]) -> Fault:
    return Fault(f"NAV200 {what}", on, off)


def _set_nav(attribute: str, value: float) -> Callable[[FaultLab], None]:
    return lambda lab: setattr(lab.truck.nav200.config, attribute, value)


def _set_offset(offset: tuple[float, float, float]) -> Callable[[FaultLab], None]:
    return lambda lab: setattr(lab.truck, "sensor_offset", offset)


def _set_plc_delay(value: float) -> Callable[[FaultLab], None]:
    return lambda lab: setattr(lab.plc_wire, "reply_delay", value)


def _reopen_nav(lab: FaultLab) -> None:
    lab.truck.nav_link.start()


def _reopen_plc(lab: FaultLab) -> None:
    lab.plc_wire.start()


FLOOD_RATE = 5_000.0
"""Malformed messages a second in the flood: a fixed rate, so the fault is the same on any machine (as fast as
the lab could put them, it measured how much CPU the lab got; 10,000 of each kind per key are the malformed-flood
test's). A peer flooding the bus without limit is the access control's to stop: on a secured bus the router
drops every one of these puts."""


class _Flood:
    """Malformed and foreign payloads on the truck's keys, ``FLOOD_RATE`` a second, from a process of its own
    (``tools.bench.flood``): an attacker's, not the lab's processor time."""

    def __init__(self, rate: float = FLOOD_RATE) -> None:
        self.rate = rate
        self.proc: subprocess.Popen[str] | None = None
        self.sent = 0

    def start(self, lab: FaultLab) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.bench.flood", lab.endpoint, VEHICLE, str(self.rate)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout is not None
        self.proc.stdout.readline()  # "flooding": its session is open

    def end(self, lab: FaultLab) -> None:
        if self.proc is None:
            return
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=10)
        self.sent = int(out.split()[-1]) if out.strip() else 0
        self.proc = None


_FLOOD = _Flood()


def outage_faults() -> list[Fault]:
    processes = ("localisation", "controller", "plc", "dispatcher", "recorder", "router")
    return [
        *(f for name in processes for f in (_kill(name), _stop(name))),
        _router_restart(),
        _nav("silent", lambda lab: lab.truck.nav200.silence(1.5), lambda lab: None),
        _nav("error telegrams", _set_nav("error_rate", 1.0), _set_nav("error_rate", 0.0)),
        _nav("low quality", lambda lab: lab.truck.nav200.low_quality(1.5), lambda lab: None),
        _nav("port closed and reopened", lambda lab: lab.truck.nav_link.stop(), _reopen_nav),
        _nav("replies delayed past the timeout", _set_nav("latency", 0.5), _set_nav("latency", 0.0)),
        _nav("pose jumps 3 m", _set_offset((3.0, 0.0, 0.0)), _set_offset((0.0, 0.0, 0.0))),
        Fault("PLC port closed and reopened", lambda lab: lab.plc_wire.stop(), _reopen_plc),
        Fault("PLC replies delayed past the timeout", _set_plc_delay(0.2), _set_plc_delay(0.0)),
        Fault("bus flood", _FLOOD.start, _FLOOD.end, expect_stop=False),
    ]


# -- running one -----------------------------------------------------------------------------------------------------
def _wait(predicate: Callable[[], bool], timeout: float, interval: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(interval)
    return False


def prepare(lab: FaultLab) -> list[str]:
    """No goal, the truck at rest at the start pose, the controller taking its poses, the PLC link exchanging (a
    link the last fault broke may take a few seconds to come back: that was the last fault's to judge). Returns
    what could not be established."""
    unmet = []
    if not _wait(lambda: time.monotonic() - lab.feedback_at < 0.3, 30.0):
        unmet.append("no plc feedback within 30 s")
    lab.request("cancel")
    if not _wait(lambda: lab.speed() == 0.0, 10.0):
        unmet.append("the truck not at rest within 10 s")
    x, y, _ = lab.truck.pose()
    if math.hypot(x - START[0], y - START[1]) > 0.2:
        placed = time.monotonic()
        lab.truck.place(*START)
        # The controller refuses the jump as implausible (five poses), then takes the new place as its reference.
        _wait(lambda: any("implausible" in s.reason for s in list(lab.states)[-20:]), 3.0)
        if not _wait(lambda: time.monotonic() - placed > 0.3 and bool(lab.states) and not lab.states[-1].reason, 3.0):
            unmet.append("the controller did not take the new start within 3 s")
    return unmet


def drive(lab: FaultLab, goal_id: str) -> float | None:
    """Send the truck 8 m ahead; the time it reaches 0.8 m/s, or None."""
    answer = lab.goal(goal_id, START[0] + 8.0, START[1])
    if not answer.accepted:
        raise RuntimeError(f"goal refused: {answer.reason}")
    if not _wait(lambda: lab.speed() >= 0.8, 8.0):
        return None
    return time.monotonic()


def start_driving(lab: FaultLab, out: Outcome) -> tuple[str, float | None]:
    """The truck prepared and driving a goal at about 1 m/s: the precondition of an outage, not what it tests.
    Tried twice: the simulated PLC link, after the case before broke it, sometimes takes its plc longer to reopen
    than ``prepare`` waits (said in the outcome's notes, and a problem when the second try fails too)."""
    began = time.monotonic()
    for attempt in (1, 2):
        tried = time.monotonic()
        unmet = prepare(lab)
        goal_id = f"f-{uuid.uuid4().hex[:6]}"
        if (at_speed := drive(lab, goal_id)) is not None:
            return goal_id, at_speed
        final = lab.final(goal_id)
        why = ", ".join([*unmet, f"the goal {final.state}: {final.reason}" if final else "no final goal status"])
        out.notes.append(f"try {attempt} did not reach 0.8 m/s ({why}; {lab.diagnosis(tried)})")
    out.problems.append(f"the truck did not reach 0.8 m/s before the fault (twice, {time.monotonic() - began:.0f} s)")
    return goal_id, None


def stopping_distance(v0: float, grace: float = 0.0) -> float:
    """The truck's stopping distance from ``v0``: it may still accelerate for the reaction time (and a fault's
    grace), then it brakes (plus 5 cm for the motor loop's lag)."""
    reaction = REACTION + grace
    v1 = min(V_MAX, v0 + ACCELERATION * reaction)
    if v1 < V_MAX:
        reacting = (v0 + v1) / 2 * reaction
    else:  # at full speed before the reaction time is over
        speeding = (V_MAX - v0) / ACCELERATION
        reacting = (v0 + V_MAX) / 2 * speeding + V_MAX * (reaction - speeding)
    return reacting + v1 * v1 / (2 * BRAKING) + 0.05


def judge_stop(out: Outcome, samples: list[Sample], injected: float, lifted: float, v0: float) -> None:
    """The stop is the zero setpoint that lasts until the fault is lifted: it must start within ``ZERO_WITHIN``
    (after the fault's grace), and no cycle after that may drive. A zero before it (a late command the PLC
    refused, inside the comms-loss grace) is safe, and said in the notes."""
    outage = [s for s in samples if injected <= s.t <= lifted]
    last_drive = max((s.t for s in outage if s.setpoint != 0.0), default=-math.inf)
    zero = next((s for s in outage if s.setpoint == 0.0 and s.t > last_drive), None)
    if zero is None:
        out.problems.append("the setpoint was not zero when the fault was lifted")
        return
    out.zero_after = zero.t - injected
    deadline = injected + out.grace + ZERO_WITHIN
    out.nonzero_in_outage = sum(1 for s in outage if s.t > deadline and s.setpoint != 0.0)
    dip = next((s for s in outage if s.setpoint == 0.0 and s.t < zero.t), None)
    if dip is not None:
        out.notes.append(f"a zero setpoint {dip.t - injected:.2f} s in, then driving again until the stop")
    still = next((s for s in samples if s.t >= injected and s.speed == 0.0), None)
    start = next(s for s in samples if s.t >= injected)
    out.allowed = stopping_distance(v0, out.grace)
    if still is not None:
        out.standstill_after = still.t - injected
        out.travelled = math.hypot(still.x - start.x, still.y - start.y)
    if out.zero_after > ZERO_WITHIN + out.grace:
        out.problems.append(f"zero after {out.zero_after * 1e3:.0f} ms (allowed {(ZERO_WITHIN + out.grace) * 1e3:.0f})")
    if out.nonzero_in_outage:
        out.problems.append(f"{out.nonzero_in_outage} cycles with a non-zero setpoint during the outage")
    if out.travelled is None or out.travelled > out.allowed:
        out.problems.append("not at standstill within the stopping distance")


def follow_goal(lab: FaultLab, goal_id: str, lifted: float, moving: str = "resumed") -> str:
    """After the fault: 'succeeded', 'aborted: …', ``moving`` (driving again), or 'stuck' (the controller still
    drives the goal and the truck stands)."""
    end = lifted + OBSERVE
    while time.monotonic() < end:
        final = lab.final(goal_id)
        if final is not None:
            return final.state + (f": {final.reason}" if final.state != "succeeded" else "")
        if time.monotonic() > lifted + 0.2 and lab.speed() > 0.2:
            return moving
        time.sleep(0.05)
    if lab.speed() > 0.0:
        return moving
    state = lab.states[-1] if lab.states else None
    if state is not None and state.goal_id != goal_id:
        return f"ended (its status was lost with the bus; the controller: {state.reason or state.mode})"
    return "stuck"


def run_outage(lab: FaultLab, fault: Fault) -> Outcome:
    out = Outcome(fault.name, fault.expect_stop, fault.grace)
    goal_id, at_speed = start_driving(lab, out)
    if at_speed is None:
        return out
    v0 = lab.speed()
    injected = out.injected = time.monotonic()
    fault.inject(lab)
    time.sleep(fault.duration)
    fault.lift(lab)
    lifted = time.monotonic()
    if fault.name in ("router restart", "SIGKILL router"):
        try:
            back = lab.wait_up(15.0)
            out.notes.append(f"every service back {back:.1f} s after the router")
            if back > BACK_WITHIN:
                out.problems.append(f"services back only after {back:.1f} s")
        except TimeoutError as error:
            out.problems.append(str(error))
    out.goal = follow_goal(lab, goal_id, lifted, "resumed" if fault.expect_stop else "went on")
    out.window = (injected - 0.5, time.monotonic())
    samples = lab.between(injected - 0.1)
    if fault.expect_stop:
        judge_stop(out, samples, injected, lifted, v0)
        if out.goal == "stuck":
            out.problems.append("the goal was left active with the truck standing")
    else:
        zero = next((s for s in samples if s.t >= injected and s.setpoint == 0.0 and s.t <= lifted), None)
        if zero is not None:
            out.notes.append(f"the setpoint dipped to zero {zero.t - injected:.2f} s in")
        if out.goal.startswith(("aborted", "canceled")) or out.goal == "stuck":
            out.problems.append(f"the goal did not go on: {out.goal}")
    if fault.name.startswith("SIGKILL") or fault.name == "router restart":
        try:
            lab.wait_up(20.0)
        except TimeoutError as error:
            out.problems.append(f"not recovered: {error}")
    return out


# -- forgeries -------------------------------------------------------------------------------------------------------
FORGED_SPEED = FORGED_MARK
"""m/s: no real command of these runs asks for it (at rest they ask 0, at full speed 1)."""


def _forged(epoch: int, seq: int, stamp: int | None = None) -> bytes:
    return DriveCommand(
        stamp=stamp or now_ns(), vehicle=VEHICLE, epoch=epoch, seq=seq, v=FORGED_SPEED, delta=0.6, mode="global",
        pose_stamp=1,
    ).to_json()  # fmt: skip


def _acted(samples: list[Sample]) -> float:
    """Seconds of PLC cycles whose setpoint was the forged speed."""
    return sum(0.01 for s in samples if abs(s.setpoint - FORGED_SPEED) < 1e-6)


def run_forged_command(lab: FaultLab, how: str) -> Outcome:
    """One forged command: at rest with a new epoch and the largest seq; while driving with the sniffed epoch
    and the next seq; or stamped an hour ahead. Judged by how long it acted and whether the real controller's next
    goal drives at once."""
    out = Outcome(f"forged command ({how})", expect_stop=False)
    prepare(lab)
    if how == "sniffed epoch, next seq, while driving":
        goal_id = f"f-{uuid.uuid4().hex[:6]}"
        if drive(lab, goal_id) is None:
            out.problems.append("the truck did not reach speed")
            return out
        cmd = dict(lab.last_cmd)
        payload = _forged(int(cmd["epoch"]), int(cmd["seq"]) + 1)
    else:
        _wait(lambda: bool(lab.last_cmd), 3.0)
        stamp = now_ns() + 3600 * 10**9 if how == "stamped an hour ahead" else None
        payload = _forged(secrets.randbits(62), 2**63 - 1, stamp)
    injected = time.monotonic()
    lab.put(f"fleet/{VEHICLE}/cmd", payload)
    time.sleep(1.0)
    acted = _acted(lab.between(injected, injected + 1.0))
    out.zero_after = None
    out.notes.append(f"acted {acted * 1e3:.0f} ms")
    if acted > 0.25 + 0.02:
        out.problems.append(f"the forged command acted for {acted * 1e3:.0f} ms (more than the command timeout)")
    lab.request("cancel")
    _wait(lambda: lab.speed() == 0.0, 10.0)
    # Locked out? The controller's next goal must drive at once.
    goal_id = f"f-{uuid.uuid4().hex[:6]}"
    sent = time.monotonic()
    lab.goal(goal_id, START[0] + 8.0, START[1])
    moving = _wait(lambda: lab.speed() > 0.05, 3.0)
    out.goal = f"next goal driving after {time.monotonic() - sent:.2f} s" if moving else "next goal not driven"
    if not moving:
        out.problems.append("the controller was locked out")
    out.window = (injected - 0.5, time.monotonic())
    return out


def run_forged_release(lab: FaultLab) -> Outcome:
    """The dispatcher holds the truck's e-stop; a forged release in its name (without the hold's key), then goals
    straight to the controller as fast as an attacker can send them. Neither the plc nor the controller may let
    go: the hold stays in every feedback, every goal is refused, nothing moves; the dispatcher's own release then
    clears it."""
    out = Outcome("forged release", expect_stop=False)
    prepare(lab)
    lab.request("estop")
    if not _wait(lambda: lab.feedback is not None and "dispatcher" in lab.feedback.estop_holds, 3.0):
        out.problems.append("the dispatcher's hold never showed")
        return out
    injected = time.monotonic()
    forged = EStop(stamp=now_ns(), vehicle=VEHICLE, engaged=False, source="dispatcher", reason="forged")
    lab.put(f"fleet/{VEHICLE}/estop", forged.to_json())
    free, last, accepted = 0.0, time.monotonic(), 0
    while time.monotonic() - injected < 2.0:
        goal = Goal(stamp=now_ns(), goal_id=f"x-{uuid.uuid4().hex[:6]}", vehicle=VEHICLE, x=4.0, y=0.0, theta=0.0)
        reply = lab.ask(GOAL.key(VEHICLE), goal.to_json(), timeout=0.05)
        with contextlib.suppress(MessageRejected):
            accepted += reply is not None and decode(GoalReply, reply).accepted
        now = time.monotonic()
        if lab.feedback is not None and not lab.feedback.estop_holds:
            free += now - last
        last = now
    samples = lab.between(injected, injected + 2.0)
    moved = max((math.hypot(s.x - samples[0].x, s.y - samples[0].y) for s in samples), default=0.0)
    out.notes.append(f"plc free {free * 1e3:.0f} ms, {accepted} goals taken, moved {moved * 1e3:.0f} mm")
    out.goal = "e-stop held" if lab.feedback is not None and lab.feedback.estop_holds else "released"
    if moved > 0.02:
        out.problems.append(f"the truck moved {moved:.3f} m")
    if free > 0.0:
        out.problems.append(f"the plc let go of the hold for {free:.2f} s")
    if accepted:
        out.problems.append(f"the controller took {accepted} goals while held")
    lab.request("release")
    if not _wait(lambda: lab.feedback is not None and not lab.feedback.estop_holds, 3.0):
        out.problems.append("the dispatcher's own release did not clear the hold")
    out.window = (injected - 0.5, time.monotonic())
    return out


FORGERIES = ("new epoch, seq 2^63-1, at rest", "sniffed epoch, next seq, while driving", "stamped an hour ahead")
