"""A site's floor as the fleet uses it: the LIF layout read for one vehicle type (nodes, directed edges with the
truck's heading on each, stations), the keep-outs, and where trucks start. Built once from the files; pure after
that.

A LIF file says per vehicle type which nodes and edges it may use; a truck's profile name is its vehicle type.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from pydantic import ValidationError

from schemas.lif import Edge, Layout, LifFile, Node, OrientationType, RotationAtNode
from schemas.site import KeepOut, SiteFile, TrafficSettings


class LayoutError(ValueError):
    """A layout or site that cannot be used; the message names the file and the element at fault."""


@dataclass(frozen=True)
class MapNode:
    id: str
    x: float
    y: float
    theta: float | None = None
    """The heading the layout asks for on this node (``None``: any)."""


@dataclass(frozen=True)
class MapEdge:
    """One directed edge as this vehicle type drives it."""

    id: str
    start: str
    end: str
    length: float
    direction: float
    """rad: the way from start to end."""
    heading: float
    """rad: the truck's body heading while on it (``direction`` driving forwards, ``direction + π`` reversing)."""
    max_speed: float | None
    rotate_start: RotationAtNode = RotationAtNode.BOTH
    rotate_end: RotationAtNode = RotationAtNode.BOTH

    @property
    def reverse(self) -> bool:
        """The truck drives this edge backwards (forks trailing)."""
        return math.cos(self.heading - self.direction) < 0.0


@dataclass
class SiteMap:
    """The layout for one vehicle type, with the site's keep-outs."""

    vehicle_type: str
    nodes: dict[str, MapNode]
    edges: dict[str, MapEdge]
    stations: dict[str, tuple[str, ...]]
    """station id → its interaction nodes."""
    keep_outs: list[KeepOut] = field(default_factory=list)
    parking: tuple[str, ...] = ()
    layout_id: str = ""

    @cached_property
    def out_edges(self) -> dict[str, list[MapEdge]]:
        out: dict[str, list[MapEdge]] = {n: [] for n in self.nodes}
        for edge in self.edges.values():
            out[edge.start].append(edge)
        return out

    @cached_property
    def in_edges(self) -> dict[str, list[MapEdge]]:
        into: dict[str, list[MapEdge]] = {n: [] for n in self.nodes}
        for edge in self.edges.values():
            into[edge.end].append(edge)
        return into

    @cached_property
    def station_nodes(self) -> frozenset[str]:
        return frozenset(n for nodes in self.stations.values() for n in nodes)

    def headings(self, node: str) -> list[float]:
        """Every heading a truck may have standing on ``node``: those of the edges in and out, and the node's own."""
        found = [e.heading for e in self.in_edges[node]] + [e.heading for e in self.out_edges[node]]
        own = self.nodes[node].theta
        return [*found, own] if own is not None else found

    def nearest_nodes(self, x: float, y: float, count: int = 3) -> list[tuple[float, str]]:
        """The ``count`` nodes nearest (x, y), with their distances, nearest first."""
        ranked = sorted((math.hypot(n.x - x, n.y - y), n.id) for n in self.nodes.values())
        return ranked[:count]


@dataclass(frozen=True)
class Site:
    """A site file with its layout read and checked for shape (``check.check_site`` finds the rest)."""

    path: Path | None
    file: SiteFile
    lif: LifFile
    layout: Layout

    @property
    def traffic(self) -> TrafficSettings:
        return self.file.traffic

    def map_for(self, vehicle_type: str) -> SiteMap:
        """The layout as trucks of ``vehicle_type`` may use it (``LayoutError`` if it offers them nothing)."""
        site_map = build_map(self.layout, vehicle_type, self.file.keep_outs(), tuple(self.file.parking))
        if not site_map.nodes:
            known = sorted({p.vehicleTypeId for n in self.layout.nodes for p in n.vehicleTypeNodeProperties})
            raise LayoutError(
                f"layout {self.layout.layoutId!r} has no node for vehicle type {vehicle_type!r} "
                f"(its vehicle types: {', '.join(known) or 'none'}); a truck's profile name is its vehicle type"
            )
        return site_map


