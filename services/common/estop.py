"""E-stop as a set of named holds, as pure logic: the one rule the controller and the plc both apply.

A vehicle is stopped while any hold is engaged. Each hold is named by its source (``dispatcher``,
``operator/alice``, ``vda5050``); a release clears only the sender's own hold, or — from an operator — the hold it
names. The set is bounded: past ``limit`` holds a new source is refused (the truck is already held, so the refusal
never lets it move). Every change that leaves the set empty opens a new *release epoch*: whatever was commanded
before it is void, and motion needs a command received after it.

On an insecure bus ``source`` is only what the message claims, so a hold may be engaged with a commitment: the
engage carries ``release_digest``, the SHA-256 of a key only its holder knows, and only a release carrying that
key clears it (the key is seen on the bus only once the hold is gone; the next hold has a new one). A holder
repeating its engage cannot change the digest: the first one stands. With the router's ACL (``schemas.acl``) only
the dispatcher may put an e-stop at all, so the holds are the dispatcher's and the ones it holds on an operator's
request (whose name is the request's claim: a queryable does not learn who asked).
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass, field
from typing import Literal

from schemas import EStop
from schemas.messages import MAX_ESTOP_HOLDS

OPERATOR_PREFIX = "operator/"
Outcome = Literal["engaged", "held", "released", "still_held", "free", "refused"]
"""``engaged``: the first hold; ``held``: one more (or a repeat); ``released``: the last hold cleared;
``still_held``: a hold cleared, others remain; ``free``: a release with nothing held; ``refused``."""


@dataclass(frozen=True)
class EStopResult:
    """What one e-stop message did: ``outcome``, and for a refusal the counter ``reason`` and a sentence."""

    outcome: Outcome
    reason: str = ""
    detail: str = ""

    @property
    def changed(self) -> bool:
        """The vehicle went from free to held or from held to free."""
        return self.outcome in ("engaged", "released")


@dataclass
class Hold:
    reason: str
    since: float
    """Receiver's monotonic time of the engage, s."""
    digest: str | None = None
    """The SHA-256 (hex) of the key a release must carry (None: a release by name)."""


@dataclass
class EStopHolds:
    limit: int = MAX_ESTOP_HOLDS
    release_max_age: float = 2.0
    """s: a release older than this by its stamp (or from the future) is refused; an engage always acts."""
    max_skew: float = 0.5
    holds: dict[str, Hold] = field(default_factory=dict)
    releases: int = 0
    """Releases that left the vehicle free: the release epoch."""

    @property
    def engaged(self) -> bool:
        return bool(self.holds)

    def names(self) -> list[str]:
        return sorted(self.holds)

    def apply(self, message: EStop, now: float, wall_ns: int) -> EStopResult:
        """Engage or release one hold; the message is refused (and changes nothing) when it may not act.

        ``now``: the receiver's monotonic clock, s; ``wall_ns``: its wall clock, to judge a release's age.
        """
        if message.engaged:
            return self._engage(message, now)
        age = (wall_ns - message.stamp) / 1e9
        if age > self.release_max_age or age < -self.max_skew:
            return EStopResult(
                "refused", "stale_release", f"release by {message.source} is {age:+.1f} s old: not acted on"
            )
        return self._release(message)

    def _engage(self, message: EStop, now: float) -> EStopResult:
        was = self.engaged
        hold = self.holds.get(message.source)
        if hold is not None:
            hold.reason = message.reason  # a holder repeating its hold: keep when it began (and its digest)
            hold.digest = hold.digest or message.release_digest
            return EStopResult("held")
        if len(self.holds) >= self.limit:
            return EStopResult(
                "refused",
                "estop_holds_full",
                f"{len(self.holds)} holds already (the limit); {message.source} not added, the truck stays held",
            )
        self.holds[message.source] = Hold(message.reason, now, message.release_digest)
        return EStopResult("held" if was else "engaged")

    def _release(self, message: EStop) -> EStopResult:
        target = message.hold or message.source
        if target != message.source and not message.source.startswith(OPERATOR_PREFIX):
            return EStopResult(
                "refused", "release_not_holder", f"{message.source} may release only its own hold, not {target}'s"
            )
        if not self.holds:
            return EStopResult("free")
        if target not in self.holds:
            return EStopResult(
                "refused",
                "release_not_holder",
                f"{target} holds no e-stop (held by {', '.join(self.names())})",
            )
        digest = self.holds[target].digest
        if digest is not None and not _opens(message.release_key, digest):
            return EStopResult(
                "refused",
                "release_not_holder",
                f"release of {target}'s hold by {message.source} without its key: not acted on",
            )
        del self.holds[target]
        if self.holds:
            return EStopResult("still_held")
        self.releases += 1
        return EStopResult("released")


def release_digest(key: str) -> str:
    """The digest an engage carries for the release ``key`` (64 hex digits)."""
    return hashlib.sha256(bytes.fromhex(key)).hexdigest()


def _opens(key: str | None, digest: str) -> bool:
    return key is not None and hmac.compare_digest(release_digest(key), digest)
