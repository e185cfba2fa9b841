"""The network lab's topology and impairments as commands (pure: nothing is run)."""

from __future__ import annotations

import pytest

from tools.lab.topology import CHAIN, SUBNET, Topology


def test_every_node_has_its_namespace_address_and_port_on_the_hub() -> None:
    lab = Topology(("forklift-1", "forklift-2"), tag="ab1")
    assert lab.namespaces() == ["ab1-hub", "ab1-fleet", "ab1-t1", "ab1-t2"]
    assert lab.fleet.address == f"{SUBNET}.1" and lab.fleet.router == f"tcp/{SUBNET}.1:7447"
    assert [lab.truck(v).address for v in lab.trucks] == [f"{SUBNET}.11", f"{SUBNET}.12"]
    setup = [" ".join(c) for c in lab.setup()]
    assert all(any(f"netns add {ns}" in c for c in setup) for ns in lab.namespaces())
    assert sum("type veth" in c for c in setup) == 3  # the fleet server and each truck
    assert " ".join(lab.teardown()[0]) == "ip netns del ab1-t2"


def test_a_cut_drops_both_ways_and_heal_flushes_exactly_those_rules() -> None:
    lab = Topology(("forklift-1", "forklift-2"))
    cut = [" ".join(c) for c in lab.cut("forklift-2")]
    assert f"ip netns exec ff-t2 iptables -w -A {CHAIN} -j DROP" in cut
    assert f"ip netns exec ff-fleet iptables -w -A {CHAIN}-t2 -j DROP" in cut
    heal = [" ".join(c) for c in lab.heal("forklift-2")]
    assert heal == [f"ip netns exec ff-t2 iptables -w -F {CHAIN}", f"ip netns exec ff-fleet iptables -w -F {CHAIN}-t2"]
    assert not any("ff-t1" in c for c in cut + heal)  # the other truck is left alone


def test_loss_and_rate_are_bounded_and_say_what_is_wrong() -> None:
    lab = Topology(("forklift-1",))
    loss = [" ".join(c) for c in lab.loss("forklift-1", 0.2)]
    assert any("--mode random --probability 0.2000 -j DROP" in c for c in loss)
    assert any("tbf rate 64kbit" in " ".join(c) for c in lab.rate("forklift-1", 64))
    with pytest.raises(ValueError, match=r"loss must be in \(0, 1\]"):
        lab.loss("forklift-1", 1.5)
    with pytest.raises(ValueError, match="rate must be"):
        lab.rate("forklift-1", 0.0)
    with pytest.raises(ValueError, match="no truck 'forklift-9' in this lab"):
        lab.cut("forklift-9")
    with pytest.raises(ValueError, match="lab tag"):
        Topology(("forklift-1",), tag="Bad Tag")
    with pytest.raises(ValueError, match="listed twice"):
        Topology(("forklift-1", "forklift-1"))


def test_tuning_sets_the_syn_spacing_and_the_retransmission_floor_on_every_node() -> None:
    topology = Topology(("forklift-1", "forklift-2"), tag="ffq")
    commands = topology.tuning()
    for node in topology.nodes():
        mine = [c for c in commands if node.netns in c]
        assert any("net.ipv4.tcp_syn_linear_timeouts=30" in c for c in mine), node
        route = next(c for c in mine if "route" in c)
        assert route[route.index("rto_min") + 1] == "20ms" and route[route.index("src") + 1] == node.address
