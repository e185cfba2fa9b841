"""Who may do what on the bus: every identity of a fleet, the keys each one may touch, and the router's Zenoh
``access_control`` and ``low_pass_filter`` configuration generated from them. Pure data, no I/O.

An identity is the common name of a process's certificate (or its user name, for user/password authentication):
``localisation/<v>``, ``controller/<v>``, ``plc/<v>``, ``sim``, ``dispatcher``, ``recorder``, ``operator/<name>``,
``viewer``; on a site whose trucks run routers of their own, ``router/<v>`` (the truck's router, to the fleet's)
and ``blackbox/<v>`` (its onboard recorder). The router denies by default and allows each identity exactly what
its role needs; a truck's identities never touch another truck's keys. Zenoh does not tell a subscriber who
published, so the ACL is what makes a payload's self-description trustworthy: with it on, a ``cmd`` can only have
come from the truck's controller, a ``pose`` from its localisation, a ``feedback`` from its plc and an ``estop``
from the dispatcher.

A truck's router speaks for every process on board, so the fleet's router gives ``router/<v>`` the union of that
truck's rights and no more (a truck taken over cannot speak for another), and the truck's router holds an ACL of
its own (``truck_access_control``): its onboard identities, and the fleet's router (``router``, the common name of
its certificate) with what the fleet's services may do to this one truck.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from schemas.common import FLEET_WIDE
from schemas.keys import (
    ALIVE,
    CMD,
    COLLISION,
    DEFAULT_ROOT,
    DISPATCH_GOAL,
    DISPATCH_PLACE,
    DISPATCH_REQUEST,
    ESTOP,
    FEEDBACK,
    GOAL,
    GOAL_CANCEL,
    GOAL_STATUS,
    GRANT,
    HEALTH,
    HEARTBEAT,
    PARAMS,
    POSE,
    SITE,
    STATE,
    TRAFFIC,
    TRAFFIC_EVENT,
    TRUTH,
    VDA5050,
    check_vehicle,
)

FLEET_SERVICES = ("sim", "dispatcher", "recorder", "viewer", "vda5050")
"""Identities that are not per truck and carry no name."""
TRUCK_ROLES = ("localisation", "controller", "plc")
ONBOARD_ROLES = ("router", "blackbox")
"""Per-truck identities of a site whose trucks run their own router (``Fleet.onboard_routers``)."""
UPSTREAM = "router"
"""The fleet router's identity (its certificate's common name), as a truck's router sees it."""
GROUP_ROLES = ("controller", "plc")
"""The services one process may run for several trucks."""
OPERATOR = "operator"
BENCH = "bench"
NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,62}$")


@dataclass(frozen=True)
class Grants:
    """What one identity may do, as key expressions: ``put`` publications; ``subscribe`` to publications;
    ``serve`` queryables; ``query`` queryables; declare liveliness ``token``s; ``watch`` liveliness."""

    put: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    token: tuple[str, ...] = ()
    watch: tuple[str, ...] = ()


@dataclass(frozen=True)
class Fleet:
    """The fleet an ACL is made for: its trucks, its operators and its key root."""

    vehicles: tuple[str, ...]
    operators: tuple[str, ...] = ("default",)
    root: str = DEFAULT_ROOT
    extra: tuple[str, ...] = field(default=())
    """Further fleet-wide identities with the viewer's rights (e.g. a second recorder)."""
    groups: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """Named groups of trucks served by one controller process and one plc process (``--vehicle`` repeated):
    ``controller/<group>`` and ``plc/<group>`` get the union of their trucks' rights, nothing more."""
    bench: bool = False
    """Add the ``bench`` identity, which may do anything under the root and ``bench/**`` (the benchmarks' own
    session, which plays the sensors; never in a site's fleet)."""
    onboard_routers: bool = False
    """Each truck runs its own router (connected to the fleet's) and a black box: ``router/<v>`` and
    ``blackbox/<v>`` are identities too."""

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        for vehicle in self.vehicles:
            check_vehicle(vehicle)
        for name in self.operators:
            if not NAME.match(name):
                raise ValueError(f"invalid operator name {name!r}: expected {NAME.pattern}")
        if len(set(self.vehicles)) != len(self.vehicles):
            raise ValueError("a vehicle is listed twice")
        for group, members in self.groups:
            if not NAME.match(group) or group in self.vehicles:
                raise ValueError(f"invalid group name {group!r}: a name ({NAME.pattern}) that is not a vehicle's")
            unknown = [v for v in members if v not in self.vehicles]
            if unknown or not members:
                raise ValueError(f"group {group!r}: {unknown or 'no'} vehicles not of this fleet")

    def identities(self) -> list[str]:
        """Every identity of the fleet, trucks first."""
        roles = (*TRUCK_ROLES, *ONBOARD_ROLES) if self.onboard_routers else TRUCK_ROLES
        out = [f"{role}/{v}" for v in self.vehicles for role in roles]
        out += [f"{role}/{group}" for group, _ in self.groups for role in GROUP_ROLES]
        out += list(FLEET_SERVICES) + [f"{OPERATOR}/{name}" for name in self.operators] + list(self.extra)
        return [*out, BENCH] if self.bench else out


