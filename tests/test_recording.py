"""Recording and replay: the MCAP writer on byte streams, the recorder process (counts, flagging, SIGKILL,
rotation), truncated files, and report / what-if on a real stack run."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from schemas import Pose2D
from services.recorder.writer import INVALID_FLAG, RecordingWriter, stamp_of
from tests.conftest import Process, wait_alive
from tools import cli
from tools.replay.fast import Groups, read_stream_grouped
from tools.replay.read import ReadReport, read_files, read_stream


def pose(i: int) -> bytes:
    return Pose2D(stamp=1_000_000 + i, x=i * 0.1, y=0.0, theta=0.0, quality=90, reflectors=5, source="sim").to_json()


def test_writer_and_reader_round_trip_on_bytesio() -> None:
    buffer = io.BytesIO()
    writer = RecordingWriter(buffer)
    writer.metadata("forkfleet.test", {"answer": 42})
    for i in range(50):
        writer.write("fleet/forklift-1/pose", pose(i), log_time=2_000_000 + i)
    assert writer.write("fleet/forklift-1/pose", b'{"stamp": 77, "x": "not a pose"}', log_time=3_000_000) is False
    writer.write("fleet/forklift-1/unknown/topic", b"raw", log_time=3_000_001)
    counts = writer.counts["fleet/forklift-1/pose"]
    assert (counts.written, counts.invalid) == (51, 1)
    writer.finish()
    buffer.seek(0)
    report = ReadReport()
    records = list(read_stream(buffer, report, "memory"))
    assert [r.data for r in records[:50]] == [pose(i) for i in range(50)]
    assert records[0].publish_time == 1_000_000 and records[0].log_time == 2_000_000
    assert report.invalid == 1 and report.messages == 51 and not report.truncated
    assert report.metadata["forkfleet.test"] == {"answer": "42"}
    buffer.seek(0)
    reader = make_reader(buffer)
    channels = {c.id: c for c in reader.get_summary().channels.values()}  # type: ignore[union-attr]
    flagged = [c for c in channels.values() if c.metadata.get(INVALID_FLAG) == "true"]
    assert len(flagged) == 1 and flagged[0].topic == "fleet/forklift-1/pose" and flagged[0].schema_id == 0
    buffer.seek(0)
    kept = [m for _, c, m in make_reader(buffer).iter_messages() if c.id == flagged[0].id]
    assert [m.data for m in kept] == [b'{"stamp": 77, "x": "not a pose"}']
    assert kept[0].publish_time == 77  # the invalid payload's own stamp, read without validating it
    schemas = reader.get_summary().schemas  # type: ignore[union-attr]
    assert {s.name for s in schemas.values()} == {"forkfleet.Pose2D"}
    assert stamp_of(b'{"schema":"x","stamp":17,"x":1}') == 17 and stamp_of(b"{}") is None


def test_a_truncated_stream_is_read_up_to_its_last_complete_chunk() -> None:
    buffer = io.BytesIO()
    writer = RecordingWriter(buffer, chunk_size=2_000)
    for i in range(400):
        writer.write("fleet/forklift-1/pose", pose(i), log_time=i)
        if i % 50 == 49:
            writer.flush()
    writer.finish()
    data = buffer.getvalue()
    cut = io.BytesIO(data[: len(data) * 2 // 3])
    report = ReadReport()
    records = list(read_stream(cut, report, "cut", size=len(data) * 2 // 3))
    assert report.truncated == ["cut"] and 100 <= len(records) < 400
    assert [r.data for r in records] == [pose(i) for i in range(len(records))]


def test_the_fast_grouped_reader_agrees_with_the_mcap_reader_at_every_cut() -> None:
    """The replay's own record framing (indexes skipped unread) against the mcap library's stream reader: the
    same messages per topic from a whole file and from the file cut anywhere, the same truncation report."""
    buffer = io.BytesIO()
    writer = RecordingWriter(buffer, chunk_size=1_500)
    writer.metadata("forkfleet.test", {"k": "v"})
    for i in range(300):
        writer.write(f"fleet/forklift-{i % 3}/pose", pose(i), log_time=i)
        if i % 40 == 39:
            writer.flush()
    writer.write("fleet/forklift-0/pose", b"not json", log_time=301)  # flagged invalid: skipped by both
    writer.finish()
    data = buffer.getvalue()
    for cut in [len(data), *range(7, len(data), max(1, len(data) // 60))]:
        expected, fast = ReadReport(), ReadReport()
        by_topic: dict[str, list[bytes]] = {}
        for record in read_stream(io.BytesIO(data[:cut]), expected, "f", size=cut):
            by_topic.setdefault(record.topic, []).append(record.data)
        groups: Groups = {}
        read_stream_grouped(io.BytesIO(data[:cut]), groups, fast, "f", size=cut)
        assert {t: g.data for t, g in groups.items() if g.data} == by_topic, cut
        assert (fast.messages, fast.invalid, fast.truncated) == (
            expected.messages,
            expected.invalid,
            expected.truncated,
        )
        assert fast.lost_bytes == expected.lost_bytes, cut
        if cut == len(data):
            assert fast.messages == 300 and fast.invalid == 1 and not fast.truncated
            assert fast.metadata["forkfleet.test"] == {"k": "v"}


def test_the_fast_grouped_reader_reads_an_unchunked_file() -> None:
    from mcap.writer import Writer

    buffer = io.BytesIO()
    writer = Writer(buffer, use_chunking=False)
    writer.start()
    channel = writer.register_channel("fleet/forklift-1/pose", "json", 0)
    for i in range(5):
        writer.add_message(channel, log_time=10 + i, data=pose(i), publish_time=20 + i)
    writer.finish()
    groups: Groups = {}
    report = ReadReport()
    read_stream_grouped(io.BytesIO(buffer.getvalue()), groups, report, "f")
    group = groups["fleet/forklift-1/pose"]
    assert group.data == [pose(i) for i in range(5)] and group.log_time == [10, 11, 12, 13, 14]
    assert report.messages == 5 and not report.truncated


def start_recorder(spawn: Callable[..., Process], router: str, out: Path, *extra: str) -> Process:
    proc = spawn("record", "--out", str(out), "--connect", router, *extra)
    proc.wait_output("recording to")
    return proc


def publish(session: Any, count: int, rate: float, keys: list[str]) -> list[float]:
    """``count`` rounds of one message per key at ``rate`` rounds per second; returns the send times."""
    publishers = [session.declare_publisher(key) for key in keys]
    times = []
    period = 1.0 / rate
    begin = time.monotonic()
    for i in range(count):
        for pub in publishers:
            pub.put(pose(i))
        times.append(time.monotonic())
        delay = begin + (i + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    for pub in publishers:
        pub.undeclare()
    return times


@pytest.mark.timeout(60)
def test_every_message_published_is_in_the_file(
    router: str, zsession: Any, spawn: Callable[..., Process], tmp_path: Path
) -> None:
    recorder = start_recorder(spawn, router, tmp_path)
    wait_alive(zsession, "fleet/_/alive/recorder")
    keys = [f"fleet/forklift-{i}/pose" for i in range(1, 4)]
    publish(zsession, 300, 200.0, keys)
    zsession.put("fleet/forklift-1/cmd", b'{"v": NaN}')
    time.sleep(0.5)
    assert recorder.stop(signal.SIGINT) == 0
    files = sorted(tmp_path.glob("*.mcap"))
    counts: dict[str, int] = {}
    with files[0].open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        metadata = {m.name for m in reader.iter_metadata()}
    for key in keys:
        assert counts[key] == 300, counts
    assert counts["fleet/forklift-1/cmd"] == 1
    assert {"forkfleet.versions", "forkfleet.recorder", "forkfleet.counts"} <= metadata


@pytest.mark.timeout(60)
def test_a_killed_recorder_loses_at_most_about_a_second(
    router: str, zsession: Any, spawn: Callable[..., Process], tmp_path: Path
) -> None:
    recorder = start_recorder(spawn, router, tmp_path)
    wait_alive(zsession, "fleet/_/alive/recorder")
    sent: list[float] = []
    import threading

    thread = threading.Thread(target=lambda: sent.extend(publish(zsession, 800, 200.0, ["fleet/forklift-1/pose"])))
    thread.start()
    time.sleep(3.0)
    recorder.stop(signal.SIGKILL)
    killed = time.monotonic()
    thread.join()
    report = ReadReport()
    records = [r for r in read_files(sorted(tmp_path.glob("*.mcap")), report) if r.topic == "fleet/forklift-1/pose"]
    before_kill = sum(1 for t in sent if t <= killed)
    assert report.truncated, "a killed recorder leaves no summary"
    lost = before_kill - len(records)
    assert lost <= 200 * 1.3, f"lost {lost} messages (~{lost / 200:.2f} s)"
    assert [r.data for r in records] == [pose(i) for i in range(len(records))]


@pytest.mark.timeout(60)
def test_rotated_parts_replay_as_one(
    router: str, zsession: Any, spawn: Callable[..., Process], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recorder = start_recorder(spawn, router, tmp_path, "--split-duration", "1")
    wait_alive(zsession, "fleet/_/alive/recorder")
    publish(zsession, 700, 200.0, ["fleet/forklift-1/pose"])
    time.sleep(0.3)
    assert recorder.stop(signal.SIGTERM) == 0
    parts = sorted(tmp_path.glob("*.mcap"))
    assert len(parts) >= 3
    report = ReadReport()
    records = [r for r in read_files(parts, report) if r.topic == "fleet/forklift-1/pose"]
    assert len(records) == 700 and not report.truncated
    assert [r.data for r in records] == [pose(i) for i in range(700)]
    rrd = tmp_path / "all.rrd"
    assert cli.main(["replay", *map(str, parts), "--save", str(rrd)]) == 0
    assert f"{report.messages} messages from {len(parts)} file(s)" in capsys.readouterr().out
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, check=False
    )
    assert verify.returncode == 0
    printed = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", str(rrd)], capture_output=True, text=True, check=False
    ).stdout
    rows: dict[str, int] = {}
    for line in printed.splitlines():
        if line.startswith("Chunk(") and " - /" in line:  # an entity's rows may span several chunks
            entity = line.rsplit(" - ", 2)[1]
            rows[entity] = rows.get(entity, 0) + int(line.split(" with ")[1].split()[0])
    assert rows["/fleet/forklift-1/pose"] == 700
    assert rows["/fleet/forklift-1/pose/sensor"] == 700 + 1  # + its static style
    assert rows["/fleet/forklift-1/path"] == 1


@pytest.mark.timeout(240)
def test_report_on_a_stack_run(stack_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = sorted(stack_recording.glob("*.mcap"))
    assert cli.main(["report", *map(str, files), "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "report.json").read_text())
    goals = {g["goal_id"]: g for g in data["goals"]}
    assert set(goals) == {"rec-forklift-1", "rec-forklift-2"}
    for goal in goals.values():
        assert goal["state"] == "succeeded"
        assert goal["final_error"]["position"] <= 0.08 and goal["final_error"]["source"] == "truth"
        assert goal["time_to_goal"] > 0 and isinstance(goal["mode_switches"], int)
        assert (tmp_path / goal["plot"]).stat().st_size > 5_000
    assert goals["rec-forklift-1"]["mode_switches"] >= 1, "the hybrid enters Ω_l on its way to the goal ahead"
    table = (tmp_path / "report.md").read_text()
    assert "| forklift-2 | rec-forklift-2 | succeeded" in table
    assert "| tolerance (m, °) |" in table and "(truth) |" in table, "the table states the tolerance and the source"


def test_the_report_figure_is_laid_out_as_the_paper(stack_recording: Path) -> None:
    import matplotlib.pyplot as plt

    from tools.analysis import load
    from tools.report_figure import goal_figure

    rec = load(sorted(stack_recording.glob("*.mcap")))
    run = next(r for r in rec.goals if r.vehicle == "forklift-1")
    fig = goal_figure(rec, run)
    try:
        ax_map, ax_states, ax_v, ax_delta = fig.axes[:4]
        assert (ax_map.get_xlabel(), ax_map.get_ylabel()) == ("X [m]", "Y [m]")
        assert {t.get_text() for t in ax_map.get_legend().get_texts()} >= {"start", "goal"}, "start, goal arrows"
        assert all(ax.get_xlabel() == "t since the goal started [s]" for ax in (ax_states, ax_v, ax_delta))
        legend = {t.get_text() for t in ax_states.get_legend().get_texts()}
        assert {"ρ [m]", "θ_e [rad]", "α [rad]"} <= legend and any(s.startswith("tolerance") for s in legend)
        assert {t.get_text() for t in ax_v.get_legend().get_texts()} == {"commanded", "measured"}
        assert ax_v.get_ylabel() == "v [m/s]" and ax_delta.get_ylabel() == "δ [rad]"
        assert any(patch.get_alpha() for patch in ax_states.patches), "the control mode shaded behind the plot"
    finally:
        plt.close(fig)


@pytest.mark.timeout(240)
def test_what_if_with_the_same_controller_reproduces_the_run_and_a_changed_one_differs(
    stack_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = [str(p) for p in sorted(stack_recording.glob("*.mcap"))]
    capsys.readouterr()
    assert (
        cli.main(
            [
                "what-if",
                *files,
                "--vehicle",
                "forklift-2",
                "--mode",
                "robust",
                "--save",
                str(tmp_path / "same.rrd"),
                "--json",
            ]
        )
        == 0
    )
    same = json.loads(capsys.readouterr().out.split("written:")[0])[0]
    # Reproduced within the noise: the re-simulated truck ends at the goal as the recorded one did (its own
    # success test may need a little longer under the recorded residuals, so the end pose is compared).
    assert same["recorded"]["state"] == "succeeded" and same["recorded"]["final_error"] <= 0.08
    assert same["resimulated"]["final_error"] <= 0.1 and abs(same["resimulated"]["final_heading"]) <= 0.25, same
    assert (
        cli.main(
            [
                "what-if",
                *files,
                "--vehicle",
                "forklift-2",
                "--mode",
                "hybrid",
                "--save",
                str(tmp_path / "hybrid.rrd"),
                "--json",
            ]
        )
        == 0
    )
    changed = json.loads(capsys.readouterr().out.split("written:")[0])[0]
    assert changed["resimulated"]["state"] == "not reached", "the paper's hybrid cannot reverse onto it"
    for rrd in ("same.rrd", "hybrid.rrd"):
        verify = subprocess.run(
            [sys.executable, "-m", "rerun", "rrd", "verify", str(tmp_path / rrd)], capture_output=True, check=False
        )
        assert verify.returncode == 0


@pytest.mark.timeout(120)
def test_a_truncated_stack_recording_replays_up_to_its_last_chunk(
    stack_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    original = sorted(stack_recording.glob("*.mcap"))[0]
    data = original.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert cli.main(["replay", str(cut), "--save", str(tmp_path / "cut.rrd")]) == 0
    out = capsys.readouterr().out
    assert "truncated" in out and "bytes after it lost" in out
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(tmp_path / "cut.rrd")], capture_output=True, check=False
    )
    assert verify.returncode == 0


def test_replay_and_report_argument_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert cli.main(["replay", str(tmp_path / "none.mcap"), "--save", str(tmp_path / "x.rrd")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path / "none.mcap")]) == 2
    with pytest.raises(SystemExit) as info:
        cli.main(["replay", str(tmp_path / "none.mcap")])
    assert info.value.code == 2 and "one of the arguments --save --connect --serve-web" in capsys.readouterr().err
