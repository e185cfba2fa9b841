"""Rerun's web viewer serving a saved recording, on an address the caller chooses.

Given the file on its command line, ``rerun --serve-web FILE.rrd`` (0.41) keeps one of its threads busy for as long
as it runs once the file is read: a whole core, with or without a viewer connected (measured). Started empty it
idles, and a recording sent to it over gRPC leaves it idle. So the server starts empty, and the file is sent to it
as soon as its ports answer.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path


def viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """The address that opens the web viewer on this recording (the viewer's own address shows its welcome
    screen; the recording is named in ``?url=``)."""
    return f"http://{host}:{web_port}/?url={urllib.parse.quote(data_url(host, grpc_port), safe='')}"


def data_url(host: str, grpc_port: int) -> str:
    """The server's gRPC address, where recordings are sent and viewers read them."""
    return f"rerun+http://{host}:{grpc_port}/proxy"


def _answers(host: str, port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex((host, port)) == 0


def start(
    rrd: Path, host: str, web_port: int, grpc_port: int, wait: float = 20.0, own_session: bool = False
) -> subprocess.Popen[bytes]:
    """The web viewer's server on ``host``, holding ``rrd``; raises ``RuntimeError`` if it does not answer within
    ``wait`` seconds. ``python -m rerun`` runs the viewer binary as its child: with ``own_session`` both are stopped
    together by ``os.killpg(server.pid, ...)``; without, a terminal's Ctrl-C reaches them."""
    import rerun as rr

    server = subprocess.Popen(
        [sys.executable, "-m", "rerun", "--serve-web", "--bind", host, "--port", str(grpc_port),
         "--web-viewer-port", str(web_port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=own_session,
    )  # fmt: skip
    deadline = time.monotonic() + wait
    while not (_answers(host, web_port) and _answers(host, grpc_port)):
        if server.poll() is not None or time.monotonic() > deadline:
            server.terminate()
            server.wait(10)
            raise RuntimeError(f"rerun's web viewer did not start on {host}:{web_port} and {host}:{grpc_port}")
        time.sleep(0.1)
    sender = rr.RecordingStream("forkfleet-serve")
    sender.connect_grpc(data_url(host, grpc_port))
    sender.log_file_from_path(rrd)
    sender.flush()
    sender.disconnect()
    return server
