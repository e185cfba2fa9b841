"""The recorder under disk faults, on real file systems (tmpfs mounts this test makes and removes; it needs root):
a read-only folder at start-up, a disk that fills up, the folder removed. Each: one clear line naming the path
and the cause, the fault in Health, the files already written left valid, recording resumed when the disk allows.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from schemas import Health, Pose2D, decode, now_ns
from tests.conftest import Process, wait_for
from tools.replay.read import ReadReport, read_files


def _can_mount() -> bool:
    return os.geteuid() == 0 and shutil.which("mount") is not None


pytestmark = pytest.mark.skipif(not _can_mount(), reason="mounting a tmpfs needs root")


@pytest.fixture
def mount(tmp_path: Path) -> Iterator[Callable[[str], Path]]:
    """``mount(options)`` → a fresh tmpfs with those options (``size=…``, ``ro``); unmounted afterwards."""
    points: list[Path] = []

    def make(options: str) -> Path:
        point = tmp_path / f"fs{len(points)}"
        point.mkdir()
        subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)], check=True)
        points.append(point)
        return point

    yield make
    for point in reversed(points):
        subprocess.run(["umount", "-l", str(point)], check=False)


def health_of(session: Any) -> dict[str, Health]:
    latest: dict[str, Health] = {}

    def on(sample: Any) -> None:
        latest["recorder"] = decode(Health, sample.payload.to_bytes())

    latest["_sub"] = session.declare_subscriber("fleet/_/health/recorder", on)  # type: ignore[assignment]
    return latest


def poses(session: Any, stop: threading.Event, rate: float = 500.0) -> None:
    publisher = session.declare_publisher("fleet/forklift-1/pose")
    k = 0
    while not stop.is_set():
        pose = Pose2D(stamp=now_ns(), x=k * 1e-4, y=0.0, theta=0.0, quality=90, reflectors=6, source="nav200")
        publisher.put(pose.to_json())
        k += 1
        time.sleep(1.0 / rate)
    publisher.undeclare()


def lines(process: Process, text: str) -> list[str]:
    return [line for line in process.output().splitlines() if text in line]


@pytest.mark.timeout(60)
def test_a_read_only_folder_at_start_up_is_one_clear_line_and_exit_1(
    mount: Callable[[str], Path], router: str, spawn: Callable[..., Process]
) -> None:
    folder = mount("ro,size=1m")
    recorder = spawn("record", "--out", str(folder / "rec"), "--connect", router)
    recorder.proc.wait(30)
    assert recorder.proc.returncode == 1
    said = recorder.output()
    assert f"forkfleet record: cannot write recordings to {folder / 'rec'}: Read-only file system (EROFS)" in said
    assert "Traceback" not in said


@pytest.mark.timeout(120)
def test_a_full_disk_is_reported_the_written_parts_stay_valid_and_recording_resumes(
    mount: Callable[[str], Path], router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    folder = mount("size=400k")
    out = folder / "rec"
    recorder = spawn("record", "--out", str(out), "--split-duration", "1", "--connect", router)
    recorder.wait_output("recording to")
    health = health_of(zsession)
    stop = threading.Event()
    feeder = threading.Thread(target=poses, args=(zsession, stop), daemon=True)
    feeder.start()
    try:
        wait_for(lambda: bool(lines(recorder, "No space left on device")), 60, "the full disk reported")
        wait_for(lambda: "recorder" in health and health["recorder"].counters.get("disk_fault") == 1, 5, "health")
        assert recorder.proc.poll() is None, "the recorder kept running"
        # The disk fills in a message's write or in the finish of a part (every second here): either way one line.
        faults = lines(recorder, "recorder: cannot ")
        assert len(faults) == 1, f"one line for the fault, not one per message: {faults}"
        assert "No space left on device" in faults[0]
        wait_for(lambda: health["recorder"].counters.get("dropped", 0) > 100, 10, "messages counted as dropped")
        closed = sorted(out.glob("*.mcap"))[:-1]
        # Room again: the recorder starts a new part by itself.
        subprocess.run(["mount", "-o", "remount,size=20m", str(folder)], check=True)
        wait_for(lambda: bool(lines(recorder, "recording again")), 10, "recording resumed")
    finally:
        stop.set()
        feeder.join(5)
    assert recorder.stop(signal.SIGTERM) == 0
    assert closed, "parts closed before the disk filled"
    report = ReadReport()
    records = list(read_files(closed, report))
    assert records and not report.damage and not report.truncated, report.describe()
    everything = ReadReport()
    list(read_files(sorted(out.glob("*.mcap")), everything))
    assert not everything.damage, everything.describe()  # the abandoned part is cut short, not damaged


@pytest.mark.timeout(90)
def test_the_folder_removed_is_reported_and_recording_goes_on_in_a_new_one(
    tmp_path: Path, router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    out = tmp_path / "rec"
    recorder = spawn("record", "--out", str(out), "--connect", router)
    recorder.wait_output("recording to")
    stop = threading.Event()
    feeder = threading.Thread(target=poses, args=(zsession, stop, 100.0), daemon=True)
    feeder.start()
    try:
        wait_for(lambda: any(out.glob("*.mcap")) and next(out.glob("*.mcap")).stat().st_size > 2000, 10, "data")
        shutil.rmtree(out)
        wait_for(lambda: bool(lines(recorder, "was removed")), 10, "the removal reported")
        wait_for(lambda: bool(lines(recorder, "recording again")), 10, "a new part")
        wait_for(lambda: any(out.glob("*.mcap")), 5, "the new part in a new folder")
    finally:
        stop.set()
        feeder.join(5)
    assert recorder.stop(signal.SIGTERM) == 0
    report = ReadReport()
    assert list(read_files(sorted(out.glob("*.mcap")), report)) and not report.damage


@pytest.mark.timeout(150)
def test_up_gives_up_a_recorder_that_cannot_write_and_says_why(
    mount: Callable[[str], Path], tmp_path: Path, spawn: Callable[..., Process]
) -> None:
    from services.common.zenoh_config import free_port

    folder = mount("ro,size=1m")
    router = f"tcp/127.0.0.1:{free_port()}"
    up = spawn("up", "--vehicles", "1", "--router", router, "--record", str(folder / "rec"), "--logs", str(tmp_path))
    up.wait_output("not restarting it", timeout=120)
    assert "recorder failed 5 times within 10 s of starting" in up.output()
    assert "Read-only file system" in up.output()
    up.wait_output("kept failing at start", timeout=20)
    assert up.proc.wait(30) == 1
