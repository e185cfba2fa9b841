"""The router's configuration for a secured fleet: a TLS-only listener (mutual TLS, or TLS with user/password),
the ACL and the per-key-class size limits of ``schemas.acl``, written as ``router.json5`` (JSON, which JSON5
reads) for ``forkfleet router --config`` and ``zenohd -c`` alike."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from schemas.acl import MAX_MESSAGE, Fleet, access_control, size_filters, truck_access_control
from services.common.tls import ROUTER, router_tls, truck_router_tls
from services.common.zenoh_config import DATA_QUEUE_BATCHES

Auth = Literal["tls", "password"]
DEFAULT_LISTEN = "tls/[::]:7447"
TRUCK_LISTEN = "tls/127.0.0.1:7447"
"""A truck's router listens on its own loopback: the onboard processes connect there."""
FLEET_FILE = "fleet.json"
PASSWORDS = "passwords"


NO_SCOUTING = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
"""A secured router finds its peers by its configuration only."""


def _link(tls: dict[str, Any]) -> dict[str, Any]:
    """``transport/link`` of a secured router: its TLS, the fleet's message limit and queue depth."""
    queue = {"size": {"data": DATA_QUEUE_BATCHES}}
    return {"tls": tls, "rx": {"max_message_size": MAX_MESSAGE}, "tx": {"queue": queue}}


def router_config(
    folder: Path,
    fleet: Fleet,
    listen: tuple[str, ...] = (DEFAULT_LISTEN,),
    auth: Auth = "tls",
    paths_as: Path | None = None,
) -> dict[str, Any]:
    """The router's Zenoh configuration; ``paths_as``: where ``folder`` is mounted where the router runs (a
    container's secrets), so the file paths in it are right there."""
    for endpoint in listen:
        if not endpoint.startswith("tls/"):
            raise ValueError(f"{endpoint}: a secured router listens on tls/ endpoints only")
    base = paths_as or folder.resolve()
    tls = router_tls(base)
    if auth == "password":
        tls["enable_mtls"] = False  # the router still proves who it is; clients prove it by password
    config: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": NO_SCOUTING,
        "transport": {"link": _link(tls)},
        "access_control": access_control(fleet, "cert_common_names" if auth == "tls" else "usernames"),
        "low_pass_filter": size_filters(fleet),
    }
    if auth == "password":
        config["transport"]["auth"] = {"usrpwd": {"dictionary_file": str(base / PASSWORDS)}}
    return config


def truck_router_config(
    folder: Path, fleet: Fleet, vehicle: str, upstream: str, listen: str = TRUCK_LISTEN, paths_as: Path | None = None
) -> dict[str, Any]:
    """A truck's own router: TLS on board and to the fleet's router at ``upstream`` (as ``router/<v>``), and
    the truck's ACL (``schemas.acl.truck_access_control``)."""
    for endpoint in (listen, upstream):
        if not endpoint.startswith("tls/"):
            raise ValueError(f"{endpoint}: a truck's secured router uses tls/ endpoints only")
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "connect": {"endpoints": [upstream]},
        "scouting": NO_SCOUTING,
        "transport": {"link": _link(truck_router_tls(paths_as or folder.resolve(), vehicle))},
        "access_control": truck_access_control(fleet, vehicle),
        "low_pass_filter": size_filters(fleet),
    }


def truck_router_path(folder: Path, vehicle: str) -> Path:
    """Where a truck router's configuration is kept: ``router/<v>.json5``, beside its certificate."""
    return folder / ROUTER / f"{vehicle}.json5"


def write_truck_router_config(
    folder: Path, fleet: Fleet, vehicle: str, upstream: str, paths_as: Path | None = None
) -> Path:
    path = truck_router_path(folder, vehicle)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(truck_router_config(folder, fleet, vehicle, upstream, paths_as=paths_as)) + "\n")
    return path


def write_router_config(folder: Path, config: dict[str, Any]) -> Path:
    path = folder / "router.json5"
    path.write_text(json.dumps(config, indent=2) + "\n")
    return path


def load_fleet(path: Path) -> Fleet:
    """A fleet from JSON: ``vehicles`` (a list of ids, or a count: forklift-1 …), optional ``operators`` and
    ``root`` (a site file of ``forkfleet up --site`` will do). ``ValueError`` with the reason otherwise."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: {error}") from error
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object with 'vehicles'")
    vehicles = data.get("vehicles")
    if isinstance(vehicles, int) and not isinstance(vehicles, bool) and vehicles >= 1:
        vehicles = [f"forklift-{i + 1}" for i in range(vehicles)]
    if not isinstance(vehicles, list) or not all(isinstance(v, str) for v in vehicles):
        raise ValueError(f"{path}: 'vehicles' must be a list of vehicle ids or a count >= 1")
    operators = data.get("operators", ["default"])
    if not isinstance(operators, list) or not all(isinstance(o, str) for o in operators):
        raise ValueError(f"{path}: 'operators' must be a list of names")
    root = data.get("root", "fleet")
    if not isinstance(root, str):
        raise ValueError(f"{path}: 'root' must be a string")
    groups = data.get("groups", {})
    if not isinstance(groups, dict) or not all(
        isinstance(v, list) and all(isinstance(x, str) for x in v) for v in groups.values()
    ):
        raise ValueError(f"{path}: 'groups' must map a name to a list of vehicle ids")
    onboard = data.get("onboard_routers", False)
    if not isinstance(onboard, bool):
        raise ValueError(f"{path}: 'onboard_routers' must be true or false")
    groups_ = tuple((k, tuple(v)) for k, v in groups.items())
    return Fleet(tuple(vehicles), tuple(operators), root, groups=groups_, onboard_routers=onboard)


def save_fleet(folder: Path, fleet: Fleet) -> Path:
    path = folder / FLEET_FILE
    path.write_text(
        json.dumps(
            {
                "vehicles": list(fleet.vehicles),
                "operators": list(fleet.operators),
                "root": fleet.root,
                "groups": {name: list(members) for name, members in fleet.groups},
                "onboard_routers": fleet.onboard_routers,
            }
        )
        + "\n"
    )
    return path
