"""A site's recordings as one: the fleet's recording and a truck's black box (rotated parts, its own clock) merged
by message identity, through the reader, `forkfleet replay` and `forkfleet report`; the black box's bounded disk."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from schemas import GoalStatus, Pose2D
from services.recorder.writer import RecordingWriter
from tests.conftest import Process, wait_alive
from tools import cli
from tools.replay.merge import by_recorder, read_merged, recorder_of
from tools.replay.read import ReadReport

T0 = 1_800_000_000_000_000_000
"""The first stamp, ns."""
CUT = (30, 60)
"""Poses ``CUT[0]`` ≤ i < ``CUT[1]`` were published while the truck's link was down: only its black box has them."""
BLACK_BOX_CLOCK = -500_000_000
"""The truck's clock runs 0.5 s behind the fleet server's."""


def pose(i: int, vehicle: str = "forklift-1") -> tuple[str, bytes, int]:
    stamp = T0 + i * 100_000_000
    message = Pose2D(stamp=stamp, x=i * 0.05, y=0.0, theta=0.0, quality=90, reflectors=5, source="sim")
    return f"fleet/{vehicle}/pose", message.to_json(), stamp


def active() -> tuple[str, bytes, int]:
    stamp = T0 + 200_000_000
    status = GoalStatus(
        stamp=stamp, vehicle="forklift-1", goal_id="g-1", state="active", goal_x=5.0, goal_y=0.0, goal_theta=0.0
    )
    return "fleet/forklift-1/goal/status", status.to_json(), stamp


def half_named() -> tuple[str, bytes, int]:
    """A status that names its goal's x and y but not its heading: valid, and nothing to draw or report."""
    stamp = T0 + 300_000_000
    status = GoalStatus(stamp=stamp, vehicle="forklift-2", goal_id="g-2", state="active", goal_x=1.0, goal_y=0.0)
    return "fleet/forklift-2/goal/status", status.to_json(), stamp


def succeeded() -> tuple[str, bytes, int]:
    stamp = T0 + 5_000_000_000
    status = GoalStatus(stamp=stamp, vehicle="forklift-1", goal_id="g-1", state="succeeded", error_position=0.004)
    return "fleet/forklift-1/goal/status", status.to_json(), stamp


