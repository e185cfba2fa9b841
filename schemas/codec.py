"""Decoding bus payloads into models, with a short machine-readable reason when a payload is refused."""

from __future__ import annotations

import json
from typing import TypeVar

from pydantic import ValidationError

from schemas.common import Message

M = TypeVar("M", bound=Message)


class MessageRejected(ValueError):
    """A payload that is not a valid message. ``reason`` is a short counter key, ``detail`` is for people."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def _reason(error: ValidationError) -> str:
    first = error.errors()[0]
    loc = ".".join(str(part) for part in first["loc"]) or "message"
    return f"invalid:{loc}:{first['type']}"[:64]


def decode(model: type[M], payload: bytes | bytearray | memoryview | str) -> M:
    """Parse and validate one JSON payload; raise ``MessageRejected`` with the reason if it is not ``model``."""
    raw = payload if isinstance(payload, str) else bytes(payload)
    try:
        return model.model_validate_json(raw)
    except ValidationError as error:
        if any(item["type"] == "json_invalid" for item in error.errors()):
            raise MessageRejected("malformed_json", str(error.errors()[0]["msg"])) from error
        raise MessageRejected(_reason(error), _summary(error)) from error


def _summary(error: ValidationError) -> str:
    parts = []
    for item in error.errors()[:3]:
        loc = ".".join(str(part) for part in item["loc"]) or "message"
        parts.append(f"{loc}: {item['msg']}")
    return "; ".join(parts)


def encode(message: Message) -> bytes:
    """The JSON payload of a message."""
    return message.to_json()


def is_json_object(payload: bytes) -> bool:
    """True when ``payload`` is at least a JSON object (used to flag records that fail their schema)."""
    try:
        return isinstance(json.loads(payload), dict)
    except (ValueError, UnicodeDecodeError):
        return False
