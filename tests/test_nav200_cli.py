"""``forkfleet nav200 decode | probe | emulate`` and ``forkfleet localisation`` argument errors."""

from __future__ import annotations

import json
import math
from collections.abc import Callable

import pytest

from tests.conftest import Process, free_port
from tools import cli


def test_decode_prints_one_object_per_telegram(capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(
        [
            "nav200",
            "decode",
            "02 11 50 50 C7 CF FF FF 85 1A 00 00 00 40 55 04 95",
            "02055341 15",
            "02 09 50 45 50 04 07 0B 46",
        ]
    )
    out = capsys.readouterr().out.splitlines()
    assert code == 0 and len(out) == 3
    position, ack, error = (json.loads(line) for line in out)
    assert position["kind"] == "position" and position["x"] == -12.345 and position["y"] == 6.789
    assert position["theta"] == pytest.approx(math.pi / 2) and position["quality"] == 85
    assert position["reflectors"] == 4
    assert ack == {"mode": "S", "function": "A", "kind": "ack"}
    assert error["kind"] == "error" and error["failed_function"] == "P" and error["error_code"] == 11
    assert error["text"] == "spurious distance / positioning: communication error"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("02 05 53 41 16", "bad BCC"),
        ("zz", "is not hex"),
        ("02 05 53", "incomplete"),
        ("FF 02 05 53 41 15", "bytes before"),
    ],
)
def test_decode_refuses_bad_telegrams(capsys: pytest.CaptureFixture[str], text: str, reason: str) -> None:
    assert cli.main(["nav200", "decode", text]) == 1
    assert reason in capsys.readouterr().err


def test_probe_against_the_emulate_command(spawn: Callable[..., Process], capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    emulator = spawn("nav200", "emulate", "--listen", f"127.0.0.1:{port}", "--pose=4,5,90deg", "--seed", "2")
    emulator.wait_output("NAV200 emulator on socket://")
    code = cli.main(["nav200", "probe", "--port", f"socket://127.0.0.1:{port}", "--count", "3", "--interval", "0"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 0 and lines[0].endswith("positioning mode")
    poses = [json.loads(line) for line in lines[1:]]
    assert len(poses) == 3
    assert all(abs(p["x"] - 4.0) < 0.05 and abs(p["theta"] - math.pi / 2) < 0.01 for p in poses)


def test_probe_reports_a_missing_port(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["nav200", "probe", "--port", f"socket://127.0.0.1:{free_port()}", "--count", "1"]) == 1
    assert "serial port socket://" in capsys.readouterr().err


def test_localisation_refuses_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["localisation", "--vehicle", "Bad Id", "--port", "loop://"]) == 2
    assert "invalid vehicle id" in capsys.readouterr().err
    assert cli.main(["localisation", "--vehicle", "f-1", "--port", "loop://", "--min-quality", "120"]) == 2
    assert "--min-quality must be within 0–100" in capsys.readouterr().err
