"""One truck's VDA 5050 order book: what a master control asked for, what is left of it, and why an order is
refused (pure logic, no I/O; the gateway feeds it and acts on what it returns).

The rules follow the standard's order handling (``docs/vda5050.md``):
- an order's nodes have even sequence ids and its edges the odd ones between them; the released part (the
  base) is a prefix, the rest (the horizon) is shown in the state but not driven;
- an update of the same order (a higher ``orderUpdateId``) or a new order while one is active must stitch
  onto the end of the current base; the same ``orderUpdateId`` again is ignored, a lower one refused;
- a new order on an idle truck must start where the truck is (within the first node's deviation);
- the truck drives each released edge as one goal to the edge's end node, in sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from schemas.vda5050 import (
    ActionState,
    ActionStatus,
    Edge,
    EdgeState,
    Node,
    NodeState,
    Order,
    OutNodePosition,
    VdaError,
    error,
)

DEFAULT_TOLERANCE_POSITION = 0.05
"""m: the truck's own tolerance (``forkfleet goal``'s default), used where a node allows any deviation (0)."""
DEFAULT_TOLERANCE_HEADING = 0.02
MIN_TOLERANCE_POSITION = 0.01
"""m: the NAV200 cannot confirm less (the controller refuses tighter goals)."""
MIN_TOLERANCE_HEADING = 0.003
INSIDE_SHARE = 0.5
"""A goal's tolerance is this share of the node's allowed deviation: the truck stops well inside it."""
MAX_ACTION_STATES = 100
MIN_SPEED = 0.05
"""m/s: an edge's ``maxSpeed`` below this is refused (the truck would not get anywhere)."""
PASS_THROUGH = 0.25
"""m: an intermediate node allowing this much deviation or more is passed through without stopping."""


@dataclass(frozen=True)
class Target:
    """One goal the truck is to drive: the end node of a released edge."""

    node_id: str
    sequence_id: int
    x: float
    y: float
    theta: float
    tolerance_position: float
    tolerance_heading: float
    max_speed: float | None = None
    """The edge's ``maxSpeed`` (m/s), the goal's speed limit; ``None``: the truck's own."""
    pass_radius: float | None = None
    """An intermediate node that allows at least ``PASS_THROUGH`` of deviation is passed through: it counts as
    reached once the truck is within this radius of it (half its deviation), and the next goal is sent at once.
    ``None``: the truck stops on it."""
    pass_heading: float | None = None
    """With ``pass_radius``: the heading error allowed there too (half the node's ``allowedDeviationTheta``), or
    ``None`` when the node allows any heading."""


@dataclass(frozen=True)
class Site:
    """What an order is checked against: the site's map and the truck's workspace."""

    map_id: str = "site"
    bounds: tuple[float, float, float, float] = (-100.0, 100.0, -100.0, 100.0)
    start_radius: float = 0.5
    """m: how far the truck may be from a new order's first node when the node allows any deviation (0)."""


