"""The replay as a person sees it: every view of the saved blueprint resolves, by Rerun's own path rules, to the
entities it is meant to show; an idle truck logs no events; and the web viewer, in headless Chromium, draws the
plots and both trucks on the map."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.rrd_view import View, entities, resolve, shown, views
from tools import cli
from tools.bench.idle import cpu_seconds
from tools.replay import webshot
from tools.replay.view.collect import Rows, Truck
from tools.replay.view.events import truck_events

TRUCKS = ("forklift-1", "forklift-2")


@pytest.fixture(scope="module")
def rrd(stack_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("view") / "run.rrd"
    assert cli.main(["replay", *map(str, sorted(stack_recording.glob("*.mcap"))), "--save", str(out)]) == 0
    return out


def test_the_checker_applies_rerun_rules() -> None:
    known = {"/fleet/forklift-1/cmd/v": {"Scalars"}, "/fleet/forklift-1/state/rho": {"Scalars"}}
    assert resolve(View("TimeSeries", "old", "/fleet", ["/fleet/**/cmd/**"]), known) == set()
    assert resolve(View("TimeSeries", "x", "/fleet", ["$origin/**", "- /fleet/forklift-1/cmd/**"]), known) == {
        "/fleet/forklift-1/state/rho"
    }


@pytest.mark.timeout(240)
def test_every_view_shows_what_it_is_meant_to(rrd: Path) -> None:
    known = entities(rrd)
    layout = views(rrd)
    empty = [v.name for v in layout if not shown(v, known)]
    assert not empty, f"views that match no entity they can draw: {empty}"
    by_name = {v.name: v for v in layout}
    map_view = next(v for v in layout if v.kind == "3D")
    for vehicle in TRUCKS:
        base = f"/fleet/{vehicle}"
        drawn = shown(map_view, known)
        assert {f"{base}/pose", f"{base}/pose/body", f"{base}/pose/wheel/tyre", f"{base}/path", f"{base}/goal"} <= drawn
        assert f"{base}/truth" in drawn
        assert {f"{base}/state/rho", f"{base}/state/limits/eps_p", f"{base}/state/limits/tolerance_position"} <= shown(
            by_name[f"{vehicle}: ρ [m]"], known
        )
        assert {f"{base}/cmd/v", f"{base}/feedback/v"} <= shown(
            by_name[f"{vehicle}: v [m/s]: commanded, measured"], known
        )
        assert {f"{base}/mode", f"{base}/plc"} <= shown(by_name[f"{vehicle}: mode and PLC"], known)
        assert f"{base}/events" in shown(by_name["events"], known)
        assert f"{base}/health/controller/rejected" in shown(by_name["rejected inputs (every service)"], known)


def test_an_idle_truck_logs_no_events() -> None:
    """A minute of an idle truck: the controller says "idle" at every pose, the PLC waits, nothing changes."""
    n = 600
    times = np.arange(n, dtype=np.int64) * 100_000_000
    state = Rows(times, [{"mode": "stopped", "reason": "idle"} for _ in range(n)])
    feedback = Rows(times, [{"faults": [], "setpoint_reason": "no_command"} for _ in range(n)])
    truck = Truck("forklift-3", 0, {"state": state, "feedback": feedback})
    assert truck_events(truck) == []
    # A goal then: its steps and its mode changes are events, and only those.
    state.rows[300] = {"mode": "global", "reason": ""}
    state.rows[301:400] = [{"mode": "global", "reason": ""}] * 99
    texts = [e[1] for e in truck_events(truck)]
    assert texts == ["forklift-3: mode stopped → global", "forklift-3: idle (mode stopped)"]


@pytest.mark.timeout(120)
def test_replay_serve_web_serves_the_recording_and_then_idles(stack_recording: Path) -> None:
    """`forkfleet replay --serve-web` answers on both its ports and, once the recording is in, uses next to no
    CPU (the server given the file on its command line would keep a core busy for as long as it ran)."""
    web, grpc = webshot.free_port(), webshot.free_port()
    replay = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "replay", *map(str, sorted(stack_recording.glob("*.mcap"))),
         "--serve-web", "--web-port", str(web), "--grpc-port", str(grpc)],
        stdout=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        assert replay.stdout is not None
        lines = [replay.stdout.readline() for _ in range(2)]
        assert lines[-1].startswith(f"open http://127.0.0.1:{web}/?url="), lines
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        time.sleep(1.0)
        before = cpu_seconds(replay.pid, children=True)
        time.sleep(3.0)
        spent = cpu_seconds(replay.pid, children=True) - before
        assert spent < 1.0, f"the idle web viewer's server used {spent:.2f} s of CPU in 3 s"
    finally:
        os.killpg(replay.pid, signal.SIGINT)
        replay.wait(20)
        if replay.stdout is not None:
            replay.stdout.close()


@pytest.fixture
def web_viewer(rrd: Path) -> Iterator[str]:
    with webshot.served(rrd) as url:
        yield url


def _share(pixels: np.ndarray, test: np.ndarray) -> float:
    return float(test.sum()) / max(1, pixels.shape[0] * pixels.shape[1])


@pytest.mark.timeout(180)
@pytest.mark.skipif(webshot.unavailable() is not None, reason=str(webshot.unavailable()))
def test_the_web_viewer_draws_the_plots_and_both_trucks(web_viewer: str, tmp_path: Path) -> None:
    from PIL import Image

    shot = tmp_path / "viewer.png"
    problems = webshot.photograph(
        web_viewer, shot, lambda png: _missing(np.asarray(Image.open(png).convert("RGB")).astype(int))
    )
    assert not problems, f"{problems} (screenshot: {shot})"


def _missing(image: np.ndarray) -> list[str]:
    """What the screenshot lacks: each truck on the map (blue, orange), lines on the first plots."""
    height, width, _ = image.shape
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    left, right = slice(0, width // 2), slice(width // 2, width)
    blue = (b > r + 80) & (b > g + 30)
    orange = (r > 180) & (g > 90) & (g < 190) & (b < 100)
    body, plots = slice(60, height - 60), slice(80, height // 2)
    checks = {
        "forklift-1 (blue) on the map": _share(image[body, left], blue[body, left]) > 0.003,
        "forklift-2 (orange) on the map": _share(image[body, left], orange[body, left]) > 0.003,
        "lines on the plots": _share(image[plots, right], blue[plots, right]) > 0.001,
        "a measured signal on the plots": _share(image[plots, right], orange[plots, right]) > 0.0005,
    }
    return [what for what, seen in checks.items() if not seen]
