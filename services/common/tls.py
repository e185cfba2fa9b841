"""Where a security folder keeps each identity's files, and the Zenoh TLS and user/password settings made from
them. Pure paths and dicts (no cryptography here: services only read the files ``forkfleet security init`` wrote).

A security folder holds ``ca.pem`` (the CA every party trusts), one ``<identity>.pem`` / ``<identity>.key`` pair
per identity (``controller/forklift-1`` → ``controller/forklift-1.pem``), ``router.pem`` / ``router.key`` for
the router's listener, ``passwords`` (the router's user/password dictionary) with one
``<identity>.credentials`` per identity, and ``router.json5``, the router's complete configuration.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

CA_CERT = "ca.pem"
ROUTER = "router"
IDENTITY = re.compile(r"^[a-z0-9][a-z0-9_-]{0,62}(/[a-z0-9][a-z0-9_-]{0,62})?$")


def check_identity(identity: str) -> str:
    if not IDENTITY.match(identity):
        raise ValueError(f"invalid identity {identity!r}: expected a role and an optional name, e.g. controller/f-1")
    return identity


def cert_path(folder: Path, identity: str) -> Path:
    return folder / f"{check_identity(identity)}.pem"


def key_path(folder: Path, identity: str) -> Path:
    return folder / f"{check_identity(identity)}.key"


def credentials_path(folder: Path, identity: str) -> Path:
    return folder / f"{check_identity(identity)}.credentials"


def missing(folder: Path, identity: str) -> list[Path]:
    """The files ``identity`` needs from ``folder`` for mutual TLS that are not there."""
    return [p for p in (folder / CA_CERT, cert_path(folder, identity), key_path(folder, identity)) if not p.is_file()]


def client_tls(folder: Path, identity: str) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` for a session connecting as ``identity`` with mutual TLS."""
    problems = missing(folder, identity)
    if problems:
        raise FileNotFoundError(
            f"no TLS files for {identity} in {folder}: {', '.join(str(p) for p in problems)} missing "
            "(forkfleet security init makes them)"
        )
    return {
        "root_ca_certificate": str(folder / CA_CERT),
        "connect_certificate": str(cert_path(folder, identity)),
        "connect_private_key": str(key_path(folder, identity)),
        "enable_mtls": True,
    }


def router_tls(folder: Path) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` for the router's listener: its own certificate, clients' required."""
    return {
        "root_ca_certificate": str(folder / CA_CERT),
        "listen_certificate": str(folder / f"{ROUTER}.pem"),
        "listen_private_key": str(folder / f"{ROUTER}.key"),
        "enable_mtls": True,
    }


def truck_router_tls(folder: Path, vehicle: str) -> dict[str, Any]:
    """``transport/link/tls`` for a truck's own router: ``router/<v>``'s certificate both for its onboard listener
    and, as a client certificate, towards the fleet's router."""
    identity = f"{ROUTER}/{vehicle}"
    cert, key = str(cert_path(folder, identity)), str(key_path(folder, identity))
    return {
        "root_ca_certificate": str(folder / CA_CERT),
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": True,
    }


def read_credentials(path: Path) -> tuple[str, str]:
    """``user:password`` from a credentials file (one line)."""
    text = path.read_text().strip()
    user, sep, password = text.partition(":")
    if not sep or not user or not password or "\n" in text:
        raise ValueError(f"{path}: expected one line USER:PASSWORD")
    return user, password