def read_json(path: Path, what: str) -> object:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise LayoutError(f"{path}: no such {what} file") from None
    except OSError as error:
        raise LayoutError(f"{path}: {error.strerror or error}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise LayoutError(f"{path}: not JSON: {error}") from None


def _problems(error: ValidationError) -> str:
    return "; ".join(
        f"{'.'.join(str(p) for p in item['loc']) or '(top level)'}: {item['msg']}" for item in error.errors()[:5]
    )


def parse_lif(data: object, where: str) -> LifFile:
    try:
        return LifFile.model_validate(data)
    except ValidationError as error:
        raise LayoutError(f"{where}: not a LIF 1.x layout: {_problems(error)}") from None


def parse_site(data: object, where: str) -> SiteFile:
    try:
        return SiteFile.model_validate(data)
    except ValidationError as error:
        raise LayoutError(f"{where}: {_problems(error)}") from None


def pick_layout(lif: LifFile, layout_id: str | None, where: str) -> Layout:
    if layout_id is not None:
        for layout in lif.layouts:
            if layout.layoutId == layout_id:
                return layout
        raise LayoutError(f"{where}: no layout {layout_id!r} (layouts: {', '.join(x.layoutId for x in lif.layouts)})")
    if len(lif.layouts) > 1:
        ids = ", ".join(x.layoutId for x in lif.layouts)
        raise LayoutError(f'{where}: {len(lif.layouts)} layouts ({ids}): name one with "layout_id" in the site file')
    return lif.layouts[0]


def load_site(path: Path) -> Site:
    """A site file and the layout it names (``LayoutError`` naming the file and field at fault)."""
    site_file = parse_site(read_json(path, "site"), str(path))
    if site_file.layout is None:
        raise LayoutError(f'{path}: names no "layout" (a LIF file): nothing to route on')
    layout_path = Path(site_file.layout)
    if not layout_path.is_absolute():
        layout_path = path.parent / layout_path
    lif = parse_lif(read_json(layout_path, "LIF layout"), str(layout_path))
    return Site(path, site_file, lif, pick_layout(lif, site_file.layout_id, str(layout_path)))


def load_layout(path: Path, site_path: Path | None = None) -> Site:
    """A LIF file on its own (an empty site around it), or with ``site_path``'s keep-outs and starts."""
    if site_path is not None:
        site = load_site(site_path)
        if site_path.parent.joinpath(site.file.layout or "").resolve() != path.resolve():
            raise LayoutError(f"{site_path} names layout {site.file.layout!r}, not {path}")
        return site
    lif = parse_lif(read_json(path, "LIF layout"), str(path))
    return Site(None, SiteFile(layout=str(path)), lif, pick_layout(lif, None, str(path)))


def edge_geometry(edge: Edge, start: Node, end: Node, vehicle_type: str) -> MapEdge | None:
    """The edge for one vehicle type (``None`` if that type has no property on it)."""
    prop = next((p for p in edge.vehicleTypeEdgeProperties if p.vehicleTypeId == vehicle_type), None)
    if prop is None:
        return None
    dx = end.nodePosition.x - start.nodePosition.x
    dy = end.nodePosition.y - start.nodePosition.y
    direction = math.atan2(dy, dx)
    orientation = prop.vehicleOrientation or 0.0
    heading = orientation if prop.orientationType is OrientationType.GLOBAL else direction + orientation
    return MapEdge(
        id=edge.edgeId,
        start=edge.startNodeId,
        end=edge.endNodeId,
        length=math.hypot(dx, dy),
        direction=direction,
        heading=math.remainder(heading, math.tau),
        max_speed=prop.maxSpeed,
        rotate_start=prop.rotationAtStartNodeAllowed,
        rotate_end=prop.rotationAtEndNodeAllowed,
    )


def build_map(layout: Layout, vehicle_type: str, keep_outs: list[KeepOut], parking: tuple[str, ...] = ()) -> SiteMap:
    """The layout for ``vehicle_type``. Elements with broken references are left out (``check`` names them)."""
    nodes: dict[str, MapNode] = {}
    raw: dict[str, Node] = {}
    for node in layout.nodes:
        prop = next((p for p in node.vehicleTypeNodeProperties if p.vehicleTypeId == vehicle_type), None)
        if prop is None or node.nodeId in nodes:
            continue
        raw[node.nodeId] = node
        nodes[node.nodeId] = MapNode(node.nodeId, node.nodePosition.x, node.nodePosition.y, prop.theta)
    edges: dict[str, MapEdge] = {}
    for edge in layout.edges:
        if edge.edgeId in edges or edge.startNodeId not in raw or edge.endNodeId not in raw:
            continue
        mapped = edge_geometry(edge, raw[edge.startNodeId], raw[edge.endNodeId], vehicle_type)
        if mapped is not None and mapped.length > 0.0:
            edges[edge.edgeId] = mapped
    stations = {
        s.stationId: tuple(n for n in s.interactionNodeIds if n in nodes)
        for s in layout.stations
        if any(n in nodes for n in s.interactionNodeIds)
    }
    return SiteMap(vehicle_type, nodes, edges, stations, keep_outs, parking, layout.layoutId)
