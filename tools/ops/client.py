"""The operator side of the bus: a short-lived Zenoh session, dispatcher queries with clear errors."""

from __future__ import annotations

import argparse
import sys
from types import TracebackType
from typing import Any, TypeVar

from schemas import Message, MessageRejected, decode
from schemas.common import DEFAULT_MAX_AGE, MAX_REQUEST_AGE
from schemas.keys import KeySpec
from services.common.zenoh_config import ZenohSettings, add_zenoh_arguments, settings_from_args
from tools.args import positive_float

OPERATOR = "operator/default"
"""The identity operator commands connect as with ``--tls`` (``--identity operator/<name>`` for another)."""

M = TypeVar("M", bound=Message)


class OperatorError(RuntimeError):
    """Something the operator must be told, with exit code ``code``."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


def request_timeout(text: str) -> float:
    """``--timeout``: what a request's ``max_age`` allows, (0, 60] s."""
    value = positive_float(text)
    if value > MAX_REQUEST_AGE:
        raise argparse.ArgumentTypeError(f"{text!r} must be at most {MAX_REQUEST_AGE:g} s")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timeout",
        type=request_timeout,
        default=DEFAULT_MAX_AGE,
        metavar="S",
        help=f"seconds to wait for the dispatcher's answer, the truck's included (default {DEFAULT_MAX_AGE:g}); a "
        "request still on its way after that is refused, never acted on late",
    )
    add_zenoh_arguments(parser)


class Bus:
    def __init__(self, args: argparse.Namespace) -> None:
        self.settings: ZenohSettings = settings_from_args(args, OPERATOR)
        self.timeout: float = args.timeout
        self.root = self.settings.root
        self.session: Any = None

    def __enter__(self) -> Bus:
        import zenoh

        zenoh.init_log_from_env_or("error")
        try:
            config = self.settings.build()
        except (ValueError, OSError) as error:
            raise OperatorError(str(error), code=2) from error
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as error:
            raise OperatorError(
                f"cannot reach the Zenoh router at {', '.join(self.settings.endpoints())}: {error}", code=3
            ) from error
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.session is not None:
            self.session.close()

    def query(self, spec: KeySpec, message: Message | None, model: type[M], vehicle: str = "_") -> M:
        """Ask the dispatcher (or a controller); the first valid reply, or ``OperatorError`` if none comes."""
        key = spec.key(vehicle, root=self.root)
        payload = message.to_json() if message is not None else None
        for response in self.session.get(key, payload=payload, timeout=self.timeout):
            if response.ok is None:
                continue
            try:
                return decode(model, response.ok.payload.to_bytes())
            except MessageRejected as error:
                raise OperatorError(f"bad reply on {key}: {error}") from error
        endpoints = ", ".join(self.settings.endpoints())
        raise OperatorError(
            f"no answer on {key} within {self.timeout:g} s: is `forkfleet dispatcher` running and "
            f"the router at {endpoints} reachable?",
            code=3,
        )


def fail(command: str, error: OperatorError) -> int:
    print(f"forkfleet {command}: {error}", file=sys.stderr)
    return error.code