def write(path: Path, samples: list[tuple[str, bytes, int]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as stream:
        writer = RecordingWriter(stream)
        for key, payload, log_time in samples:
            writer.write(key, payload, log_time)
        writer.finish()


def site(tmp_path: Path) -> tuple[list[Path], list[Path]]:
    """The fleet recording (both trucks, forklift-1's cut missing; the goal's success heard once, when the truck
    repeated it after the cut) and forklift-1's black box in two parts (everything, the success twice)."""
    fleet: list[tuple[str, bytes, int]] = []
    onboard: list[tuple[str, bytes, int]] = []
    status = succeeded()
    for i in range(100):
        key, payload, stamp = pose(i)
        onboard.append((key, payload, stamp + 1_000_000 + BLACK_BOX_CLOCK))
        if not CUT[0] <= i < CUT[1]:
            fleet.append((key, payload, stamp + 2_000_000))
        other = pose(i, "forklift-2")
        fleet.append((other[0], other[1], other[2] + 2_000_000))
        if i == 2:
            onboard.append((active()[0], active()[1], stamp + BLACK_BOX_CLOCK))
            fleet.append((active()[0], active()[1], stamp + 2_000_000))
            fleet.append((half_named()[0], half_named()[1], stamp + 3_000_000))
        if i == 50:
            onboard.append((status[0], status[1], stamp + BLACK_BOX_CLOCK))  # finished during the cut
        if i == 70:
            onboard.append((status[0], status[1], stamp + BLACK_BOX_CLOCK))  # repeated when the fleet came back
            fleet.append((status[0], status[1], stamp + 2_000_000))
    fleet_file = tmp_path / "fleet" / "fleet-20261220T100000.000000Z.mcap"
    write(fleet_file, fleet)
    parts = [tmp_path / "box" / f"forklift-1-20261220T10000{n}.000000Z.mcap" for n in (0, 5)]
    write(parts[0], onboard[:50])
    write(parts[1], onboard[50:])
    return [fleet_file], parts


def test_recorders_are_told_apart_by_folder_and_prefix(tmp_path: Path) -> None:
    a = tmp_path / "fleet-20261220T100000.000001Z.mcap"
    b = tmp_path / "forklift-1-20261220T100000.000001Z.mcap"
    c = tmp_path / "forklift-1-20261220T110000.000001Z.mcap"
    assert recorder_of(b) == recorder_of(c) != recorder_of(a)
    assert recorder_of(tmp_path / "x" / a.name) != recorder_of(a)
    assert list(by_recorder([c, a, b]).values()) == [[a], [b, c]]


def test_a_black_box_fills_the_fleet_recordings_gap_each_message_once(tmp_path: Path) -> None:
    fleet, box = site(tmp_path)
    report = ReadReport()
    groups = read_merged([*box, *fleet], report)
    poses = groups["fleet/forklift-1/pose"]
    assert poses.data == [pose(i)[1] for i in range(100)]  # every pose once, in order
    # The black box's times on the fleet's clock: the median offset of the 70 shared poses is exactly 1 ms − clock.
    offset = 2_000_000 - (1_000_000 + BLACK_BOX_CLOCK)
    cut = [pose(i)[2] + 1_000_000 + BLACK_BOX_CLOCK + offset for i in range(*CUT)]
    assert poses.log_time[CUT[0] : CUT[1]] == cut
    assert poses.log_time == sorted(poses.log_time)
    assert groups["fleet/forklift-1/goal/status"].data == [active()[1], *[succeeded()[1]] * 2]  # a repeat stays
    assert len(groups["fleet/forklift-2/pose"].data) == 100
    assert report.messages == 100 + 100 + 3 + 1 and report.duplicates == 70 + 2
    (line,) = report.merge_lines
    assert f"merged {tmp_path}/box/forklift-1 into {tmp_path}/fleet/fleet: 103 messages" in line, line
    assert "31 the reference lacked, in 1 gap(s): 3.0–5.9 s (31)" in line, line  # 30 poses and the success
    assert "its clock +501.0 ms from 72 shared messages" in line
    assert "of 2 recorders, 72 recorded twice kept once" in report.describe()


def test_one_recorder_reads_as_before(tmp_path: Path) -> None:
    fleet, _ = site(tmp_path)
    report = ReadReport()
    groups = read_merged(fleet, report)
    assert len(groups["fleet/forklift-1/pose"].data) == 70 and not report.merge_lines and report.duplicates == 0


@pytest.mark.timeout(120)
def test_replay_and_report_merge_the_black_box(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fleet, box = site(tmp_path)
    rrd = tmp_path / "site.rrd"
    assert cli.main(["replay", *map(str, fleet + box), "--save", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "31 the reference lacked, in 1 gap(s)" in out and "204 messages from 3 file(s) of 2 recorders" in out
    printed = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", str(rrd)], capture_output=True, text=True, check=True
    ).stdout
    rows = sum(
        int(line.split(" with ")[1].split()[0])
        for line in printed.splitlines()
        if line.startswith("Chunk(") and line.rsplit(" - ", 2)[1] == "/fleet/forklift-1/pose"
    )
    assert rows == 100
    assert cli.main(["report", *map(str, fleet + box), "--out", str(tmp_path / "report")]) == 0
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert "| forklift-1 | g-1 |" in markdown and "31 the reference lacked" in markdown


@pytest.mark.timeout(60)
def test_the_black_box_keeps_its_disk_bounded(
    router: str, zsession: Any, spawn: Callable[..., Process], tmp_path: Path
) -> None:
    other = tmp_path / "fleet-20200101T000000.000000Z.mcap"  # another recorder's part in the same folder
    write(other, [pose(0)])
    keep_mb = 0.02
    sent = 1200
    recorder = spawn(
        "record", "--out", str(tmp_path), "--keys", "forklift-1/**", "--prefix", "forklift-1", "--split-size",
        "0.004", "--keep-size", str(keep_mb), "--connect", router,
    )  # fmt: skip
    recorder.wait_output("recording to")
    wait_alive(zsession, "fleet/_/alive/recorder")
    publisher = zsession.declare_publisher("fleet/forklift-1/pose")
    for i in range(sent):  # 6 s: the recorder checks for rotation once a second
        publisher.put(pose(i)[1])
        if i % 20 == 19:
            time.sleep(0.1)
    publisher.undeclare()
    assert recorder.stop(signal.SIGINT) == 0
    left = sorted(tmp_path.glob("forklift-1-*.mcap"))
    recorded = int(recorder.output().split("recorded ")[1].split()[0])
    assert recorded > len(left) >= 2, (recorded, left)
    finished = [p.stat().st_size for p in left[:-1]]
    assert sum(finished) <= keep_mb * 1e6, finished  # the last part was written after the last trim
    assert other.exists()
    report = ReadReport()
    poses = read_merged(left, report)["fleet/forklift-1/pose"].data
    assert poses == [pose(i)[1] for i in range(sent - len(poses), sent)]  # the newest kept, none skipped
