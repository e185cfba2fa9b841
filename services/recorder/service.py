"""The recorder service: subscribes ``<root>/**`` into a Zenoh FIFO channel, and one writer thread takes the
samples in batches and writes them to MCAP, flushing at least every second and rotating by size and duration.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import platform
import threading
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import IO, Any

from schemas import now_ns
from services.common.runtime import ServiceRuntime
from services.recorder.writer import RecordingWriter, TopicCounts

log = logging.getLogger(__name__)
PACKAGES = ("forkfleet", "eclipse-zenoh", "mcap", "pydantic", "numpy", "pymodbus", "pyserial", "rerun-sdk")


@dataclass
class RecorderConfig:
    out: Path
    keys: str = "**"
    split_size: float = 512.0
    """MB per file before a new one is started."""
    split_duration: float = 3600.0
    """Seconds per file before a new one is started."""
    flush_period: float = 1.0
    queue_size: int = 200_000
    """Samples the Zenoh channel holds before it pushes back on the network."""
    prefix: str = "fleet"


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


class Recorder:
    def __init__(self, config: RecorderConfig, runtime: ServiceRuntime) -> None:
        self.config = config
        self.runtime = runtime
        self.subscriber: Any = None
        self.params: dict[str, dict[str, str]] = {}
        """The latest controller parameters of each vehicle, written as metadata into every part."""
        self.totals: dict[str, TopicCounts] = {}
        self.files: list[Path] = []
        self._file: IO[bytes] | None = None
        self._writer: RecordingWriter | None = None
        self._opened = 0.0
        self._lock = threading.Lock()

    # -- the bus side ----------------------------------------------------------------------------------------
    # Samples wait in a Zenoh FIFO channel (filled by Zenoh's own threads, no Python per sample) and the writer
    # thread takes them in batches: the recorder keeps up with far more traffic than a Python callback would.
    # log_time is the time a sample is taken from the channel, within milliseconds of its arrival while the
    # recorder keeps up.

    # -- files -----------------------------------------------------------------------------------------------
    def _open(self) -> None:
        self.config.out.mkdir(parents=True, exist_ok=True)
        name = dt.datetime.now(dt.UTC).strftime(f"{self.config.prefix}-%Y%m%dT%H%M%S.%fZ.mcap")
        path = self.config.out / name
        self._file = path.open("wb")
        self._writer = RecordingWriter(self._file, root=self.runtime.root)
        self._writer.metadata("forkfleet.versions", versions())
        self._writer.metadata(
            "forkfleet.recorder",
            {
                "keys": self.config.keys,
                "root": self.runtime.root,
                "part": str(len(self.files)),
                "split_size_mb": str(self.config.split_size),
                "split_duration_s": str(self.config.split_duration),
            },
        )
        self._opened = time.monotonic()
        self.files.append(path)
        log.info("recording to %s", path)

    def _close(self) -> None:
        if self._writer is not None and self._file is not None:
            vehicles = sorted({k.split("/")[1] for k in self._writer.counts if k.count("/") >= 2} - {"_"})
            self._writer.metadata("forkfleet.fleet", {"vehicles": vehicles})
            for vehicle, settings in sorted(self.params.items()):
                self._writer.metadata(f"forkfleet.controller.{vehicle}", settings)
            self._writer.metadata(
                "forkfleet.counts",
                {key: f"{c.written} written, {c.invalid} invalid" for key, c in self._writer.counts.items()},
            )
            self._writer.finish()
            self._file.close()
        self._writer, self._file = None, None

    def _rotate_if_due(self) -> None:
        writer = self._writer
        if writer is None:
            self._open()
            return
        too_big = writer.bytes_written >= self.config.split_size * 1e6
        too_old = time.monotonic() - self._opened >= self.config.split_duration
        if too_big or too_old:
            self._close()
            self._open()

    # -- the writer thread -----------------------------------------------------------------------------------
    def run(self) -> None:
        import zenoh

        rt = self.runtime
        self.subscriber = rt.declare(
            rt.session.declare_subscriber(
                f"{rt.root}/{self.config.keys}", zenoh.handlers.FifoChannel(self.config.queue_size)
            )
        )
        self._open()
        rt.announce()
        last_flush = time.monotonic()
        try:
            while not rt.stop_event.is_set():
                if not self._drain():
                    time.sleep(0.002)
                if time.monotonic() - last_flush >= self.config.flush_period:
                    assert self._writer is not None
                    self._writer.flush()
                    last_flush = time.monotonic()
                    self._rotate_if_due()
                    self._report()
            while self._drain():
                pass
        finally:
            self._close()
            self._report()

    def _drain(self, batch: int = 5_000) -> int:
        """Write what the channel holds (up to ``batch`` samples); returns how many were written."""
        writer = self._writer
        assert writer is not None
        receive = self.subscriber.try_recv
        totals = self.totals
        written = 0
        while written < batch:
            sample = receive()
            if sample is None:
                break
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            valid = writer.write(key, payload, now_ns())
            counts = totals.get(key)
            if counts is None:
                with self._lock:
                    counts = totals.setdefault(key, TopicCounts())
            counts.received += 1
            counts.written += 1
            if not valid:
                counts.invalid += 1
            elif key.endswith("/params"):
                self._note_params(key, payload)
            written += 1
        return written

    def _note_params(self, key: str, payload: bytes) -> None:
        data = json.loads(payload)
        self.params[key.split("/")[-2]] = {
            "controller": str(data["controller"]),
            **{k: json.dumps(v) for k, v in data["settings"].items()},
        }

    def _report(self) -> None:
        health = self.runtime.health
        with self._lock:
            totals = list(self.totals.items())
        by_kind: dict[str, TopicCounts] = {}
        for key, counts in totals:
            kind = "/".join(key.split("/")[2:3]) or key
            agg = by_kind.setdefault(kind, TopicCounts())
            agg.received += counts.received
            agg.written += counts.written
            agg.dropped += counts.dropped
            agg.invalid += counts.invalid
        counters = {"files": len(self.files)}
        for name in ("received", "written", "dropped", "invalid"):
            counters[name] = sum(getattr(c, name) for _, c in totals)
        for kind, agg in sorted(by_kind.items())[:12]:
            counters[f"written:{kind}"] = agg.written
            counters[f"dropped:{kind}"] = agg.dropped
        health.replace_counters(counters)
