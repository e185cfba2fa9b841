"""An ``.rrd`` as a person sees it: served by Rerun's web viewer on loopback and photographed by headless Chromium
with a software rasteriser (no GPU needed). Used by the view's tests and to make the README's screenshots.

Needs Debian's ``chromium`` and ``chromium-driver`` and the dev extra's ``selenium`` and ``pillow``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from tools.replay import serve

CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
)


def unavailable() -> str | None:
    """Why a screenshot cannot be taken here (``None``: it can)."""
    if shutil.which("chromium") is None or shutil.which("chromedriver") is None:
        return "Debian's chromium and chromium-driver are not installed (.ci/run installs them)"
    try:
        import PIL  # noqa: F401
        import selenium  # noqa: F401
    except ImportError:
        return "selenium and pillow are not installed (the project's dev extra installs them)"
    return None


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextmanager
def served(rrd: Path, wait: float = 20.0) -> Iterator[str]:
    """Rerun's web viewer serving ``rrd`` on loopback, as ``forkfleet replay --serve-web`` does; yields the address
    that opens it."""
    grpc, web = free_port(), free_port()
    server = serve.start(rrd, "127.0.0.1", web, grpc, wait, own_session=True)
    try:
        yield serve.viewer_url("127.0.0.1", web, grpc)
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(10)


def photograph(
    url: str,
    out: Path,
    ready: Callable[[Path], list[str]],
    size: tuple[int, int] = (1600, 1000),
    timeout: float = 120.0,
    settle: float = 4.0,
) -> list[str]:
    """Screenshots of ``url`` into ``out`` every ``settle`` seconds until ``ready(out)`` finds nothing missing
    (or ``timeout``); returns what was still missing (empty: ready). The viewer streams the recording in and the
    software rasteriser draws slowly, hence looking again."""
    from selenium import webdriver
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = shutil.which("chromium") or "chromium"
    for flag in (*CHROMIUM_FLAGS, f"--window-size={size[0]},{size[1]}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver") or "chromedriver"), options=options)
    problems = ["nothing drawn yet"]
    try:
        driver.get(url)
        deadline = time.monotonic() + timeout
        while problems and time.monotonic() < deadline:
            time.sleep(settle)
            try:
                driver.save_screenshot(str(out))
            except TimeoutException:  # chromedriver waits 10 s for a renderer that is still drawing: look again
                problems = ["the renderer did not answer in 10 s"]
                continue
            problems = ready(out)
    finally:
        driver.quit()
    return problems


def unchanged_since_last() -> Callable[[Path], list[str]]:
    """A ``ready`` test for any recording: the picture is the same as the one before (the viewer has drawn all)."""
    last: list[bytes] = []

    def ready(png: Path) -> list[str]:
        from PIL import Image

        pixels = Image.open(png).convert("RGB").tobytes()
        same = bool(last) and last[0] == pixels
        last[:] = [pixels]
        return [] if same else ["still drawing"]

    return ready


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.replay.webshot RUN.rrd OUT.png [WIDTHxHEIGHT]``: a screenshot of the replay view."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m tools.replay.webshot", description=main.__doc__)
    parser.add_argument("rrd", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--size", default="1600x1000", help="window size, WIDTHxHEIGHT")
    args = parser.parse_args(argv)
    why = unavailable()
    if why is not None:
        parser.error(why)
    if not args.rrd.is_file():
        parser.error(f"{args.rrd}: no such file")
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        parser.error(f"--size {args.size}: expected WIDTHxHEIGHT, e.g. 1600x1000")
    with served(args.rrd) as url:
        left = photograph(url, args.out, unchanged_since_last(), size=(width, height), settle=6.0)
    print(f"{args.out}" + (f" (taken while {left[0]})" if left else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
