"""Writing bus traffic to MCAP: one channel per key (topic = key), the model's JSON Schema as schema
(``jsonschema`` encoding), ``json`` message encoding, payloads as received, log_time = receive time and
publish_time = the message's own stamp. Payloads that fail their schema are still written, on a twin channel
of the same topic flagged ``forkfleet.invalid = true`` (the log is evidence). Works on any ``IO[bytes]``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.writer import CompressionType, Writer
from pydantic import ValidationError

from schemas import Message
from schemas.keys import match_key

_STAMP = re.compile(rb'"stamp"\s*:\s*(\d{1,19})')
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
INVALID_FLAG = "forkfleet.invalid"


def stamp_of(payload: bytes) -> int | None:
    """The ``stamp`` field of a JSON payload without parsing all of it (None if there is none)."""
    found = _STAMP.search(payload[:256])
    return int(found.group(1)) if found else None


@dataclass
class TopicCounts:
    received: int = 0
    written: int = 0
    dropped: int = 0
    invalid: int = 0


@dataclass
class RecordingWriter:
    """An MCAP file being written. Not thread-safe: one writer thread owns it."""

    stream: IO[bytes]
    root: str = "fleet"
    chunk_size: int = 1024 * 1024
    validate: bool = True
    writer: Writer = field(init=False)
    counts: dict[str, TopicCounts] = field(default_factory=dict)
    bytes_written: int = 0
    _schemas: dict[str, int] = field(default_factory=dict)
    _channels: dict[tuple[str, bool], int] = field(default_factory=dict)
    _models: dict[str, type[Message] | None] = field(default_factory=dict)
    _sequence: int = 0

    def __post_init__(self) -> None:
        self.writer = Writer(self.stream, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="forkfleet")

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self.writer.add_metadata(
            name, {key: value if isinstance(value, str) else json.dumps(value) for key, value in data.items()}
        )

    def _schema(self, model: type[Message] | None) -> int:
        if model is None:
            return 0
        if model.SCHEMA not in self._schemas:
            data = json.dumps(model.model_json_schema()).encode()
            self._schemas[model.SCHEMA] = self.writer.register_schema(model.SCHEMA, SCHEMA_ENCODING, data)
        return self._schemas[model.SCHEMA]

    def _channel(self, key: str, model: type[Message] | None, invalid: bool) -> int:
        handle = (key, invalid)
        if handle not in self._channels:
            metadata = {INVALID_FLAG: "true"} if invalid else {}
            self._channels[handle] = self.writer.register_channel(
                key, MESSAGE_ENCODING, 0 if invalid else self._schema(model), metadata
            )
        return self._channels[handle]

    def _topic(self, key: str) -> tuple[TopicCounts, type[Message] | None]:
        """This key's counts and model (``None``: not a forkfleet key), looked up once per file."""
        found = match_key(key, self.root)
        model = found.spec.model if found is not None else None
        self._models[key] = model
        return self.counts.setdefault(key, TopicCounts()), model

    def write(self, key: str, payload: bytes, log_time: int) -> bool:
        """Write one sample; returns False when it failed its schema (it is written all the same).

        The hot path of the recorder: one dictionary lookup per key, validation by pydantic-core alone, the
        publish time taken from the validated message.
        """
        counts = self.counts.get(key)
        if counts is None:
            counts, model = self._topic(key)
        else:
            model = self._models[key]
        valid = True
        publish_time: int | None = None
        if model is not None and self.validate:
            try:
                publish_time = getattr(model.__pydantic_validator__.validate_json(payload), "stamp", None)
            except ValidationError:
                valid = False
                counts.invalid += 1
        if publish_time is None:
            publish_time = stamp_of(payload) or log_time
        channel = self._channels.get((key, not valid))
        if channel is None:
            channel = self._channel(key, model, not valid)
        self._sequence += 1
        self.writer.add_message(
            channel, log_time=log_time, data=payload, publish_time=publish_time, sequence=self._sequence
        )
        counts.written += 1
        self.bytes_written += len(payload)
        return valid

    def flush(self) -> None:
        """Close the chunk in progress and push it to the stream (a crash loses nothing written before)."""
        self.writer.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        """Write the summary section; the file is complete."""
        self.writer.finish()  # type: ignore[no-untyped-call]
