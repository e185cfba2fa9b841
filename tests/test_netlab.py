"""The fleet across hosts: real network namespaces, a router per truck, the truck links cut like a Wi-Fi dropout.

Three trucks in their own namespaces (each: router, simulator, localisation, controller, plc, black-box
recorder) and a fleet server (router, dispatcher, recorder). forklift-1 runs the default comms-loss policy (stop
after 1 s without the fleet heartbeat), forklift-2 the ``continue`` policy; their links are cut mid-goal for 8 s,
then healed, while forklift-3 drives on a link left alone. Then router restarts, loss and a slow link, one truck.
Root only (skipped otherwise, with the reason).
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from tools.lab.netlab import NetLab, missing
from tools.lab.topology import Topology
from tools.replay.merge import read_merged
from tools.replay.read import ReadReport

WHY = missing()
pytestmark = pytest.mark.skipif(WHY is not None, reason=WHY or "")
TIMEOUT = 1.0
"""The comms-loss timeout both trucks run with (the default)."""
CUT = 8.0
CUT_TRUCKS = ("forklift-1", "forklift-2")


@dataclass
class View:
    """One answer of the dispatcher's status, as the fleet server's operator saw it."""

    stamp: int
    vehicles: dict[str, dict[str, Any]]


def views(path: Path) -> list[View]:
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("{"):
            data = json.loads(line)
            out.append(View(data["stamp"], {v["vehicle"]: v for v in data["vehicles"]}))
    return out


def latest(observed: Path, truck: str) -> dict[str, Any]:
    """The truck's entry in the operator's last answered status (empty before the first)."""
    seen = views(observed) if observed.exists() else []
    return seen[-1].vehicles.get(truck, {}) if seen else {}


def pose_ages(seen: list[View], truck: str) -> list[float]:
    """How old, by its own stamp, the truck's pose was in each view that had one, s, sorted."""
    return sorted((v.stamp - v.vehicles[truck]["pose_stamp"]) / 1e9 for v in seen
                  if v.vehicles.get(truck, {}).get("pose_stamp"))  # fmt: skip


def messages(folder: Path, suffix: str) -> list[tuple[int, dict[str, Any]]]:
    """(log time, payload) of every message on a key ending in ``suffix`` in a folder's MCAP files."""
    out = []
    for path in sorted(folder.glob("*.mcap")):
        with path.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                if channel.topic.endswith(suffix):
                    out.append((message.log_time, json.loads(message.data)))
    return sorted(out, key=lambda item: item[0])


MARK = re.compile(r"^(\S+ \S+) INFO services\.dispatcher\.service: ([\w-]+)/(\w+) (alive|gone)$")


def logged_at(stamp: str) -> int:
    """Wall ns of a log line's time stamp (``2026-12-22 12:56:22,570``, local time)."""
    return int(datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp() * 1e9)


def liveliness_marks(path: Path) -> list[tuple[int, str, str, bool]]:
    """(wall ns, vehicle, service, alive) of every liveliness change the dispatcher logged."""
    out = []
    for line in path.read_text().splitlines():
        if found := MARK.match(line):
            out.append((logged_at(found[1]), found[2], found[3], found[4] == "alive"))
    return out


def expiries(path: Path) -> list[int]:
    """Wall ns of every drive command the plc logged as expired while driving (its speed setpoint zeroed)."""
    return [logged_at(line[:23]) for line in path.read_text().splitlines() if "drive command expired" in line]