@dataclass
class OrderBook:
    """The current order of one truck (empty until the first is accepted)."""

    order_id: str = ""
    order_update_id: int = 0
    zone_set_id: str | None = None
    last_node_id: str = ""
    last_node_sequence_id: int = 0
    last_position: tuple[float, float] | None = None
    """Where the last node is (the start of the next edge)."""
    nodes: list[Node] = field(default_factory=list)
    """Nodes not yet traversed (base and horizon), in sequence: the state's nodeStates."""
    edges: list[Edge] = field(default_factory=list)
    """Edges not yet traversed: the state's edgeStates."""
    action_states: dict[str, ActionState] = field(default_factory=dict)
    paused: bool = False
    cancelling: bool = False
    """A cancelOrder is under way: nothing more is driven, the nodes stay until the truck has stopped."""
    failed: str | None = None
    """Why the current target could not be reached (the order stays until the master cancels or replaces it)."""

    # -- queries ---------------------------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        """Something released is left to drive."""
        return any(n.released for n in self.nodes) or any(e.released for e in self.edges)

    def base_end(self) -> tuple[str, int]:
        """The last released node of the order (reached or not): where an update must stitch on."""
        released = [n for n in self.nodes if n.released]
        if released:
            return released[-1].nodeId, released[-1].sequenceId
        return self.last_node_id, self.last_node_sequence_id

    def next_target(self, pose: tuple[float, float, float] | None) -> Target | None:
        """The goal to drive now: the end of the first released edge, unless paused or failed."""
        if self.paused or self.cancelling or self.failed is not None or not self.edges or not self.edges[0].released:
            return None
        edge = self.edges[0]
        end = next((n for n in self.nodes if n.nodeId == edge.endNodeId and n.sequenceId == edge.sequenceId + 1), None)
        if end is None or end.nodePosition is None:
            return None
        start = self.last_position or (None if pose is None else (pose[0], pose[1]))
        target = target_for(end, start, edge.maxSpeed)
        following = next((e for e in self.edges if e.sequenceId == end.sequenceId + 1), None)
        deviation = end.nodePosition.allowedDeviationXY or 0.0
        if following is not None and following.released and deviation >= PASS_THROUGH:
            theta = end.nodePosition.allowedDeviationTheta
            heading = INSIDE_SHARE * theta if theta else None
            target = replace(target, pass_radius=INSIDE_SHARE * deviation, pass_heading=heading)
        return target

    def node_states(self) -> list[NodeState]:
        """The nodes left, as the state shows them (built unvalidated: every value comes from a validated order)."""
        return [
            NodeState.model_construct(
                nodeId=n.nodeId,
                sequenceId=n.sequenceId,
                nodeDescription=n.nodeDescription,
                released=n.released,
                nodePosition=None
                if n.nodePosition is None
                else OutNodePosition.model_construct(
                    x=n.nodePosition.x,
                    y=n.nodePosition.y,
                    theta=n.nodePosition.theta,
                    allowedDeviationXy=n.nodePosition.allowedDeviationXY,
                    allowedDeviationTheta=n.nodePosition.allowedDeviationTheta,
                    mapId=n.nodePosition.mapId,
                ),
            )
            for n in self.nodes
        ]

    def edge_states(self) -> list[EdgeState]:
        return [
            EdgeState.model_construct(
                edgeId=e.edgeId, sequenceId=e.sequenceId, edgeDescription=e.edgeDescription, released=e.released
            )
            for e in self.edges
        ]

    # -- changes ---------------------------------------------------------------------------------------------
    def receive(
        self, order: Order, site: Site, pose: tuple[float, float, float] | None, estop: str
    ) -> tuple[str, list[VdaError]]:
        """Take an order or an update. Returns what became of it (``accepted``, ``ignored`` or ``rejected``) and
        the errors to report (each names the ``orderId`` and ``orderUpdateId``)."""
        refs = order_refs(order)
        problems = check_order(order, site)
        if problems:
            return "rejected", problems
        if estop != "NONE":
            return "rejected", [error("orderError", f"the e-stop is engaged ({estop})", **refs)]
        if self.cancelling:
            return "rejected", [
                error("orderError", "the current order is being cancelled: send it again after", **refs)
            ]
        same = order.orderId == self.order_id
        if same and order.orderUpdateId < self.order_update_id:
            text = f"orderUpdateId {order.orderUpdateId} is older than the current {self.order_update_id}"
            return "rejected", [error("orderUpdateError", text, **refs)]
        if same and order.orderUpdateId == self.order_update_id:
            return "ignored", []
        first = order.nodes[0]
        if same or self.active:
            end_id, end_seq = self.base_end()
            if (first.nodeId, first.sequenceId) != (end_id, end_seq):
                text = (
                    f"the order's first node {first.nodeId!r} (sequenceId {first.sequenceId}) does not stitch onto "
                    f"the end of the current base {end_id!r} (sequenceId {end_seq})"
                )
                return "rejected", [error("orderUpdateError", text, nodeId=first.nodeId, **refs)]
            self._stitch(order)
            return "accepted", []
        reach = _first_node_reach(first, pose, site.start_radius)
        if reach is not None:
            return "rejected", [error("noRouteError", reach, nodeId=first.nodeId, **refs)]
        self._start(order)
        return "accepted", []

    def _start(self, order: Order) -> None:
        self.order_id, self.order_update_id, self.zone_set_id = order.orderId, order.orderUpdateId, order.zoneSetId
        first = order.nodes[0]
        self.last_node_id, self.last_node_sequence_id = first.nodeId, first.sequenceId
        self.last_position = _point(first)
        self.nodes, self.edges = list(order.nodes[1:]), list(order.edges)
        self.action_states.clear()
        self.failed = None

    def _stitch(self, order: Order) -> None:
        self.order_id, self.order_update_id, self.zone_set_id = order.orderId, order.orderUpdateId, order.zoneSetId
        kept = [n for n in self.nodes if n.released]
        seen = {(n.nodeId, n.sequenceId) for n in kept}
        self.nodes = kept + [n for n in order.nodes if (n.nodeId, n.sequenceId) not in seen and n is not order.nodes[0]]
        self.edges = [e for e in self.edges if e.released] + list(order.edges)
        self.failed = None

    def reached(self, node_id: str, sequence_id: int) -> None:
        """The truck arrived at ``node_id``: it and the edge to it are traversed."""
        node = next((n for n in self.nodes if n.sequenceId == sequence_id), None)
        if node is not None:
            self.last_position = _point(node)
        self.edges = [e for e in self.edges if e.sequenceId >= sequence_id]
        self.nodes = [n for n in self.nodes if n.sequenceId > sequence_id]
        self.last_node_id, self.last_node_sequence_id = node_id, sequence_id

    def cancel(self) -> None:
        """Drop what is left of the order (its id stays, as the standard asks)."""
        self.nodes, self.edges = [], []
        self.paused = self.cancelling = False
        self.failed = None

    def record_action(self, state: ActionState) -> None:
        self.action_states[state.actionId] = state
        while len(self.action_states) > MAX_ACTION_STATES:
            self.action_states.pop(next(iter(self.action_states)))


