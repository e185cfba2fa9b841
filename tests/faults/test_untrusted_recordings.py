"""Recordings that cannot be trusted: bit flips, truncations and crafted records fed to the readers of replay,
report and what-if. Nothing may raise; what can be trusted is read; the damage is named by file and offset."""

from __future__ import annotations

import io
import json
import random
import struct
import zlib
from pathlib import Path

import pytest
import zstandard

from schemas import ActuatorFeedback, ControllerState, DriveCommand, GoalStatus, Pose2D
from services.recorder.writer import RecordingWriter
from tools import cli
from tools.replay.fast import Groups, read_stream_grouped
from tools.replay.frames import CHUNK_DATA, MAGIC, Framer, decompress_chunk, inner_records
from tools.replay.read import ReadReport, read_buffer
from tools.replay.view import collect

VEHICLES = ("forklift-1", "forklift-2")
T0 = 1_800_000_000_000_000_000


def status(v: str, state: str, stamp: int, **fields: object) -> tuple[str, bytes]:
    message = GoalStatus(stamp=stamp, vehicle=v, goal_id="g1", state=state, **fields)  # type: ignore[arg-type]
    return f"fleet/{v}/goal/status", message.to_json()


def step(v: str, k: int) -> list[tuple[str, bytes]]:
    """One control period of one truck: pose, truth, command, state, feedback."""
    t, x = T0 + k * 100_000_000, -2.0 + k * 0.015
    pose = Pose2D(stamp=t, x=x, y=0.1, theta=0.0, quality=90, reflectors=6, source="nav200")
    truth = pose.model_copy(update={"quality": 100, "reflectors": 0, "source": "truth"})
    cmd = DriveCommand(stamp=t, vehicle=v, epoch=1, seq=k + 1, v=0.15, delta=0.01, mode="global", pose_stamp=t)
    state = ControllerState(
        stamp=t, vehicle=v, rho=abs(x), phi=0.0, alpha=0.0, theta_e=0.0, V_g=0.1, V_l=0.0, v=0.15, delta=0.01,
        mode="global", goal_id="g1", reason="global → local: entered Ω_l" if k == 60 else "",
    )  # fmt: skip
    feedback = ActuatorFeedback(stamp=t, vehicle=v, v=0.15, delta=0.01)
    return [
        (f"fleet/{v}/{name}", message.to_json())
        for name, message in (("pose", pose), ("truth", truth), ("cmd", cmd), ("state", state), ("feedback", feedback))
    ]


def messages(steps: int = 120) -> list[tuple[str, bytes]]:
    """A short, plausible run of two trucks: poses, commands, states, feedback and one goal each."""
    goal = {"goal_x": 0.0, "goal_y": 0.0, "goal_theta": 0.0, "tolerance_position": 0.05, "tolerance_heading": 0.02}
    out = [status(v, "active", T0, accepted_at=T0, started_at=T0, **goal) for v in VEHICLES]
    out += [row for k in range(steps) for v in VEHICLES for row in step(v, k)]
    end = T0 + steps * 100_000_000
    out += [
        status(v, "succeeded", end, reason="within tolerance", error_position=0.01, error_heading=0.001)
        for v in VEHICLES
    ]
    return out


def recording(rows: list[tuple[str, bytes]], chunk_size: int = 8192, validate: bool = True) -> bytes:
    buffer = io.BytesIO()
    writer = RecordingWriter(buffer, chunk_size=chunk_size, validate=validate)
    writer.metadata("forkfleet.test", {"k": "v"})
    for i, (key, payload) in enumerate(rows):
        writer.write(key, payload, T0 + i)
    writer.finish()
    return buffer.getvalue()


ROWS = messages()
GOOD = recording(ROWS)
ORIGINAL = {(key, payload) for key, payload in ROWS}


def most_messages_in_a_chunk(data: bytes) -> int:
    counts = [
        sum(1 for op, _ in inner_records(body, 0, "", []) if op == 0x05)
        for opcode, body, _ in Framer(data, "").units()
        if opcode == CHUNK_DATA
    ]
    return max(counts)


PER_CHUNK = most_messages_in_a_chunk(GOOD)


