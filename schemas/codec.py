"""Decoding bus payloads into models, with a short machine-readable reason when a payload is refused."""

from __future__ import annotations

import math
import re
from typing import Any, TypeVar

from pydantic import ValidationError

from schemas.common import Message

M = TypeVar("M", bound=Message)


class MessageRejected(ValueError):
    """A payload that is not a valid message. ``reason`` is a short counter key, ``detail`` is for people."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


_UNSAFE = re.compile(r"[^A-Za-z0-9_.:-]")


def _reason(error: ValidationError) -> str:
    """``invalid:<field>:<error type>``, a valid counter name whatever the payload's field names are."""
    first = error.errors()[0]
    loc = ".".join(str(part) for part in first["loc"]) or "message"
    return _UNSAFE.sub("_", f"invalid:{loc}:{first['type']}")[:64]


def decode(model: type[M], payload: bytes | bytearray | memoryview | str) -> M:
    """Parse and validate one JSON payload; raise ``MessageRejected`` with the reason if it is not ``model``."""
    raw = payload if isinstance(payload, str) else bytes(payload)
    try:
        return model.model_validate_json(raw)
    except ValidationError as error:
        if any(item["type"] == "json_invalid" for item in error.errors()):
            raise MessageRejected("malformed_json", str(error.errors()[0]["msg"])) from error
        raise MessageRejected(_reason(error), _summary(error, model)) from error


def _summary(error: ValidationError, model: type[Message]) -> str:
    parts = []
    for item in error.errors()[:3]:
        loc = ".".join(str(part) for part in item["loc"]) or "message"
        parts.append(_explain(loc, item, model))
    return "; ".join(parts)


def _explain(loc: str, item: Any, model: type[Message]) -> str:
    """The error as a person needs it: what is wrong with the message, and what to do about it."""
    kind, value = item["type"], item.get("input")
    if loc == "schema" and kind == "literal_error":
        return f"schema is {value!r}, expected {model.SCHEMA!r} (a message of another type)"
    if loc == "version":
        return f"{model.SCHEMA} version {value!r} is not supported (expected {model.VERSION})"
    limits = item.get("ctx", {})
    if kind in ("greater_than", "less_than_equal") and limits.get("gt", limits.get("le")) in (-math.pi, math.pi):
        return f"{loc}: angle {value!r} rad is outside (-pi, pi]; wrap it before sending"
    return f"{loc[:80]}: {item['msg']}"


def encode(message: Message) -> bytes:
    """The JSON payload of a message."""
    return message.to_json()