def order_refs(order: Order) -> dict[str, object]:
    """The references every error about ``order`` carries, so that a master can match it to the order."""
    return {
        "topic": "order",
        "headerId": order.headerId,
        "orderId": order.orderId,
        "orderUpdateId": order.orderUpdateId,
    }


def check_order(order: Order, site: Site) -> list[VdaError]:
    """What is wrong with an order on its own (its structure, its map, its workspace, its actions)."""
    refs = order_refs(order)
    nodes, edges = order.nodes, order.edges
    if len(edges) != len(nodes) - 1:
        text = f"{len(nodes)} nodes need {len(nodes) - 1} edges between them, not {len(edges)}"
        return [error("validationError", text, **refs)]
    base = nodes[0].sequenceId
    if base % 2:
        return [error("validationError", "a node's sequenceId must be even", nodeId=nodes[0].nodeId, **refs)]
    for i, node in enumerate(nodes):
        if node.sequenceId != base + 2 * i:
            text = f"node {node.nodeId!r} has sequenceId {node.sequenceId}, expected {base + 2 * i}"
            return [error("validationError", text, nodeId=node.nodeId, **refs)]
    for i, edge in enumerate(edges):
        if edge.sequenceId != base + 2 * i + 1:
            text = f"edge {edge.edgeId!r} has sequenceId {edge.sequenceId}, expected {base + 2 * i + 1}"
            return [error("validationError", text, edgeId=edge.edgeId, **refs)]
        if (edge.startNodeId, edge.endNodeId) != (nodes[i].nodeId, nodes[i + 1].nodeId):
            text = f"edge {edge.edgeId!r} must join {nodes[i].nodeId!r} to {nodes[i + 1].nodeId!r}"
            return [error("validationError", text, edgeId=edge.edgeId, **refs)]
        if edge.released != nodes[i + 1].released:
            text = f"edge {edge.edgeId!r} is released={edge.released} but its end node is not"
            return [error("validationError", text, edgeId=edge.edgeId, **refs)]
    released = [n.released for n in nodes]
    if not released[0] or (False in released and True in released[released.index(False) :]):
        return [error("validationError", "the released nodes (the base) must come first", **refs)]
    problems: list[VdaError] = []
    x_min, x_max, y_min, y_max = site.bounds
    for node in nodes:
        where = node.nodePosition
        if where is None:
            text = f"node {node.nodeId!r} has no nodePosition: this truck navigates freely and needs one"
            problems.append(error("validationError", text, nodeId=node.nodeId, **refs))
        elif where.mapId != site.map_id:
            text = f"node {node.nodeId!r} is on map {where.mapId!r}; this truck knows only {site.map_id!r}"
            problems.append(error("noRouteError", text, nodeId=node.nodeId, mapId=where.mapId, **refs))
        elif not (x_min <= where.x <= x_max and y_min <= where.y <= y_max):
            text = (
                f"node {node.nodeId!r} at ({where.x:g}, {where.y:g}) is outside the workspace "
                f"x {x_min:g}…{x_max:g}, y {y_min:g}…{y_max:g}"
            )
            problems.append(error("noRouteError", text, nodeId=node.nodeId, **refs))
        elif where.allowedDeviationXY and where.allowedDeviationXY < MIN_TOLERANCE_POSITION:
            text = f"node {node.nodeId!r} allows {where.allowedDeviationXY:g} m; the truck confirms ≥ 0.01 m"
            problems.append(error("orderError", text, nodeId=node.nodeId, **refs))
    for edge in edges:
        if edge.maxSpeed is not None and edge.maxSpeed < MIN_SPEED:
            text = f"edge {edge.edgeId!r} allows {edge.maxSpeed:g} m/s; this truck cannot drive below {MIN_SPEED:g} m/s"
            problems.append(error("orderError", text, edgeId=edge.edgeId, **refs))
    actions = [a for n in nodes for a in n.actions] + [a for e in edges for a in e.actions]
    for action in actions:
        text = f"action {action.actionType!r} cannot be done by this truck (it drives; it has no node actions)"
        problems.append(error("orderError", text, actionId=action.actionId, actionType=action.actionType, **refs))
    return problems


