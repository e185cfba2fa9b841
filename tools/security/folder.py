"""A security folder made for a fleet: every identity's certificate (or password), the router's certificate and
configuration, and the fleet it was made for. ``forkfleet security init`` makes it, and so do the tools that
secure a stack of their own (``forkfleet up --secure``, the benches), the same way."""

from __future__ import annotations

import secrets
from collections.abc import Mapping
from pathlib import Path

from schemas.acl import Fleet
from services.common.tls import CA_CERT, credentials_path
from tools.security.config import (
    DEFAULT_LISTEN,
    FLEET_FILE,
    PASSWORDS,
    Auth,
    load_fleet,
    router_config,
    save_fleet,
    write_router_config,
    write_truck_router_config,
)
from tools.security.pki import (
    CA_KEY,
    Authority,
    identity_hosts,
    issue,
    issue_router,
    load_authority,
    new_authority,
    router_hosts,
    write_private,
)


def holds(folder: Path, fleet: Fleet) -> bool:
    """``folder`` already holds the certificates and the router's configuration for exactly ``fleet``."""
    try:
        return (folder / "router.json5").is_file() and load_fleet(folder / FLEET_FILE) == fleet
    except ValueError:
        return False


def make(
    folder: Path,
    fleet: Fleet,
    ca: Authority | None = None,
    listen: tuple[str, ...] = (DEFAULT_LISTEN,),
    hosts: tuple[str, ...] = (),
    auth: Auth = "tls",
    days: int = 365,
    paths_as: Path | None = None,
    upstream: str | Mapping[str, str] | None = None,
) -> tuple[str, ...]:
    """Everything ``fleet`` needs in ``folder``, signed by ``ca`` (default: the folder's own CA, kept when it is
    there, else a new development CA); returns the names the router's certificate is good for. A fleet with
    ``onboard_routers`` also gets each truck router's configuration, connecting to the fleet's at ``upstream``
    (one endpoint for every truck, or each truck's own)."""
    if fleet.onboard_routers and (upstream is None or auth != "tls"):
        raise ValueError("trucks with routers of their own need the fleet router's tls/ endpoint and mutual TLS")
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    if ca is None:
        existing = (folder / CA_CERT).is_file() and (folder / CA_KEY).is_file()
        ca = load_authority(folder / CA_CERT, folder / CA_KEY) if existing else new_authority(folder)
    names = router_hosts(hosts)
    issue_router(ca, folder, hosts=names, days=days)
    if auth == "tls":
        for identity in fleet.identities():
            issue(ca, identity, folder, days=days, hosts=identity_hosts(identity))
    else:
        _passwords(folder, fleet.identities())
    write_config(folder, fleet, listen, auth, paths_as, upstream)
    return names


def write_config(
    folder: Path,
    fleet: Fleet,
    listen: tuple[str, ...],
    auth: Auth,
    paths_as: Path | None = None,
    upstream: str | Mapping[str, str] | None = None,
) -> None:
    """The router's configuration for ``fleet`` (and each truck router's, with ``upstream``: one endpoint or
    each truck's own) and the fleet itself, into ``folder``."""
    write_router_config(folder, router_config(folder, fleet, listen or (DEFAULT_LISTEN,), auth, paths_as))
    if fleet.onboard_routers and upstream is not None:
        for vehicle in fleet.vehicles:
            endpoint = upstream if isinstance(upstream, str) else upstream[vehicle]
            write_truck_router_config(folder, fleet, vehicle, endpoint, paths_as)
    save_fleet(folder, fleet)


def _passwords(folder: Path, identities: list[str]) -> None:
    lines = []
    for identity in identities:
        line = f"{identity}:{secrets.token_urlsafe(24)}"
        lines.append(line)
        write_private(credentials_path(folder, identity), f"{line}\n".encode())
    write_private(folder / PASSWORDS, ("\n".join(lines) + "\n").encode())
