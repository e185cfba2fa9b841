"""The recorder service: subscribes ``<root>/**`` into a Zenoh FIFO channel, and one writer thread takes the
samples in batches and writes them to MCAP, flushing at least every second and rotating by size and duration.

Disk faults (a read-only or full file system, the folder removed) never end the recorder: it says so in one line
(the path and the cause), abandons the part it was writing (valid up to its last flush, as after a kill), counts
what it cannot write as dropped, and tries a new part every ``retry_period`` until the disk takes it again. Parts
already closed are untouched. Only a folder it cannot write at start-up is an error (``RecorderStartError``).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import json
import logging
import os
import platform
import re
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
BUSY_POLL = 0.002
"""s between looks at the channel while samples keep coming (a message's log time is at most this late)."""
QUIET_POLL = 0.01
"""s between looks once a look found nothing: a quiet truck's black box wakes 100 times a second, not 500 (its
idle cost was a third of its CPU); the first sample after a quiet spell is logged at most this late."""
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
    retry_period: float = 2.0
    """s between attempts to start a new part after a disk fault."""
    queue_size: int = 200_000
    """Samples the Zenoh channel holds before it pushes back on the network."""
    prefix: str = "fleet"
    """Parts are named ``<prefix>-<UTC start>.mcap``: a truck's black box names its parts after the truck."""
    keep_size: float | None = None
    """MB of this recorder's parts (``<prefix>-*.mcap`` in ``out``) kept on disk: when a new part starts, the
    oldest are removed until the rest fit (``None``: keep everything)."""

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", self.prefix):
            raise ValueError(f"prefix must be 1–64 letters, digits, '_', '.' or '-', got {self.prefix!r}")
        if self.keep_size is not None and self.keep_size <= 0:
            raise ValueError(f"keep size must be > 0 MB, got {self.keep_size}")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


class RecorderStartError(OSError):
    """The recording folder cannot be written at start-up: the message names the path and the cause."""


def describe(error: OSError) -> str:
    """``Read-only file system (EROFS)``: the cause of a disk fault, for one line of log."""
    name = errno.errorcode.get(error.errno or 0, "")
    return f"{error.strerror or error}" + (f" ({name})" if name else "")


class Recorder:
    def __init__(self, config: RecorderConfig, runtime: ServiceRuntime) -> None:
        self.config = config
        self.runtime = runtime
        self.subscriber: Any = None
        self.params: dict[str, dict[str, str]] = {}
        """The latest controller parameters of each vehicle, written as metadata into every part."""
        self.totals: dict[str, TopicCounts] = {}
        self.files: list[Path] = []
        self.removed_parts = 0
        """Old parts removed to keep within ``keep_size``."""
        self._file: IO[bytes] | None = None
        self._writer: RecordingWriter | None = None
        self._opened = 0.0
        self._lock = threading.Lock()
        self.fault: str | None = None
        """The disk fault in force (one sentence), or None while recording."""
        self.fault_since = 0.0
        self.next_attempt = 0.0
        self.write_errors = 0
        self.dropped = 0
        """Messages taken off the bus and not written (while a fault is in force)."""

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
        self._remove_oldest_parts()

    def _remove_oldest_parts(self) -> None:
        """Bounded disk: the oldest finished parts of this recorder go until the rest fit in ``keep_size``."""
        if self.config.keep_size is None:
            return
        current = self.files[-1]
        parts = sorted(p for p in self.config.out.glob(f"{self.config.prefix}-*.mcap") if p != current)
        sizes = {}
        for part in parts:
            with contextlib.suppress(OSError):
                sizes[part] = part.stat().st_size
        total, limit = sum(sizes.values()), self.config.keep_size * 1e6
        for part in parts:
            if total <= limit:
                break
            try:
                part.unlink()
            except OSError as error:
                log.warning("recorder: cannot remove old part %s: %s", part, describe(error))
                continue
            total -= sizes.get(part, 0)
            self.removed_parts += 1
            log.info("recorder: removed the oldest part %s (keeping %g MB)", part, self.config.keep_size)

    def _fail(self, error: OSError, what: str) -> None:
        """A disk fault: one line, the part abandoned (valid up to its last flush), retries from now on."""
        path = self.files[-1] if self._file is not None and self.files else self.config.out
        self.write_errors += 1
        if self.fault is None:
            self.fault_since = time.monotonic()
            log.error(
                "recorder: cannot %s %s: %s; dropping messages and trying a new part every %g s "
                "(files already written are complete)",
                what,
                path,
                describe(error),
                self.config.retry_period,
            )
        self.fault = f"{what} {path}: {describe(error)}"
        self.next_attempt = time.monotonic() + self.config.retry_period
        if self._file is not None:
            with contextlib.suppress(OSError):  # the data after the last flush is what the fault cost
                self._file.close()
            self._drop_if_empty(path)
        self._writer, self._file = None, None

    def _drop_if_empty(self, path: Path) -> None:
        """An abandoned part with not even its header on disk is no recording: remove it (a disk that stays full
        would otherwise collect an empty file per retry)."""
        with contextlib.suppress(OSError):
            if path.is_file() and path.stat().st_size < len(b"\x89MCAP0\r\n"):
                path.unlink()
                if self.files and self.files[-1] == path:
                    self.files.pop()

    def _try_open(self) -> bool:
        """Start a part; after a fault, retry no more often than ``retry_period``. False while faulted."""
        if self._writer is not None:
            return True
        if time.monotonic() < self.next_attempt:
            return False
        try:
            self._open()
        except OSError as error:
            self._fail(error, "write recordings to")
            return False
        if self.fault is not None:
            log.warning(
                "recorder: recording again to %s after %.1f s (%d messages dropped so far)",
                self.files[-1],
                time.monotonic() - self.fault_since,
                self.dropped,
            )
            self.fault = None
        return True

    def _folder_gone(self) -> bool:
        """The part being written was removed from under us (its folder deleted): it would record into nothing."""
        if self._file is None or not self.files:
            return False
        try:
            return os.stat(self.files[-1]).st_ino != os.fstat(self._file.fileno()).st_ino
        except OSError:
            return True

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
            self._try_open()
            return
        too_big = writer.bytes_written >= self.config.split_size * 1e6
        too_old = time.monotonic() - self._opened >= self.config.split_duration
        if too_big or too_old:
            try:
                self._close()
            except OSError as error:
                self._fail(error, "finish")
                return
            self._try_open()

    def _flush(self) -> None:
        if self._writer is None:
            return
        if self._folder_gone():
            self._fail(FileNotFoundError(errno.ENOENT, "the file or its folder was removed"), "keep writing")
            return
        try:
            self._writer.flush()
        except OSError as error:
            self._fail(error, "write")

    # -- the writer thread -----------------------------------------------------------------------------------
    def run(self) -> None:
        import zenoh

        rt = self.runtime
        self.subscriber = rt.declare(
            rt.session.declare_subscriber(
                f"{rt.root}/{self.config.keys}", zenoh.handlers.FifoChannel(self.config.queue_size)
            )
        )
        try:
            self._open()
        except OSError as error:
            raise RecorderStartError(
                error.errno or 0, f"cannot write recordings to {self.config.out}: {describe(error)}"
            ) from error
        rt.announce()
        last_flush = time.monotonic()
        try:
            while not rt.stop_event.is_set():
                time.sleep(BUSY_POLL if self._drain() else QUIET_POLL)
                if time.monotonic() - last_flush >= self.config.flush_period:
                    self._flush()
                    last_flush = time.monotonic()
                    self._rotate_if_due()
                    self._report()
            while self._drain():
                pass
        finally:
            try:
                self._close()
            except OSError as error:
                self._fail(error, "finish")
            self._report()

    def _drain(self, batch: int = 5_000) -> int:
        """Write what the channel holds (up to ``batch`` samples); returns how many were taken. While a disk
        fault is in force they are taken and counted as dropped (the bus must not back up into the fleet)."""
        receive = self.subscriber.try_recv
        totals = self.totals
        taken = 0
        while taken < batch:
            sample = receive()
            if sample is None:
                break
            taken += 1
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            counts = totals.get(key)
            if counts is None:
                with self._lock:
                    counts = totals.setdefault(key, TopicCounts())
            counts.received += 1
            writer = self._writer
            if writer is None:
                counts.dropped += 1
                self.dropped += 1
                continue
            try:
                valid = writer.write(key, payload, now_ns())
            except OSError as error:
                counts.dropped += 1
                self.dropped += 1
                self._fail(error, "write")
                continue
            counts.written += 1
            if not valid:
                counts.invalid += 1
            elif key.endswith("/params"):
                self._note_params(key, payload)
        return taken

    def _note_params(self, key: str, payload: bytes) -> None:
        try:
            data = json.loads(payload)
            self.params[key.split("/")[-2]] = {
                "controller": str(data["controller"]),
                **{k: json.dumps(v) for k, v in data["settings"].items()},
            }
        except (ValueError, KeyError, TypeError, AttributeError):
            self.runtime.health.reject("bad_params", key)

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
        counters = {
            "files": len(self.files),
            "write_errors": self.write_errors,
            "removed_parts": self.removed_parts,
            "disk_fault": int(self.fault is not None),
        }
        for name in ("received", "written", "dropped", "invalid"):
            counters[name] = sum(getattr(c, name) for _, c in totals)
        for kind, agg in sorted(by_kind.items())[:12]:
            counters[f"written:{kind}"] = agg.written
            counters[f"dropped:{kind}"] = agg.dropped
        health.replace_counters(counters)
