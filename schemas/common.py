"""Field types and the base model shared by every forkfleet message.

Rules (``docs/design.md`` §2): a ``schema`` name and ``version``; SI units (m, rad, m/s, s); stamps in integer
nanoseconds; no unknown fields; no NaN or infinity; bounded strings; angles in (−π, π].
"""

from __future__ import annotations

import math
import time
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic.fields import FieldInfo

VEHICLE_ID_PATTERN = r"^[a-z0-9][a-z0-9_-]{0,62}$"
FLEET_WIDE = "_"
"""Placeholder used in keys and messages for fleet-wide services (``fleet/_/health/recorder``)."""

MAX_TEXT = 256
MAX_NAME = 64
MAX_COORDINATE = 100_000.0
"""m: no site map reaches further from its origin; a larger coordinate is a fault, not a place."""
MAX_DISTANCE = 1_000_000.0
NAME_PATTERN = r"^[A-Za-z0-9_.:-]+$"


Stamp = Annotated[int, Field(ge=0, le=2**63 - 1, strict=True, description="time in integer nanoseconds")]
Angle = Annotated[float, Field(gt=-math.pi, le=math.pi, description="rad, in (-pi, pi]")]
Metres = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, description="m, a map coordinate")]
Distance = Annotated[float, Field(ge=0.0, le=MAX_DISTANCE, description="m")]
Speed = Annotated[float, Field(ge=-10.0, le=10.0, description="m/s")]
SteerAngle = Annotated[float, Field(ge=-math.pi / 2, le=math.pi / 2, description="rad")]
VehicleId = Annotated[str, Field(pattern=VEHICLE_ID_PATTERN, description="vehicle id")]
VehicleOrFleet = Annotated[str, Field(pattern=r"^(_|[a-z0-9][a-z0-9_-]{0,62})$")]
Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME, pattern=NAME_PATTERN)]
Text = Annotated[str, Field(max_length=MAX_TEXT)]
Identity = Annotated[str, Field(min_length=1, max_length=MAX_NAME, pattern=r"^[A-Za-z0-9_.:-]+(/[A-Za-z0-9_.:-]+)?$")]
"""Who sent a message or holds an e-stop: ``dispatcher``, ``operator/alice``, ``vda5050`` (the bus's
certificate names once access control is on)."""
Count = Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)]
TolerancePosition = Annotated[float, Field(gt=0.0, le=10.0, description="m")]
ToleranceHeading = Annotated[float, Field(gt=0.0, le=math.pi, description="rad")]
MAX_REQUEST_AGE = 60.0
"""s: the longest a request's sender may say it waits."""
MaxAge = Annotated[float, Field(gt=0.0, le=MAX_REQUEST_AGE, description="s")]
DEFAULT_MAX_AGE = 5.0
"""s: a request older than its ``max_age`` (by the receiver's clock) is refused: its sender has stopped waiting."""


def clip_text(value: Any, limit: int = MAX_TEXT) -> Any:
    """A string cut to ``limit`` characters (with a trailing ``…``); anything else unchanged (for validation)."""
    if isinstance(value, str) and len(value) > limit:
        return value[: limit - 1] + "…"
    return value


Reason = Annotated[str, BeforeValidator(clip_text), Field(max_length=MAX_TEXT)]
"""Free text for people (a reason, a fault): cut to ``MAX_TEXT`` instead of refused, so building a reply or a
status from a long reason (one that quotes a bad payload, say) can never fail."""


def _pin_schema_fields(schema: dict[str, Any], cls: type[Any]) -> None:
    """Show the fixed ``schema``/``version`` of a model as constants in its JSON Schema."""
    props = schema.get("properties", {})
    if "schema" in props:
        props["schema"] = {"const": cls.SCHEMA, "default": cls.SCHEMA, "type": "string", "title": "Schema"}
    if "version" in props:
        props["version"] = {
            "const": cls.VERSION,
            "default": cls.VERSION,
            "type": "integer",
            "title": "Version",
        }


def now_ns() -> int:
    """Wall-clock time in integer nanoseconds, the stamp every message carries."""
    return time.time_ns()


class Message(BaseModel):
    """Base of every bus message: strict, frozen, finite, with schema name and version.

    Subclasses set ``SCHEMA`` and ``VERSION``; the ``schema``/``version`` fields default to them and any
    other value is rejected, so a payload of one type never validates as another.
    """

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        frozen=True,
        validate_by_name=True,
        validate_by_alias=True,
        serialize_by_alias=True,
        str_max_length=MAX_TEXT,
        json_schema_extra=_pin_schema_fields,
    )

    SCHEMA: ClassVar[str] = "forkfleet.Message"
    VERSION: ClassVar[int] = 1

    schema_name: str = Field(default="", alias="schema", max_length=MAX_NAME)
    version: int = Field(default=0, ge=0, strict=True)

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        """Pin ``schema`` and ``version`` to this class's ``SCHEMA`` and ``VERSION`` (a literal, a strict integer).

        Checked by pydantic-core itself, with no Python validator in the way: every service decodes every
        message it receives and the recorder validates every message it writes (~2× faster than model
        validators doing the same).
        """
        super().__pydantic_init_subclass__(**kwargs)
        fields = cls.__pydantic_fields__
        fields["schema_name"] = FieldInfo.from_annotated_attribute(
            Literal[cls.SCHEMA],  # type: ignore[arg-type]
            Field(default=cls.SCHEMA, alias="schema"),
        )
        fields["version"] = FieldInfo.from_annotated_attribute(
            int, Field(default=cls.VERSION, ge=cls.VERSION, le=cls.VERSION, strict=True)
        )
        cls.model_rebuild(force=True)

    def to_json(self) -> bytes:
        """Encode as compact JSON bytes, the payload format on the bus and in MCAP."""
        return self.model_dump_json().encode()
