"""The network lab's topology and its impairments as commands: pure data, nothing run here.

One Linux network namespace for the fleet server and one per truck, each joined to a bridge in a hub namespace
by a veth pair (the truck's Wi-Fi). Addresses are private to the lab (``SUBNET``), inside namespaces it creates,
and deleting the namespaces removes everything. A truck's link is impaired on the truck's side and on the fleet
server's side alike, so both directions lose what a Wi-Fi dropout would lose:

- ``cut``: every packet between the truck and the rest dropped (iptables, silently: no sender sees an error);
- ``loss``: a random share of them dropped (iptables' ``statistic`` match);
- ``rate``: both directions limited by a token bucket (``tc tbf``);
- ``heal``: all of it removed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

SUBNET = "10.77.0"
"""The lab's /24: the fleet server is .1, truck *i* (from 1) is .(10 + i)."""
CHAIN = "FFLAB"
"""The iptables chain a truck's impairments live in (jumped to from INPUT for its link; the fleet server has one
per truck, for the packets from that truck's address); ``heal`` flushes them."""
ZENOH_PORT = 7447
RELAY_PORT = 7500
"""The first of the fleet server's delay-relay ports, one per truck."""
SYN_LINEAR = 30
"""SYN retransmissions 1 s apart before the kernel backs off: a dropout of up to half a minute is followed by a
rejoin within a second."""
RTO_MIN = "20ms"
"""TCP's retransmission timeout floor on the lab's (the Wi-Fi's) route: at 20 % loss each way a segment lost
three times in a row waited 0.2 + 0.4 + 0.8 s under Linux's default floor, past the 1 s lease, and the truck
flapped offline; the timeout still adapts upward to the link's own round trips above the floor."""
TAG = re.compile(r"^[a-z0-9]{1,8}$")


@dataclass(frozen=True)
class Node:
    """One namespace of the lab: its name, its address on the lab's bridge and its interface there."""

    name: str
    netns: str
    address: str
    hub_port: str
    """The veth end on the hub's bridge."""

    @property
    def router(self) -> str:
        """The endpoint its router listens on, for the other nodes."""
        return f"tcp/{self.address}:{ZENOH_PORT}"


