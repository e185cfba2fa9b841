"""``forkfleet bench replay``: MCAP → .rrd conversion against the mcap streaming reader alone and against a
per-message ``rr.log`` conversion, on the same file in the same run; and a one-hour, 10-truck recording.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from schemas import ActuatorFeedback, ControllerState, DriveCommand, Pose2D
from services.recorder.writer import RecordingWriter
from tools.bench.report import BenchReport, Figure
from tools.replay.main import convert

RATES = {"pose": 10, "truth": 10, "cmd": 10, "state": 10, "feedback": 20}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--replay-seconds", type=float, default=120.0, help="recorded seconds in the comparison file")
    parser.add_argument("--replay-hour-trucks", type=int, default=10, help="trucks in the one-hour recording")
    parser.add_argument("--replay-hour-seconds", type=float, default=3600.0, help="length of the long recording")


def synthesize(path: Path, trucks: int, seconds: float) -> int:
    """A recording with every truck's topics at their rates (payloads as the services write them)."""
    count = 0
    with path.open("wb") as stream:
        writer = RecordingWriter(stream, validate=False)
        t0 = 1_800_000_000_000_000_000
        for step in range(int(seconds * 20)):
            t = t0 + step * 50_000_000
            for truck in range(trucks):
                v = f"truck-{truck}"
                x, y, theta = truck + step * 1e-3, 2.0 + 0.1 * truck, (step % 600) / 100 - 3.0
                for name, hz in RATES.items():
                    if step % (20 // hz):
                        continue
                    if name in ("pose", "truth"):
                        data = Pose2D(
                            stamp=t,
                            x=x,
                            y=y,
                            theta=theta,
                            quality=90,
                            reflectors=6,
                            source="sim" if name == "truth" else "nav200",
                        ).to_json()
                    elif name == "cmd":
                        data = DriveCommand(
                            stamp=t, vehicle=v, epoch=1, seq=step + 1, v=0.5, delta=0.1, mode="global", pose_stamp=t
                        ).to_json()
                    elif name == "state":
                        data = ControllerState(
                            stamp=t,
                            vehicle=v,
                            rho=1.0,
                            phi=0.1,
                            alpha=0.1,
                            theta_e=0.1,
                            V_g=1.0,
                            V_l=1.0,
                            v=0.5,
                            delta=0.1,
                            mode="global",
                            reason="global → local: entered Ω_l" if step == 100 else "",
                        ).to_json()
                    else:
                        data = ActuatorFeedback(stamp=t, vehicle=v, v=0.5, delta=0.1).to_json()
                    writer.write(f"fleet/{v}/{name}", data, log_time=t + 1000)
                    count += 1
            if step % 20 == 0:
                writer.flush()
        writer.finish()
    return count


def library_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, payload) of every message, by the mcap library's own streaming reader: the baselines
    do not use forkfleet's reader, so they stay put when it changes."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    with path.open("rb") as stream:
        for record in StreamReader(stream).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                yield topics[record.channel_id], record.log_time, record.data


def reader_rate(path: Path) -> float:
    begin = time.perf_counter()
    count = sum(1 for _ in library_messages(path))
    return count / (time.perf_counter() - begin)


def convert_rate(path: Path, out: Path) -> tuple[float, float]:
    import rerun as rr

    recording = rr.RecordingStream("forkfleet-bench", recording_id=path.stem)
    begin = time.perf_counter()
    report, _ = convert([path], recording, save=out)
    recording.flush()
    recording.disconnect()
    elapsed = time.perf_counter() - begin
    return report.messages / elapsed, elapsed


