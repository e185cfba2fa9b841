"""How old a request may be when it is acted on: its sender waits ``max_age`` seconds for the answer, and a
receiver that gets it later must not act on it (the sender has already told its user it failed).

The age is the receiver's wall clock minus the request's stamp, so hosts must keep their clocks in step (NTP);
a stamp from the future beyond ``MAX_SKEW`` is refused too, with a sentence that says to check the clocks.
"""

from __future__ import annotations

from schemas import Message

MAX_SKEW = 0.5
"""s a request's stamp may be ahead of the receiver's clock."""


def request_age_refusal(request: Message, now_ns: int, waited: float = 0.0) -> str | None:
    """The reason to refuse ``request`` as too old (or from the future), or ``None`` to act on it.

    ``waited``: seconds it has already waited in this receiver (its own monotonic clock), at least the age.
    """
    max_age = getattr(request, "max_age", None)
    stamp = getattr(request, "stamp", None)
    if max_age is None or stamp is None:
        return None
    by_stamp = (now_ns - stamp) / 1e9
    if by_stamp < -MAX_SKEW:
        return f"request is stamped {-by_stamp:.1f} s in the future: not acted on (are the hosts' clocks in step?)"
    age = max(by_stamp, waited)
    if age > max_age:
        return f"request is {age:.1f} s old and its sender waited only {max_age:g} s: not acted on"
    return None
