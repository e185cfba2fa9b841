"""The e-stop holds the dispatcher keeps on behalf of operators: one hold named ``dispatcher`` per truck,
published on change and repeated every ``ESTOP_REPEAT``.

Each hold is engaged with a commitment (``services.common.estop``): the engage carries the SHA-256 of a fresh
random key, and only the release that carries the key clears the hold on the truck, so a release forged in the
dispatcher's name on an open bus changes nothing on either receiver. With ``keys`` (a file, mode 0600) the keys
of the holds still engaged survive a restart of the dispatcher, which then holds those trucks again and can
release them; without it a restarted dispatcher cannot release what its predecessor held (the truck stays
stopped until its plc and controller are restarted).
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
import threading
from collections.abc import Callable
from pathlib import Path

from schemas import EStop, now_ns
from schemas.messages import HEX_DIGEST
from services.common.estop import release_digest

ESTOP_REPEAT = 0.25
"""s between repeats of a held e-stop."""
HOLD = "dispatcher"
"""The name of the dispatcher's hold on every truck it stops."""

KEY = re.compile(HEX_DIGEST)
"""A release key as the messages carry it."""

log = logging.getLogger(__name__)


class HeldEStops:
    """Which trucks the dispatcher holds; ``publish(vehicle, message)`` puts an ``EStop`` on the bus. Holds
    change and are published under one lock, so a repeat never follows a release."""

    def __init__(self, publish: Callable[[str, EStop], None], keys: Path | None = None) -> None:
        self._publish = publish
        self._path = keys
        self._keys: dict[str, str] = _load(keys) if keys is not None else {}
        """Per held truck, the key that releases its hold."""
        self._lock = threading.Lock()
        self._last_repeat = 0.0

    def held(self) -> set[str]:
        with self._lock:
            return set(self._keys)

    def set(self, vehicles: list[str], engaged: bool, reason: str) -> None:
        with self._lock:
            for vehicle in vehicles:
                if engaged:
                    key = self._keys.setdefault(vehicle, secrets.token_hex(32))
                    self._send(vehicle, True, reason, digest=release_digest(key))
                else:
                    # A truck not held (by this dispatcher) gets a release by name: it clears a hold engaged
                    # without a commitment, and is refused by one engaged with it.
                    self._send(vehicle, False, reason, key=self._keys.pop(vehicle, None))
            self._save()

    def repeat(self, now: float) -> None:
        """Publish every hold again once ``ESTOP_REPEAT`` has passed since the last time (``now``: monotonic s)."""
        if now - self._last_repeat < ESTOP_REPEAT:
            return
        self._last_repeat = now
        with self._lock:
            for vehicle, key in sorted(self._keys.items()):
                self._send(vehicle, True, "held by the dispatcher", digest=release_digest(key))

    def _send(
        self, vehicle: str, engaged: bool, reason: str, digest: str | None = None, key: str | None = None
    ) -> None:
        message = EStop(
            stamp=now_ns(),
            vehicle=vehicle,
            engaged=engaged,
            source=HOLD,
            reason=reason,
            release_digest=digest,
            release_key=key,
        )
        self._publish(vehicle, message)

    def _save(self) -> None:
        """Write the keys (after the e-stops are sent: a key file that cannot be written never delays a stop)."""
        if self._path is None:
            return
        temporary = self._path.with_name(self._path.name + ".tmp")
        try:
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as out:
                json.dump(self._keys, out)
            os.replace(temporary, self._path)
        except OSError as error:
            log.error("e-stop keys not written to %s (%s): a restart could not release these holds", self._path, error)


def _load(path: Path) -> dict[str, str]:
    """The keys a previous run kept; a missing file is none, an unreadable one is said and ignored."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as error:
        log.error("e-stop keys %s unreadable (%s): holds engaged before cannot be released from here", path, error)
        return {}
    if not isinstance(data, dict):
        log.error("e-stop keys %s: not a JSON object; ignored", path)
        return {}
    keys = {}
    for vehicle, key in data.items():
        if isinstance(vehicle, str) and isinstance(key, str) and KEY.fullmatch(key):
            keys[vehicle] = key
        else:
            log.error("e-stop keys %s: entry for %r is not a key; ignored", path, vehicle)
    return keys