def _own(service: str, vehicle: str, root: str) -> tuple[list[str], list[str]]:
    """A service's health key and liveliness token."""
    return [HEALTH.key(vehicle, service, root)], [ALIVE.key(vehicle, service, root)]


def grants(identity: str, fleet: Fleet) -> Grants:
    """What ``identity`` may do in ``fleet`` (``ValueError`` for an identity the fleet does not have)."""
    r = fleet.root
    role, _, name = identity.partition("/")
    everyone = ALIVE.pattern("*", r)
    members = dict(fleet.groups).get(name)
    if role in GROUP_ROLES and members is not None:
        return _union([grants(f"{role}/{v}", fleet) for v in members])
    if role in ONBOARD_ROLES and fleet.onboard_routers and name in fleet.vehicles:
        return _onboard(role, name, fleet)
    if role in TRUCK_ROLES:
        if name not in fleet.vehicles:
            raise ValueError(f"{identity}: {name!r} is not a vehicle of this fleet")
        health, token = _own(role, name, r)
        if role == "localisation":
            return Grants(
                put=(POSE.key(name, root=r), *health), subscribe=(FEEDBACK.key(name, root=r),), token=tuple(token)
            )
        if role == "controller":
            return Grants(
                put=(CMD.key(name, root=r), STATE.key(name, root=r), GOAL_STATUS.key(name, root=r),
                     PARAMS.key(name, root=r), *health),
                subscribe=(POSE.key(name, root=r), ESTOP.key(name, root=r), FEEDBACK.key(name, root=r),
                           HEARTBEAT.key(FLEET_WIDE, root=r), GRANT.key(name, root=r)),
                serve=(GOAL.key(name, root=r), GOAL_CANCEL.key(name, root=r)),
                token=tuple(token),
            )  # fmt: skip
        return Grants(
            put=(FEEDBACK.key(name, root=r), *health),
            subscribe=(CMD.key(name, root=r), ESTOP.key(name, root=r)),
            token=tuple(token),
        )
    if identity == BENCH and fleet.bench:
        anything = (f"{r}/**", "bench/**")
        return Grants(put=anything, subscribe=anything, serve=anything, query=anything, token=anything, watch=anything)
    if name and role != OPERATOR and identity not in fleet.extra:
        raise ValueError(f"{identity}: not an identity of this fleet")
    health, token = _own(role, FLEET_WIDE, r) if role in FLEET_SERVICES else ([], [])
    if role == "sim":
        trucks = [k for v in fleet.vehicles for k in (TRUTH.key(v, root=r), COLLISION.key(v, root=r))]
        return Grants(put=(*trucks, *health), token=tuple(token))
    if role == "dispatcher":
        return Grants(
            put=(
                *(k for v in fleet.vehicles for k in (ESTOP.key(v, root=r), GRANT.key(v, root=r))),
                *(spec.key(FLEET_WIDE, root=r) for spec in (HEARTBEAT, TRAFFIC, TRAFFIC_EVENT, SITE)),
                *health,
            ),
            subscribe=tuple(spec.pattern("*", r) for spec in (POSE, GOAL_STATUS, STATE, FEEDBACK)),  # as declared
            serve=(f"{r}/{FLEET_WIDE}/dispatcher/**",),
            query=tuple(k for v in fleet.vehicles for k in (GOAL.key(v, root=r), GOAL_CANCEL.key(v, root=r))),
            token=tuple(token),
            watch=(everyone,),
        )
    if role == "vda5050":  # drives through the dispatcher, reads what it reports, mirrors its MQTT traffic
        return Grants(
            put=(*(VDA5050.pattern(v, r) for v in fleet.vehicles), *health),
            subscribe=(
                *(spec.pattern("*", r) for spec in (POSE, GOAL_STATUS, FEEDBACK)),  # as declared
                TRAFFIC.key(FLEET_WIDE, root=r),
                SITE.key(FLEET_WIDE, root=r),
            ),
            query=tuple(spec.key(FLEET_WIDE, root=r) for spec in (DISPATCH_GOAL, DISPATCH_PLACE, DISPATCH_REQUEST)),
            token=tuple(token),
            watch=(everyone,),
        )
    if role == "recorder":
        return Grants(put=tuple(health), subscribe=(f"{r}/**",), token=tuple(token), watch=(everyone,))
    if role == "viewer" or identity in fleet.extra:
        return Grants(subscribe=(f"{r}/**",), watch=(everyone,))
    if role == OPERATOR:
        if name not in fleet.operators:
            raise ValueError(f"{identity}: {name!r} is not an operator of this fleet")
        return Grants(
            subscribe=(GOAL_STATUS.pattern("*", r), STATE.pattern("*", r), TRAFFIC.key(FLEET_WIDE, root=r)),
            query=(f"{r}/{FLEET_WIDE}/dispatcher/**",),
            watch=(everyone,),
        )
    raise ValueError(f"{identity}: not an identity of this fleet")


