"""``forkfleet replay``: MCAP recordings into Rerun.

Examples::

    forkfleet replay recordings/*.mcap --save run.rrd
    forkfleet replay run.mcap --connect                          # a running viewer (rerun+http://127.0.0.1:9876/proxy)
    forkfleet replay run.mcap --serve-web                        # headless web viewer on 127.0.0.1
    forkfleet replay run.mcap --vehicle forklift-1 --from 10 --to 60 --save part.rrd
    forkfleet replay recordings/*.mcap --foxglove run-foxglove.mcap   # open in Foxglove

Rotated parts replay as one, in order; the files of several recorders (the fleet's and the trucks' black boxes) as
one recording, each message once, with what each black box added and where the fleet's recording had gaps; a
truncated file is recovered up to its last complete chunk, a damaged part (a chunk whose CRC or size does not check,
a record that does not parse) is skipped with one line naming the file and offset, and the losses are reported.
``--from``/``--to`` are seconds from the first message.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from schemas.keys import check_vehicle
from tools.args import report_missing_files
from tools.replay import serve
from tools.replay.merge import read_merged
from tools.replay.read import ReadReport
from tools.replay.view import blueprint, collect, send
from tools.replay.view.collect import gc_paused


def convert(
    paths: list[Path],
    recording: Any,
    vehicle: str | None = None,
    start: float | None = None,
    end: float | None = None,
    root: str = "fleet",
    save: Path | None = None,
    connect: str | None = None,
) -> tuple[ReadReport, int]:
    """Read, collect, open the sink (``save`` a file or ``connect`` a viewer) with the blueprint the recording
    calls for, and send; returns the read report and the number of rows sent."""
    report = ReadReport()
    with gc_paused():  # nothing here makes reference cycles, and a conversion allocates a great deal
        fleet = collect(read_merged(paths, report, vehicle, root), root=root, start=start, end=end, report=report)
        layout = blueprint(fleet, root)
        if save is not None:
            recording.save(save, default_blueprint=layout)
        elif connect is not None:
            recording.connect_grpc(connect, default_blueprint=layout)
        rows = send(fleet, recording, root)
    return report, rows


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet replay", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap")
    sink = parser.add_mutually_exclusive_group(required=True)
    sink.add_argument("--save", type=Path, metavar="OUT.rrd", help="write an .rrd file")
    sink.add_argument(
        "--connect",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        metavar="URL",
        help="send to a running viewer",
    )
    sink.add_argument("--serve-web", action="store_true", help="serve a web viewer")
    sink.add_argument(
        "--foxglove",
        type=Path,
        metavar="OUT.mcap",
        help="write a copy with Foxglove's frame, scene and pose channels added (for Foxglove's 3-D panel)",
    )
    parser.add_argument("--bind", default="127.0.0.1", help="with --serve-web: address (default loopback)")
    parser.add_argument("--web-port", type=int, default=9090, help="with --serve-web: web viewer port")
    parser.add_argument("--grpc-port", type=int, default=9876, help="with --serve-web: the data's port (gRPC)")
    parser.add_argument("--vehicle", help="only this vehicle's topics")
    parser.add_argument("--from", dest="start", type=float, metavar="T", help="seconds from the first message")
    parser.add_argument("--to", dest="end", type=float, metavar="T", help="seconds from the first message")
    parser.add_argument("--root", default="fleet")
    return parser


def run(args: argparse.Namespace) -> int:
    import rerun as rr

    if report_missing_files("replay", args.files):
        return 2
    if args.vehicle:
        try:
            check_vehicle(args.vehicle)
        except ValueError as error:
            print(f"forkfleet replay: {error}", file=sys.stderr)
            return 2
    if args.start is not None and args.end is not None and args.end < args.start:
        print("forkfleet replay: --to is before --from", file=sys.stderr)
        return 2
    if args.foxglove is not None:
        return _foxglove(args)
    recording = rr.RecordingStream("forkfleet", recording_id=args.files[0].stem)
    target = args.save
    if args.serve_web:
        target = Path(tempfile.mkdtemp(prefix="forkfleet-replay-")) / "replay.rrd"
    started = time.perf_counter()
    report, rows = convert(
        args.files, recording, args.vehicle, args.start, args.end, args.root, save=target, connect=args.connect
    )
    recording.flush()
    recording.disconnect()
    for line in report.damage_lines():
        print(f"forkfleet replay: damaged: {line}", file=sys.stderr)
    for line in report.merge_lines:
        print(f"forkfleet replay: {line}", flush=True)
    print(
        f"{report.describe()}; {rows} rows sent in {time.perf_counter() - started:.1f} s"
        + (f" to {target}" if target is not None else f" to {args.connect}"),
        flush=True,
    )
    if report.messages == 0:
        print("forkfleet replay: nothing to replay", file=sys.stderr)
        return 1
    if args.serve_web:
        return _serve_web(target, args.bind, args.web_port, args.grpc_port)
    return 0


def _serve_web(rrd: Path, bind: str, web_port: int, grpc_port: int) -> int:
    try:
        server = serve.start(rrd, bind, web_port, grpc_port)
    except RuntimeError as error:
        print(f"forkfleet replay: {error} (is a port taken?)", file=sys.stderr)
        return 1
    print(f"open {serve.viewer_url(bind, web_port, grpc_port)} (Ctrl-C to stop)", flush=True)
    try:
        return server.wait()
    except KeyboardInterrupt:  # the terminal's Ctrl-C reached the server too
        return server.wait(10)


def _foxglove(args: argparse.Namespace) -> int:
    from tools.replay.foxglove import export

    started = time.perf_counter()
    try:
        report, added = export(args.files, args.foxglove, args.root)
    except OSError as error:
        print(f"forkfleet replay: cannot write {args.foxglove}: {error.strerror or error}", file=sys.stderr)
        return 1
    for line in report.damage_lines():
        print(f"forkfleet replay: damaged: {line}", file=sys.stderr)
    print(
        f"{report.describe()}; copied with {added} Foxglove messages added in {time.perf_counter() - started:.1f} s "
        f"to {args.foxglove} (layout: docs/foxglove-layout.json)",
        flush=True,
    )
    return 0 if report.messages else 1


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