def _first_node_reach(first: Node, pose: tuple[float, float, float] | None, radius: float) -> str | None:
    """Why a new order's first node is not where the truck is, or ``None`` (it is within its deviation)."""
    where = first.nodePosition
    if where is None:
        return None
    if pose is None:
        return "the truck's position is not known, so it cannot start an order"
    allowed = where.allowedDeviationXY or radius
    off = math.hypot(pose[0] - where.x, pose[1] - where.y)
    if off > allowed:
        return f"the first node {first.nodeId!r} is {off:.2f} m from the truck (allowed {allowed:g} m)"
    return None


def _point(node: Node) -> tuple[float, float] | None:
    return None if node.nodePosition is None else (node.nodePosition.x, node.nodePosition.y)


def target_for(node: Node, start: tuple[float, float] | None, max_speed: float | None = None) -> Target:
    """The goal for a node: its pose (a heading along the way there when it has none) and a tolerance well inside
    its allowed deviation."""
    where = node.nodePosition
    assert where is not None
    theta = where.theta
    if theta is None:
        dx, dy = (where.x - start[0], where.y - start[1]) if start is not None else (0.0, 0.0)
        theta = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-6 else 0.0
    position = DEFAULT_TOLERANCE_POSITION
    if where.allowedDeviationXY:
        position = max(MIN_TOLERANCE_POSITION, min(position, INSIDE_SHARE * where.allowedDeviationXY))
    heading = DEFAULT_TOLERANCE_HEADING
    if where.allowedDeviationTheta:
        heading = max(MIN_TOLERANCE_HEADING, min(heading, INSIDE_SHARE * where.allowedDeviationTheta))
    wrapped = math.remainder(theta, math.tau)
    return Target(node.nodeId, node.sequenceId, where.x, where.y, wrapped if wrapped > -math.pi else math.pi,
                  position, heading, max_speed)  # fmt: skip


def instant_action_state(action_id: str, action_type: str, status: ActionStatus, result: str = "") -> ActionState:
    return ActionState(
        actionId=action_id, actionType=action_type, actionStatus=status, resultDescription=result or None
    )
