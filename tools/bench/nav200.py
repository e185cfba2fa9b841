"""``forkfleet bench nav200``: poll cycle against the wire time, garbage stress, reconnect time.

- Poll cycle: the driver polling the emulator over a real pty, the emulator pacing its replies at 19200 baud
  as the line would; compared with the wire time of request + reply (22 bytes × 11 bits / 19200 ≈ 12.6 ms).
- Garbage stress: telegrams between random garbage through the incremental decoder: recovered, false accepts.
- Reconnect: the localisation service on a Zenoh router; the emulator's TCP port vanishes and returns; time from
  its return to the first pose on the bus.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import random
import statistics
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from services.common.zenoh_config import free_port
from services.localisation.nav200.codec import StreamDecoder
from services.localisation.nav200.driver import DriverConfig, Nav200Driver, SerialSettings
from services.localisation.nav200.tables import REPLY_FORMATS
from services.localisation.nav200.telegrams import position_reply
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator
from sim.nav200.session import BITS_PER_CHARACTER, Nav200Session
from sim.serial_link import PtyLink, TcpLink
from tools.bench.report import BenchReport, Figure

BAUD = 19200


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--nav200-polls", type=int, default=300, help="polls timed over the pty")
    parser.add_argument("--nav200-telegrams", type=int, default=100_000, help="telegrams in the garbage stress")


def poll_cycle(polls: int) -> tuple[float, float]:
    emulator = Nav200Emulator(EmulatorConfig(), pose_source=lambda: (1.0, 2.0, 0.3))
    with (
        tempfile.TemporaryDirectory() as folder,
        PtyLink(lambda: Nav200Session(emulator, line_rate=BAUD), Path(folder) / "nav200") as link,
        Nav200Driver(SerialSettings(link.path), DriverConfig()) as driver,
    ):
        driver.start(deadline=time.monotonic() + 2.0)
        for _ in range(10):
            driver.poll()
        cycles = []
        for _ in range(polls):
            begin = time.perf_counter()
            result = driver.poll()
            cycles.append(time.perf_counter() - begin)
            if not result.valid:
                raise RuntimeError(f"poll failed during the benchmark: {result.reason}")
    wire = (5 + 17) * BITS_PER_CHARACTER / BAUD
    return statistics.median(cycles), wire


def garbage_stress(count: int, seed: int = 7) -> dict[str, Any]:
    rng = random.Random(seed)
    sent = []
    chunks = []
    for i in range(count):
        telegram = position_reply(
            rng.uniform(-80, 80), rng.uniform(-80, 80), rng.uniform(-3.1, 3.1), rng.randint(0, 100), i % 256
        )
        sent.append(telegram)
        chunks.append(rng.randbytes(rng.randint(0, 24)))
        chunks.append(telegram.encode())
    raw = b"".join(chunks)
    decoder = StreamDecoder(REPLY_FORMATS)
    found = []
    begin = time.perf_counter()
    position = 0
    while position < len(raw):
        size = rng.randint(1, 64)
        found += decoder.feed(raw[position : position + size])
        position += size
    found += decoder.give_up_partial()
    elapsed = time.perf_counter() - begin
    recovered = false_accepts = index = 0
    for telegram in found:  # in stream order, each found telegram must be a later sent one
        match = index
        while match < len(sent) and sent[match] != telegram:
            match += 1
        if match == len(sent):
            false_accepts += 1
        else:
            recovered += 1
            index = match + 1
    return {
        "sent": len(sent),
        "recovered": recovered,
        "false_accepts": false_accepts,
        "seconds": elapsed,
        "bytes": len(raw),
        "bad_bcc": decoder.stats.bad_bcc,
        "bad_header": decoder.stats.bad_header,
    }


def reconnect_time() -> float:
    import zenoh

    from services.common.runtime import ServiceRuntime
    from services.common.zenoh_config import ZenohSettings
    from services.localisation.service import LocalisationConfig, LocalisationService

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router_config = zenoh.Config()
    router_config.insert_json5("mode", '"router"')
    router_config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router_config.insert_json5("scouting/multicast/enabled", "false")
    emulator = Nav200Emulator(EmulatorConfig(), pose_source=lambda: (1.0, 2.0, 0.3))
    link = TcpLink(lambda: Nav200Session(emulator, line_rate=BAUD)).start()
    poses: list[float] = []
    with zenoh.open(router_config) as router:
        listener = router.declare_subscriber("fleet/bench-1/pose", lambda sample: poses.append(time.monotonic()))
        settings = ZenohSettings(connect=(endpoint,))
        config = LocalisationConfig("bench-1", SerialSettings(link.url), DriverConfig(reply_timeout=0.03))
        with (
            quiet(logging.getLogger("services.localisation.service")),
            ServiceRuntime("localisation", "bench-1", settings) as runtime,
        ):
            service = LocalisationService(config, runtime)
            thread = threading.Thread(target=service.run, daemon=True)
            thread.start()
            _wait(lambda: len(poses) >= 5, 10.0)
            link.stop()
            time.sleep(1.0)
            link.start()
            back = time.monotonic()
            _wait(lambda: bool(poses) and poses[-1] > back, 10.0)
            first = min(t for t in poses if t > back)
            runtime.stop_event.set()
            thread.join(5.0)
        listener.undeclare()
    link.stop()
    return first - back


@contextlib.contextmanager
def quiet(logger: logging.Logger) -> Iterator[None]:
    """Only errors from ``logger`` meanwhile: the service's warnings of the port it loses and fails to reopen are
    what the reconnect test does on purpose."""
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _wait(predicate: Any, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise RuntimeError("timed out")
        time.sleep(0.01)


def run(args: argparse.Namespace) -> BenchReport:
    report = BenchReport("nav200")
    cycle, wire = poll_cycle(args.nav200_polls)
    report.figures["poll_cycle"] = Figure(
        cycle * 1e3,
        "ms",
        baseline="wire time of request + reply at 19200 8E1",
        baseline_value=wire * 1e3,
        target="ratio <= 1.3",
        met=cycle / wire <= 1.3,
    )
    stress = garbage_stress(args.nav200_telegrams)
    report.figures["garbage_recovered"] = Figure(
        stress["recovered"] / stress["sent"],
        "share",
        target="1.0 of >= 100000",
        met=stress["recovered"] == stress["sent"] and stress["sent"] >= 100_000,
    )
    report.figures["garbage_false_accepts"] = Figure(
        float(stress["false_accepts"]), "telegrams", target="0", met=stress["false_accepts"] == 0
    )
    report.figures["decoder_throughput"] = Figure(
        stress["bytes"] / stress["seconds"] / 1e6, "MB/s", baseline="19200 baud line", baseline_value=BAUD / 11 / 1e6
    )
    try:
        seconds = reconnect_time()
        report.figures["reconnect_first_pose"] = Figure(
            seconds, "s", target="<= 2 s after the port returns", met=seconds <= 2.0
        )
    except RuntimeError as error:
        report.figures["reconnect_first_pose"] = Figure(None, "s", target="<= 2 s", met=False, why=str(error))
    report.notes.append(
        f"garbage stress: {stress['sent']} telegrams, {stress['bytes']} bytes, "
        f"candidate frames refused: {stress['bad_header']} on their header, {stress['bad_bcc']} on BCC"
    )
    return report