def floor_rate(path: Path, out: Path) -> float:
    """The simplest conversion doing the same I/O: the fast reader, one JSON parse per topic, and every number of
    every message sent to Rerun with one ``send_columns`` per topic (no layout, no geometry, no events)."""
    import numpy as np
    import pydantic_core
    import rerun as rr

    from tools.replay.fast import read_grouped
    from tools.replay.read import ReadReport
    from tools.replay.view.collect import gc_paused

    recording = rr.RecordingStream("forkfleet-bench-floor")
    begin = time.perf_counter()
    count = 0
    with gc_paused():
        recording.save(out)
        for topic, group in read_grouped([path], ReadReport()).items():
            rows = pydantic_core.from_json(b"[" + b",".join(group.data) + b"]")
            names = [k for k, v in rows[0].items() if type(v) in (int, float) and k not in ("stamp", "version")]
            values = np.array([[row[k] for k in names] for row in rows], dtype=np.float64)
            times = np.asarray(group.log_time, dtype=np.int64).astype("datetime64[ns]")
            rr.send_columns(
                "/" + topic,
                indexes=[rr.TimeColumn("wall_time", timestamp=times)],
                columns=rr.Scalars.columns(scalars=values),
                recording=recording,
            )
            count += len(rows)
        recording.flush()
        recording.disconnect()
    return count / (time.perf_counter() - begin)


def per_message_rate(path: Path, out: Path) -> float:
    """The naive conversion: one ``rr.log`` per message."""
    import rerun as rr

    recording = rr.RecordingStream("forkfleet-bench-naive")
    recording.save(out)
    count = 0
    begin = time.perf_counter()
    for topic, log_time, payload in library_messages(path):
        data = json.loads(payload)
        recording.set_time("log_time", timestamp=log_time * 1e-9)
        entity = "/" + topic
        if "x" in data:
            rr.log(entity, rr.Points2D([[data["x"], data["y"]]]), recording=recording)
        else:
            for name in ("v", "delta", "rho"):
                if name in data:
                    rr.log(f"{entity}/{name}", rr.Scalars(data[name]), recording=recording)
        count += 1
    recording.flush()
    recording.disconnect()
    return count / (time.perf_counter() - begin)


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("replay")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        small = folder / "compare.mcap"
        messages = synthesize(small, 10, args.replay_seconds)
        # Interleaved, best of three each: the machine is shared, and the best run is the least disturbed one.
        readers, rates, naives, floors = [], [], [], []
        for attempt in range(3):
            readers.append(reader_rate(small))
            rates.append(convert_rate(small, folder / f"compare-{attempt}.rrd")[0])
            floors.append(floor_rate(small, folder / f"floor-{attempt}.rrd"))
            naives.append(per_message_rate(small, folder / f"naive-{attempt}.rrd"))
        baseline, rate, naive, floor = max(readers), max(rates), max(naives), max(floors)
        report.figures["convert_vs_reader"] = Figure(
            rate,
            "msg/s",
            baseline="mcap streaming reader alone",
            baseline_value=baseline,
            target="ratio >= 0.8",
            met=rate / baseline >= 0.8,
        )
        report.figures["floor_vs_reader"] = Figure(
            floor,
            "msg/s",
            baseline="mcap streaming reader alone",
            baseline_value=baseline,
            target=None,
            met=None,
        )
        report.figures["convert_vs_per_message_log"] = Figure(
            rate,
            "msg/s",
            baseline="per-message rr.log",
            baseline_value=naive,
            target="ratio >= 20",
            met=rate / naive >= 20,
        )
        hour = folder / "hour.mcap"
        hour_messages = synthesize(hour, args.replay_hour_trucks, args.replay_hour_seconds)
        _, elapsed = convert_rate(hour, folder / "hour.rrd")
        report.figures["hour_10_trucks_convert_time"] = Figure(
            elapsed, "s", target="< 60 s", met=elapsed < 60.0 and args.replay_hour_seconds >= 3600
        )
        report.notes.append(
            "best of 3 interleaved runs each; all runs (msg/s): reader "
            + ", ".join(f"{v:.0f}" for v in readers)
            + "; conversion "
            + ", ".join(f"{v:.0f}" for v in rates)
            + "; floor (read, parse, every number in one column per topic) "
            + ", ".join(f"{v:.0f}" for v in floors)
            + "; per-message rr.log "
            + ", ".join(f"{v:.0f}" for v in naives)
        )
        report.notes.append(
            f"comparison file: {messages} messages (10 trucks, {args.replay_seconds:g} s); "
            f"long file: {hour_messages} messages ({args.replay_hour_trucks} trucks, "
            f"{args.replay_hour_seconds:g} s, {hour.stat().st_size / 1e6:.0f} MB)"
        )
    return report