def read_everything(data: bytes, name: str = "fuzz.mcap") -> tuple[ReadReport, list[tuple[str, bytes]], Groups]:
    """Both readers (report/what-if's and replay's) and replay's collection, on the same bytes."""
    report = ReadReport()
    records = [(r.topic, r.data) for r in read_buffer(data, report, name)]
    groups: Groups = {}
    fast = ReadReport()
    read_stream_grouped(io.BytesIO(data), groups, fast, name)
    collect(groups, report=fast)
    assert fast.messages == report.messages, "the two readers disagree on what can be trusted"
    return report, records, groups


def test_an_intact_recording_reads_whole() -> None:
    report, records, _ = read_everything(GOOD)
    assert records == ROWS and not report.damage and not report.truncated
    assert len(ROWS) > 10 * PER_CHUNK, "several chunks, so damage can hit one and spare the others"


@pytest.mark.parametrize("seed", range(300))
def test_bit_flips_lose_at_most_the_chunks_they_hit(seed: int) -> None:
    rng = random.Random(seed)
    data = bytearray(GOOD)
    flips = rng.randint(1, 4)
    for _ in range(flips):
        position = rng.randrange(len(data))
        data[position] ^= 1 << rng.randrange(8)
    report, records, _ = read_everything(bytes(data))
    assert set(records) <= ORIGINAL, "a damaged chunk's CRC let garbage through"
    assert len(records) >= len(ROWS) - flips * PER_CHUNK
    assert all(d.file == "fuzz.mcap" and 0 <= d.offset <= len(data) for d in report.damage)


@pytest.mark.parametrize("seed", range(150))
def test_overwritten_or_missing_spans_never_raise_or_let_garbage_through(seed: int) -> None:
    rng = random.Random(10_000 + seed)
    data = bytearray(GOOD)
    at = rng.randrange(len(data))
    if seed % 2:
        span = rng.randint(1, 300)
        data[at : at + span] = bytes(rng.randrange(256) for _ in range(span))
    else:
        del data[at : at + rng.randint(1, 2000)]
    report, records, _ = read_everything(bytes(data))
    assert set(records) <= ORIGINAL
    assert report.damage or report.truncated or len(records) == len(ROWS)


@pytest.mark.parametrize("seed", range(100))
def test_a_truncated_recording_keeps_everything_before_the_cut(seed: int) -> None:
    cut = random.Random(seed).randrange(len(GOOD))
    report, records, _ = read_everything(GOOD[:cut])
    assert records == ROWS[: len(records)], "what is kept is a prefix, in order"
    assert report.truncated or len(records) == len(ROWS) or cut < len(MAGIC)


def chunk_record(records: bytes, declared: int | None = None, crc: int | None = None, compress: bool = True) -> bytes:
    data = zstandard.ZstdCompressor().compress(records) if compress else records
    name = b"zstd" if compress else b""
    body = struct.pack(
        "<QQQII", 0, 1, len(records) if declared is None else declared,
        zlib.crc32(records) if crc is None else crc, len(name),
    ) + name + struct.pack("<Q", len(data)) + data  # fmt: skip
    return struct.pack("<BQ", 0x06, len(body)) + body


def test_a_small_chunk_declaring_gigabytes_is_refused_without_allocating_them() -> None:
    """A 98 KB zstd chunk that declares 3 GB decompressed (as found) must not be decompressed at all."""
    bomb = zstandard.ZstdCompressor(write_content_size=True).compress(b"\x00" * 50_000_000)
    body = struct.pack("<QQQII", 0, 1, 3_000_000_000, 0, 4) + b"zstd" + struct.pack("<Q", len(bomb)) + bomb
    record = struct.pack("<BQ", 0x06, len(body)) + body
    crafted = GOOD[: len(MAGIC)] + record + GOOD[len(MAGIC) :]
    with pytest.raises(ValueError, match="declares 3000000000 bytes"):
        decompress_chunk(body)
    # One that lies the other way: it declares 1 KB and its frame holds 50 MB.
    liar = struct.pack("<QQQII", 0, 1, 1024, 0, 4) + b"zstd" + struct.pack("<Q", len(bomb)) + bomb
    with pytest.raises(ValueError, match="zstd frame declares"):
        decompress_chunk(liar)
    report, records, _ = read_everything(crafted)
    assert records == ROWS and len(report.damage) == 1 and "declares 3000000000" in str(report.damage[0])
    assert report.damage[0].offset == len(MAGIC)