def _union(parts: list[Grants]) -> Grants:
    return Grants(*(tuple(dict.fromkeys(k for g in parts for k in getattr(g, f))) for f in Grants.__dataclass_fields__))


def _onboard(role: str, vehicle: str, fleet: Fleet) -> Grants:
    """A truck's black box (its own topics; health and token under the truck's keys) or its router (everything
    its onboard processes may do, and the simulator's truth of this truck where one runs on board, as in the lab)."""
    r = fleet.root
    health, token = _own("recorder", vehicle, r)
    black_box = Grants(put=tuple(health), subscribe=(f"{r}/{vehicle}/**",), token=tuple(token))
    if role == "blackbox":
        return black_box
    onboard = [grants(f"{process}/{vehicle}", fleet) for process in TRUCK_ROLES]
    return _union([*onboard, black_box, Grants(put=(TRUTH.key(vehicle, root=r), COLLISION.key(vehicle, root=r)))])


def upstream_grants(vehicle: str, fleet: Fleet) -> Grants:
    """What the fleet's router may do on ``vehicle``'s router, for the fleet's services behind it: stop and beat
    for this truck, ask its goal queryables, hear all it says and see its liveliness (and declare the fleet's)."""
    r = fleet.root
    return Grants(
        put=(ESTOP.key(vehicle, root=r), GRANT.key(vehicle, root=r), HEARTBEAT.key(FLEET_WIDE, root=r)),
        subscribe=(f"{r}/**",),
        query=(GOAL.key(vehicle, root=r), GOAL_CANCEL.key(vehicle, root=r)),
        token=(ALIVE.pattern(FLEET_WIDE, r),),
        watch=(ALIVE.pattern("*", r),),
    )


def truck_access_control(fleet: Fleet, vehicle: str) -> dict[str, Any]:
    """Zenoh's ``access_control`` for ``vehicle``'s own router: default deny; its onboard identities, the
    simulator (this truck's truth only) and the fleet's router (``upstream_grants``), by certificate name."""
    if not fleet.onboard_routers or vehicle not in fleet.vehicles:
        raise ValueError(f"{vehicle!r} runs no router of its own in this fleet")
    sim = Grants(
        put=(TRUTH.key(vehicle, root=fleet.root), COLLISION.key(vehicle, root=fleet.root),
             *_own("sim", FLEET_WIDE, fleet.root)[0])
    )  # fmt: skip
    parties = [(f"{role}/{vehicle}", grants(f"{role}/{vehicle}", fleet)) for role in (*TRUCK_ROLES, "blackbox")]
    parties += [("sim", sim), (UPSTREAM, upstream_grants(vehicle, fleet))]
    return _section(parties, fleet.root, "cert_common_names")