def wait_for(predicate: Any, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[NetLab]:
    (tmp_path / "continue.json").write_text(json.dumps({"comms_loss": {"policy": "continue"}}))
    topology = Topology(("forklift-1", "forklift-2", "forklift-3"), tag="fft")
    with NetLab(topology, tmp_path, truck_settings={"forklift-2": tmp_path / "continue.json"}) as lab:
        lab.start()
        lab.spawn(topology.fleet, "observer", ["status", "--watch", "0.1", "--json"])
        yield lab


def test_a_partition_mid_goal_under_each_comms_loss_policy(lab: NetLab) -> None:
    fleet = lab.topology.fleet
    observed = lab.workdir / "logs" / "fleet-observer.log"

    def online() -> bool:
        last = views(observed)[-1:] if observed.exists() else []
        return bool(last) and all(
            v in last[0].vehicles and last[0].vehicles[v]["online"] and last[0].vehicles[v]["pose"] is not None
            for v in lab.topology.trucks
        )

    wait_for(online, 60, "every truck online with a pose at the fleet server")
    for vehicle, pose in (
        ("forklift-1", "--pose=8,0,0"),
        ("forklift-2", "--pose=3,3,0"),
        ("forklift-3", "--pose=4,6,0"),
    ):
        sent = lab.cli(fleet, ["goal", vehicle, pose, "--id", f"cut-{vehicle}", "--controller", "robust"])
        assert sent.returncode == 0, sent.stdout + sent.stderr
    time.sleep(3.0)
    cut_at = time.time_ns()
    for vehicle in CUT_TRUCKS:
        lab.cut(vehicle)
    time.sleep(CUT)
    healed_at = time.time_ns()
    for vehicle in CUT_TRUCKS:
        lab.heal(vehicle)

    def final(vehicle: str) -> str | None:
        last = views(observed)[-1].vehicles.get(vehicle, {})
        state = last.get("goal_state")
        return state if last.get("goal_id") == f"cut-{vehicle}" and state in ("succeeded", "aborted") else None

    wait_for(lambda: all(final(v) for v in lab.topology.trucks), 40, "every goal to end at the fleet server")
    assert [final(v) for v in lab.topology.trucks] == ["succeeded"] * 3
    assert not lab.dead(), lab.dead()
    lab.close()  # the recorders finish their files

    seen = views(observed)
    unanswered = [line for line in observed.read_text().splitlines() if not line.startswith("{")]
    print(f"operator's status queries: {len(seen)} answered, {len(unanswered)} unanswered within 3 s")
    # forklift-3, never cut, stays in the fleet's view throughout (a dead link must not hold up the others').
    third = [v for v in seen if cut_at < v.stamp < healed_at]
    assert third and all(v.vehicles["forklift-3"]["online"] for v in third), "forklift-3 shown offline while cut"
    ages = pose_ages(third, "forklift-3")
    print(f"forklift-3 (not cut): {len(third)} views during the cut, its pose {max(ages):.2f} s old at most")
    marks = liveliness_marks(lab.workdir / "logs" / "fleet-dispatcher.log")
    for vehicle in CUT_TRUCKS:
        # When the dispatcher saw the truck's services go and come back (its own log: an operator's view of it
        # may come later, or not at all while a link is dying).
        gone = min(t for t, v, _, alive in marks if v == vehicle and not alive and t > cut_at)
        back = max(
            min(t for t, v, s, alive in marks if v == vehicle and s == service and alive and t > healed_at)
            for service in ("localisation", "controller", "plc")
        )
        print(f"{vehicle}: offline seen {(gone - cut_at) / 1e9:.2f} s after the cut, "
              f"back {(back - healed_at) / 1e9:.2f} s after healing")  # fmt: skip
        # How soon is a figure (printed here; the target is 2 s each way); what must hold is that the
        # fleet sees the truck go during the cut and come back after it.
        assert gone < healed_at, f"{vehicle}: offline not seen during the {CUT:g} s cut"
        during = [v.vehicles[vehicle] for v in seen if cut_at + 2e9 < v.stamp < healed_at]
        # (An operator's queries may go unanswered around a cut: the views it did get say offline, with why.)
        assert all(not v["online"] and v["offline_reason"] for v in during)

    # forklift-1 (stop): the setpoint at its PLC is zero within the timeout + 300 ms and stays zero until healing.
    feedback = messages(lab.recordings("forklift-1"), "/feedback")
    moving_at_cut = [f for t, f in feedback if cut_at - 0.5e9 < t < cut_at]
    assert moving_at_cut and all(abs(f["v_setpoint"]) > 0.3 for f in moving_at_cut), "it was driving at the cut"
    zero = next(t for t, f in feedback if t > cut_at and f["v_setpoint"] == 0.0)
    print(f"forklift-1: zero setpoint {(zero - cut_at) / 1e9:.2f} s after the cut (timeout {TIMEOUT} s)")
    assert (zero - cut_at) / 1e9 <= TIMEOUT + 0.3
    assert all(f["v_setpoint"] == 0.0 for t, f in feedback if zero <= t < healed_at), "it moved during the cut"

    # forklift-2 (continue): its goal ended during the cut, on board; the fleet recorded it after healing.
    onboard = [
        (t, s) for t, s in messages(lab.recordings("forklift-2"), "/goal/status") if s["goal_id"] == "cut-forklift-2"
    ]
    ended = next(t for t, s in onboard if s["state"] == "succeeded")
    assert cut_at < ended < healed_at, "forklift-2 finished its goal during the cut"
    at_fleet = [
        (t, s) for t, s in messages(lab.recordings("fleet"), "/goal/status") if s["goal_id"] == "cut-forklift-2"
    ]
    assert any(s["state"] == "succeeded" and t > healed_at for t, s in at_fleet), "the fleet learnt it on healing"

    # The recordings merged: each truck's poses through the cut come from its black box, none missing, none twice.
    folders = [lab.recordings("fleet"), *(lab.recordings(v) for v in lab.topology.trucks)]
    report = ReadReport()
    merged = read_merged([p for folder in folders for p in folder.glob("*.mcap")], report)
    print("\n".join(report.merge_lines))
    assert not report.damage and not report.truncated, report.describe()
    for vehicle in CUT_TRUCKS:
        stamps = [json.loads(data)["stamp"] for data in merged[f"fleet/{vehicle}/pose"].data]
        assert len(stamps) == len(set(stamps)), f"{vehicle}: a pose twice in the merged recording"
        through = sorted(s for s in stamps if cut_at - 1e9 <= s <= healed_at + 5e9)
        at_fleet = sorted(f["stamp"] for _, f in messages(lab.recordings("fleet"), f"{vehicle}/pose"))
        fleet_gap = max(b - a for a, b in pairwise(s for s in at_fleet if cut_at - 1e9 <= s <= healed_at + 5e9))
        merged_gap = max(b - a for a, b in pairwise(through))
        print(f"{vehicle}: longest pose gap {fleet_gap / 1e9:.2f} s in the fleet's recording, "
              f"{merged_gap / 1e9:.2f} s merged with its black box")  # fmt: skip
        assert fleet_gap > CUT / 2 * 1e9, "the fleet's recording had the cut's gap"
        assert merged_gap < 0.5e9, f"{vehicle}: poses missing from the merged recording"
        assert any(f"/{vehicle}/{vehicle} into" in line and "gap(s)" in line for line in report.merge_lines)


@pytest.fixture
def one_truck(tmp_path: Path) -> Iterator[NetLab]:
    topology = Topology(("forklift-1",), tag="ffr")
    with NetLab(topology, tmp_path) as lab:
        lab.start()
        lab.spawn(topology.fleet, "observer", ["status", "--watch", "0.1", "--json"])
        yield lab


def test_fleet_and_truck_router_restarts(one_truck: NetLab) -> None:
    """The fleet's router crashes and comes back mid-goal (the truck holds its goal without the heartbeat, then
    finishes it); then the truck's own router does (the onboard loop loses its bus: the truck stops, its
    services rejoin, and it drives the next goal)."""
    lab, truck = one_truck, "forklift-1"
    fleet = lab.topology.fleet
    observed = lab.workdir / "logs" / "fleet-observer.log"

    def last() -> dict[str, Any]:
        return latest(observed, truck)

    def ended(goal_id: str) -> str | None:
        view = last()
        state = view.get("goal_state")
        return state if view.get("goal_id") == goal_id and state in ("succeeded", "aborted", "canceled") else None

    def drive(goal_id: str, pose: str) -> None:
        sent = lab.cli(fleet, ["goal", truck, pose, "--id", goal_id, "--controller", "robust"])
        assert sent.returncode == 0, sent.stdout + sent.stderr

    def back_after(since: int) -> float | None:
        """s after ``since`` at which the dispatcher had seen every onboard service come back (None: not yet)."""
        marks = liveliness_marks(lab.workdir / "logs" / "fleet-dispatcher.log")
        firsts = [
            min((t for t, v, s, alive in marks if v == truck and s == service and alive and t > since), default=None)
            for service in ("localisation", "controller", "plc")
        ]
        return None if None in firsts else (max(t for t in firsts if t is not None) - since) / 1e9

    wait_for(lambda: last().get("online") and last().get("pose") is not None, 60, "the truck online with a pose")
    drive("across-fleet-restart", "--pose=6,0,0")
    time.sleep(3.0)
    killed = time.time_ns()
    lab.restart("fleet/router", down=0.5)
    wait_for(lambda: ended("across-fleet-restart"), 60, "the goal to end at the fleet server")
    assert ended("across-fleet-restart") == "succeeded"
    print(f"fleet router restart: the truck back at the dispatcher {back_after(killed) or math.nan:.2f} s after")

    drive("across-truck-restart", "--pose=0,0,0")
    time.sleep(3.0)
    killed = time.time_ns()
    lab.restart(f"{truck}/router", down=0.5)
    wait_for(lambda: last().get("online") and back_after(killed) is not None, 30, "the truck's services back")
    wait_for(lambda: ended("across-truck-restart"), 60, "the goal to end")
    print(f"truck router restart: back {back_after(killed) or math.nan:.2f} s after; its goal "
          f"{ended('across-truck-restart')}: {last().get('last_fault')}")  # fmt: skip
    drive("after-truck-restart", "--pose=2,1,0")
    wait_for(lambda: ended("after-truck-restart"), 60, "the goal after the restart to end")
    assert ended("after-truck-restart") == "succeeded"
    assert not lab.dead(), lab.dead()
    lab.close()
    # The stop is judged from the plc's own log, not the black box: the black box records through the router
    # that died, and whether it hears the plc's zero feedback depends on which session reconnects first (on a
    # fresh machine the controller's did, and every feedback recorded after the restart was driving again).
    stops = [t for t in expiries(lab.workdir / "logs" / f"{truck}-plc.log") if t > killed]
    assert stops and stops[0] - killed < 1e9, f"the plc zeroed the drive {(stops or [math.inf])[0] - killed} ns after"


def test_a_lossy_link_and_a_slow_link_for_30_s_each_with_goals(one_truck: NetLab) -> None:
    """20 % loss each way, then 64 kbit/s each way, 30 s each, a goal driven through each. The fleet's final view
    of each goal is the truck's own, no goal is accepted twice, and the fleet's view says how old its pose is."""
    lab, truck = one_truck, "forklift-1"
    fleet = lab.topology.fleet
    observed = lab.workdir / "logs" / "fleet-observer.log"

    def last() -> dict[str, Any]:
        return latest(observed, truck)

    wait_for(lambda: last().get("online") and last().get("pose") is not None, 60, "the truck online with a pose")
    finals: dict[str, dict[str, Any]] = {}
    for impairment, goal_id, pose in (
        ("loss", "through-loss", "--pose=6,0,0"),
        ("rate", "through-64k", "--pose=0,0,0"),
    ):
        began = time.time_ns()
        lab.loss(truck, 0.2) if impairment == "loss" else lab.rate(truck, 64)
        # An operator on a link this bad gives the truck longer to answer than the default 5 s: a TCP segment
        # lost twice in a row (loss, or the rate limiter's full queue) holds the answer back 1-3 s.
        sent = lab.cli(fleet, ["goal", truck, pose, "--id", goal_id, "--controller", "robust", "--timeout", "10"])
        assert sent.returncode == 0, sent.stdout + sent.stderr
        time.sleep(30.0)
        ended = time.time_ns()
        lab.heal(truck)

        def done(goal_id: str = goal_id) -> bool:
            return last().get("goal_id") == goal_id and last().get("goal_state") in ("succeeded", "aborted")

        wait_for(done, 40, f"{goal_id} to end at the fleet server")
        finals[goal_id] = last()
        during = [v for v in views(observed) if began < v.stamp < ended and truck in v.vehicles]
        ages = pose_ages(during, truck)
        assert ages, "the fleet's view carries its pose's stamp"
        offline = sum(1 for v in during if not v.vehicles[truck]["online"])
        print(f"{impairment}: {len(during)} views, offline in {offline}; the pose they showed was "
              f"{ages[len(ages) // 2]:.2f} s old (median), {ages[-1]:.2f} s at most, by its stamp")  # fmt: skip
    assert not lab.dead(), lab.dead()
    lab.close()
    onboard = [s for _, s in messages(lab.recordings(truck), "/goal/status")]
    for goal_id, view in finals.items():
        own = [s for s in onboard if s["goal_id"] == goal_id]
        assert sum(s["state"] == "accepted" for s in own) == 1, f"{goal_id} accepted once"
        final = next(s for s in reversed(own) if s["state"] in ("succeeded", "aborted"))
        assert (view["goal_state"], view["error_position"]) == (final["state"], final["error_position"]), goal_id
        assert final["state"] == "succeeded", final


def test_a_delayed_link(tmp_path: Path) -> None:
    """250 ms each way through the lab's relay (the kernel has no netem): the truck stays online, drives its goal,
    and the fleet's view says by the pose's own stamp that what it shows is that much older."""
    topology = Topology(("forklift-1",), tag="ffd")
    truck = "forklift-1"
    with NetLab(topology, tmp_path, delay_relay=True) as lab:
        lab.start()
        lab.spawn(topology.fleet, "observer", ["status", "--watch", "0.1", "--json"])
        observed = lab.workdir / "logs" / "fleet-observer.log"

        def last() -> dict[str, Any]:
            return latest(observed, truck)

        def ages(since: int, until: int) -> list[float]:
            during = [v for v in views(observed) if since < v.stamp < until and truck in v.vehicles]
            assert during and all(v.vehicles[truck]["online"] for v in during), "the truck shown offline"
            return pose_ages(during, truck)

        wait_for(lambda: last().get("online") and last().get("pose") is not None, 60, "the truck online with a pose")
        began = time.time_ns()
        time.sleep(5.0)
        undisturbed = ages(began, time.time_ns())
        lab.delay(truck, 250)
        delayed_at = time.time_ns()
        sent = lab.cli(
            topology.fleet, ["goal", truck, "--pose=4,0,0", "--id", "through-delay", "--controller", "robust"]
        )
        assert sent.returncode == 0, sent.stdout + sent.stderr
        time.sleep(15.0)
        delayed = ages(delayed_at + 2e9, time.time_ns())
        lab.heal(truck)
        wait_for(lambda: last().get("goal_id") == "through-delay" and last().get("goal_state") == "succeeded", 40,
                 "the goal to succeed")  # fmt: skip
        median = [a[len(a) // 2] for a in (undisturbed, delayed)]
        print(f"delay 250 ms each way: the fleet's pose {median[1]:.2f} s old (median), {median[0]:.2f} s undisturbed")
        assert median[1] > median[0] + 0.2, "the delay shows in the view's age by stamp"
        assert not lab.dead(), lab.dead()