def test_a_chunk_whose_crc_does_not_match_is_skipped_and_the_rest_read() -> None:
    inner = struct.pack("<BQ", 0x05, 22 + 5) + struct.pack("<HIQQ", 1, 0, 0, 0) + b"hello"
    crafted = GOOD[: len(MAGIC)] + chunk_record(inner, crc=12345) + GOOD[len(MAGIC) :]
    report, records, _ = read_everything(crafted)
    assert records == ROWS and [d.what for d in report.damage] == ["chunk CRC mismatch: chunk skipped"]


def crafted_payloads() -> list[tuple[str, bytes]]:
    """Payloads of the right topics that are not valid messages: wrong types, missing fields, non-UTF-8,
    deep nesting, huge numbers, a non-object."""
    v = "forklift-1"
    bad = [
        (f"fleet/{v}/pose", b'{"stamp": 1, "x": "abc", "y": 0, "theta": 0}'),
        (f"fleet/{v}/pose", b'{"stamp": "soon", "x": 1.0, "y": 0.0, "theta": 0.0}'),
        (f"fleet/{v}/pose", b"\xff\xfe\x00garbage"),
        (f"fleet/{v}/pose", b"[" * 100_000 + b"]" * 100_000),
        (f"fleet/{v}/pose", b'{"stamp": 1, "x": 1e999, "y": 0, "theta": 0}'),
        (f"fleet/{v}/pose", b"42"),
        (f"fleet/{v}/state", b'{"stamp": 5, "rho": "far", "alpha": null, "reason": {"a": 1}}'),
        (f"fleet/{v}/cmd", b'{"stamp": 5, "v": [1, 2], "delta": {}}'),
        (f"fleet/{v}/feedback", b'{"stamp": 5, "delta": "left", "faults": 7}'),
        (
            f"fleet/{v}/goal/status",
            b'{"stamp": 9, "vehicle": "forklift-1", "goal_id": "g1", "state": "active",'
            b' "goal_x": "here", "goal_y": null, "goal_theta": 0}',
        ),
        (f"fleet/{v}/goal/status", b'{"stamp": 10, "goal_id": "g1", "state": "succeeded", "error_position": "x"}'),
        (f"fleet/{v}/estop", b'{"stamp": 3, "engaged": "maybe", "source": 1}'),
    ]
    return ROWS[:200] + bad + ROWS[200:]


def test_crafted_payloads_are_skipped_and_counted_by_every_reader(tmp_path: Path) -> None:
    data = recording(crafted_payloads(), validate=False)  # written as a hostile tool would, unflagged
    _, records, groups = read_everything(data)
    assert len(records) == len(ROWS) + 12
    fast = ReadReport()
    fleet = collect(groups, report=fast)
    assert fast.unusable >= 10
    poses = fleet.trucks["forklift-1"].topics["pose"]
    assert len(poses) == len([r for r in ROWS if r[0] == "fleet/forklift-1/pose"])


@pytest.mark.parametrize("case", ["flips", "truncated", "crafted", "not-mcap", "empty"])
def test_replay_report_and_what_if_run_to_the_end_on_untrusted_files(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if case == "flips":
        data = bytearray(GOOD)
        rng = random.Random(7)
        for _ in range(6):
            data[rng.randrange(len(data))] ^= 0xFF
        content = bytes(data)
    elif case == "truncated":
        content = GOOD[: len(GOOD) * 2 // 3]
    elif case == "crafted":
        content = recording(crafted_payloads(), validate=False)
    elif case == "not-mcap":
        content = json.dumps({"not": "an mcap file"}).encode() * 100
    else:
        content = b""
    path = tmp_path / f"{case}.mcap"
    path.write_bytes(content)
    replay = cli.main(["replay", str(path), "--save", str(tmp_path / "out.rrd")])
    report = cli.main(["report", str(path), "--out", str(tmp_path / "report")])
    whatif = cli.main(["what-if", str(path), "--vehicle", "forklift-1", "--save", str(tmp_path / "w.rrd")])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    if case in ("flips", "truncated", "crafted"):
        assert replay == 0 and report == 0 and whatif == 0, err
    else:
        assert replay == 1 and report == 1 and whatif == 1, err
        assert "nothing to replay" in err and "no goals in the recording" in err
    if case in ("flips", "not-mcap"):
        assert f"{path} at byte " in err, "the damage is named by file and offset"