def _rule(rule_id: str, flow: str, messages: list[str], keys: tuple[str, ...]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": list(keys)}


def rules_for(identity: str, g: Grants, root: str = DEFAULT_ROOT) -> list[dict[str, Any]]:
    """The router's allow rules for one identity: ``ingress`` is what the router takes from it, ``egress`` what
    the router hands to it.

    A declared publisher (or querier) sends only once the router has told it that a subscriber (queryable)
    exists, and a rule matches a declaration only when it includes the declared expression: so a publisher may
    learn of every subscription under the root (``fleet/**`` of the recorder, ``fleet/*/pose`` of the
    dispatcher). That tells it which keys are listened to, never what is said on them."""
    out: list[dict[str, Any]] = []
    outside = tuple(k for k in (*g.put, *g.query) if not k.startswith(f"{root}/"))  # the bench's own keys
    everything = (f"{root}/**", *outside)

    def add(suffix: str, flow: str, messages: list[str], keys: tuple[str, ...]) -> None:
        if keys:
            out.append(_rule(f"{identity} {suffix}", flow, messages, keys))

    add("puts", "ingress", ["put"], g.put)
    add("learns of subscribers", "egress", ["declare_subscriber"], everything if g.put else ())
    add("subscribes", "ingress", ["declare_subscriber"], g.subscribe)
    add("receives", "egress", ["put"], g.subscribe)
    add("serves", "ingress", ["declare_queryable", "reply"], g.serve)
    add("is asked", "egress", ["query"], g.serve)
    add("asks", "ingress", ["query"], g.query)
    add("learns of queryables", "egress", ["declare_queryable"], everything if g.query else ())
    add("is answered", "egress", ["reply"], g.query)
    add("declares", "ingress", ["liveliness_token"], g.token)
    add("watches", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], g.watch)
    add("sees", "egress", ["liveliness_token", "reply"], g.watch)
    return out


def access_control(fleet: Fleet, by: str = "cert_common_names") -> dict[str, Any]:
    """Zenoh's ``access_control`` section for ``fleet``: default deny, one subject per identity (matched by its
    certificate's common name, or ``by="usernames"`` for user/password authentication)."""
    if by not in ("cert_common_names", "usernames"):
        raise ValueError(f"subjects by {by!r}: expected cert_common_names or usernames")
    return _section([(i, grants(i, fleet)) for i in fleet.identities()], fleet.root, by)


def _section(parties: list[tuple[str, Grants]], root: str, by: str) -> dict[str, Any]:
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for identity, granted in parties:
        own = rules_for(identity, granted, root)
        rules += own
        subjects.append({"id": identity, by: [identity]})
        policies.append({"id": identity, "rules": [r["id"] for r in own], "subjects": [identity]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


SIZE_CLASSES: tuple[tuple[str, int, tuple[str, ...]], ...] = (
    (
        "samples",
        4 * 1024,
        ("pose", "truth", "cmd", "feedback", "state", "estop", "goal/status", "goal", "goal/cancel", "heartbeat"),
    ),
    ("reports", 64 * 1024, ("params", "health/*")),
    ("dispatcher", 1024 * 1024, ()),
)
"""Key classes and the largest payload the router carries on each (bytes): the samples are a few hundred bytes,
a health report or the controller's settings a few KB; the dispatcher's requests and replies carry missions and
the fleet's status (a thousand steps, a hundred trucks)."""
MAX_MESSAGE = 1024 * 1024
"""The router's limit on any message (Zenoh's default is 1 GiB)."""


def size_filters(fleet: Fleet) -> list[dict[str, Any]]:
    """Zenoh's ``low_pass_filter`` section: each key class's largest message, both ways."""
    r = fleet.root
    out = []
    for name, limit, suffixes in SIZE_CLASSES:
        keys = [f"{r}/*/{s}" for s in suffixes] or [f"{r}/{FLEET_WIDE}/dispatcher/**"]
        out.append(
            {
                "id": name,
                "messages": ["put", "delete", "query", "reply"],
                "flows": ["ingress", "egress"],
                "key_exprs": keys,
                "size_limit": limit,
            }
        )
    return out