@dataclass(frozen=True)
class Topology:
    trucks: tuple[str, ...]
    tag: str = "ff"
    """Prefix of every namespace, so that two labs (or a stale one) never mix."""

    def __post_init__(self) -> None:
        if not TAG.match(self.tag):
            raise ValueError(f"lab tag {self.tag!r}: expected {TAG.pattern}")
        if not self.trucks or len(self.trucks) > 200:
            raise ValueError(f"a lab has 1 to 200 trucks, not {len(self.trucks)}")
        if len(set(self.trucks)) != len(self.trucks):
            raise ValueError("a truck is listed twice")

    @property
    def hub(self) -> str:
        return f"{self.tag}-hub"

    @property
    def fleet(self) -> Node:
        return Node("fleet", f"{self.tag}-fleet", f"{SUBNET}.1", "v-fleet")

    def truck(self, vehicle: str) -> Node:
        if vehicle not in self.trucks:
            raise ValueError(f"no truck {vehicle!r} in this lab (it has {', '.join(self.trucks)})")
        i = self.trucks.index(vehicle) + 1
        return Node(vehicle, f"{self.tag}-t{i}", f"{SUBNET}.{10 + i}", f"v-t{i}")

    def relay_port(self, vehicle: str) -> int:
        """The fleet server's port of a truck's delay relay (``tools.lab.relay``)."""
        return RELAY_PORT + self.trucks.index(self.truck(vehicle).name)

    def nodes(self) -> list[Node]:
        return [self.fleet, *(self.truck(v) for v in self.trucks)]

    def namespaces(self) -> list[str]:
        return [self.hub, *(node.netns for node in self.nodes())]

    # -- building it -----------------------------------------------------------------------------------------
    def setup(self) -> list[list[str]]:
        """Commands that build the lab (run as root, in order)."""
        commands = [["ip", "netns", "add", ns] for ns in self.namespaces()]
        commands += [["ip", "-n", ns, "link", "set", "lo", "up"] for ns in self.namespaces()]
        commands += [
            ["ip", "-n", self.hub, "link", "add", "br0", "type", "bridge"],
            ["ip", "-n", self.hub, "link", "set", "br0", "up"],
        ]
        for node in self.nodes():
            commands += [
                ["ip", "-n", self.hub, "link", "add", node.hub_port, "type", "veth", "peer", "name", "eth0",
                 "netns", node.netns],
                ["ip", "-n", self.hub, "link", "set", node.hub_port, "master", "br0", "up"],
                ["ip", "-n", node.netns, "addr", "add", f"{node.address}/24", "dev", "eth0"],
                ["ip", "-n", node.netns, "link", "set", "eth0", "up"],
            ]  # fmt: skip
        fleet = self.fleet.netns
        for vehicle in self.trucks:
            truck = self.truck(vehicle)
            commands += [
                _iptables(truck.netns, "-N", CHAIN),
                _iptables(truck.netns, "-A", "INPUT", "-i", "eth0", "-j", CHAIN),
                _iptables(fleet, "-N", _chain(truck)),
                _iptables(fleet, "-A", "INPUT", "-s", truck.address, "-j", _chain(truck)),
            ]
        return commands

    def tuning(self) -> list[list[str]]:
        """What a site's hosts are told to set (docs/site.md), set in the lab's namespaces: SYNs 1 s apart for
        the first ``SYN_LINEAR`` retransmissions, so a connection attempted during a dropout gets through within
        a second of the link's return (Linux ≥ 6.5; older kernels keep their backoff); and a retransmission
        timeout floor of ``RTO_MIN`` on the Wi-Fi's route, so a segment lost twice or three times in a row is
        resent within the link's 1 s lease (Linux's 200 ms floor, doubled at each loss, is not)."""
        syn = f"net.ipv4.tcp_syn_linear_timeouts={SYN_LINEAR}"
        commands = [["ip", "netns", "exec", node.netns, "sysctl", "-qw", syn] for node in self.nodes()]
        return commands + [
            ["ip", "-n", node.netns, "route", "replace", f"{SUBNET}.0/24", "dev", "eth0", "proto", "kernel",
             "scope", "link", "src", node.address, "rto_min", RTO_MIN]
            for node in self.nodes()
        ]  # fmt: skip

    def teardown(self) -> list[list[str]]:
        """Commands that remove the lab (each may fail when already gone)."""
        return [["ip", "netns", "del", ns] for ns in reversed(self.namespaces())]

    # -- impairing one truck's link --------------------------------------------------------------------------
    def heal(self, vehicle: str) -> list[list[str]]:
        """Remove a cut or a loss (see ``unlimit`` for a rate)."""
        truck = self.truck(vehicle)
        return [_iptables(truck.netns, "-F", CHAIN), _iptables(self.fleet.netns, "-F", _chain(truck))]

    def unlimit(self, vehicle: str) -> list[list[str]]:
        """Remove a rate limit (each command fails harmlessly when there was none)."""
        truck = self.truck(vehicle)
        return [
            ["tc", "-n", truck.netns, "qdisc", "del", "dev", "eth0", "root"],
            ["tc", "-n", self.hub, "qdisc", "del", "dev", truck.hub_port, "root"],
        ]

    def cut(self, vehicle: str) -> list[list[str]]:
        """A full partition: nothing passes either way until ``heal``."""
        return self.loss(vehicle, 1.0)

    def loss(self, vehicle: str, share: float) -> list[list[str]]:
        """Drop ``share`` (0 < share ≤ 1) of the packets each way; replaces an earlier loss or cut."""
        if not 0.0 < share <= 1.0:
            raise ValueError(f"loss must be in (0, 1], got {share!r}")
        truck = self.truck(vehicle)
        match = [] if share >= 1.0 else ["-m", "statistic", "--mode", "random", "--probability", f"{share:.4f}"]
        return [
            *self.heal(vehicle),
            _iptables(truck.netns, "-A", CHAIN, *match, "-j", "DROP"),
            _iptables(self.fleet.netns, "-A", _chain(truck), *match, "-j", "DROP"),
        ]

    def rate(self, vehicle: str, kbit: float) -> list[list[str]]:
        """Limit both directions to ``kbit`` kbit/s (a token bucket of 4 KB, queueing at most 400 ms)."""
        if not 1.0 <= kbit <= 10_000_000.0:
            raise ValueError(f"rate must be 1 kbit/s to 10 Gbit/s, got {kbit!r}")
        truck = self.truck(vehicle)
        tbf = ["tbf", "rate", f"{kbit:g}kbit", "burst", "4kb", "latency", "400ms"]
        return [
            ["tc", "-n", truck.netns, "qdisc", "replace", "dev", "eth0", "root", *tbf],
            ["tc", "-n", self.hub, "qdisc", "replace", "dev", truck.hub_port, "root", *tbf],
        ]


def _iptables(netns: str, *rule: str) -> list[str]:
    return ["ip", "netns", "exec", netns, "iptables", "-w", *rule]


def _chain(truck: Node) -> str:
    """The fleet server's chain for one truck's packets."""
    return f"{CHAIN}-{truck.hub_port[2:]}"
