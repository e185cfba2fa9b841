"""Trucks with bodies: contacts between footprints and with the site's keep-outs (a collision, as a bumper feels
it), the least distance between two trucks, and each truck's protective field — the area a safety laser scanner
watches in the direction of travel, as long as the truck needs to stop from its speed. Pure geometry on shapely
polygons; the simulators act on what it reports.

The field is a rectangle ahead of the leading edge of the truck (the fork tips driving forwards, the rear
reversing), as wide as what leads (the forks, or the body) plus ``side`` each way, ``base + v·reaction +
v²/(2·braking)`` long. A truck turning on the spot moves its body at v·cos δ ≈ 0.09 v: its field stays short.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from schemas.site import KeepOut
from services.common.site.geometry import placed

NEAR = 3.0
"""m: trucks' footprints farther apart than this are not measured one against the other (the least distance
reported is then at least this)."""


@dataclass(frozen=True)
class FieldParams:
    base: float = 0.05
    """m: the field's length at a standstill (creeping into a dock)."""
    reaction: float = 0.1
    """s: the scanner's and the PLC's response time."""
    braking: float = 1.0
    """m/s²: the drive's service braking."""
    side: float = 0.05
    """m beyond the leading part's width on either side."""
    moving: float = 0.01
    """m/s of body speed below which no field is watched."""


@dataclass(frozen=True)
class Contact:
    first: str
    second: str
    """Another truck, or a keep-out's id."""
    kind: str
    """``truck`` or ``keep_out``."""
    x: float
    y: float


@dataclass(frozen=True)
class BodyReport:
    contacts: list[Contact]
    fields: list[str | None]
    """Per truck: what its protective field sees (a truck or a keep-out), or ``None``."""
    least_distance: float
    """m: the least distance between two trucks' footprints now (inf with fewer than two)."""
    least_pair: tuple[str, str] | None


def leading_width(corners: NDArray[np.float64]) -> tuple[float, float]:
    """The width of the footprint's front (fork tips) and rear."""
    front = corners[corners[:, 0] == corners[:, 0].max()]
    rear = corners[corners[:, 0] == corners[:, 0].min()]
    return float(np.ptp(front[:, 1])), float(np.ptp(rear[:, 1]))


def field_polygon(
    corners: NDArray[np.float64], pose: tuple[float, float, float], body_speed: float, params: FieldParams
) -> Polygon | None:
    """The protective field at ``pose`` for a signed body speed (> 0 forwards), or ``None`` when standing."""
    speed = abs(body_speed)
    if speed < params.moving:
        return None
    length = params.base + speed * params.reaction + speed * speed / (2.0 * params.braking)
    front_width, rear_width = leading_width(corners)
    if body_speed > 0:
        x0, half = float(corners[:, 0].max()), front_width / 2 + params.side
        box = np.array([(x0, -half), (x0 + length, -half), (x0 + length, half), (x0, half)])
    else:
        x0, half = float(corners[:, 0].min()), rear_width / 2 + params.side
        box = np.array([(x0 - length, -half), (x0, -half), (x0, half), (x0 - length, half)])
    return Polygon(placed(box, *pose))


class Bodies:
    """The trucks' footprints and the keep-outs of one floor."""

    def __init__(
        self,
        names: Sequence[str],
        corners: Sequence[NDArray[np.float64]],
        keep_outs: Sequence[KeepOut],
        field: FieldParams | None = None,
    ) -> None:
        self.names = list(names)
        self.corners = list(corners)
        self.field = field or FieldParams()
        self.keep_out_ids = [k.id for k in keep_outs]
        self.keep_out_shapes = [Polygon(k.polygon) for k in keep_outs]
        self._keep_tree = STRtree(self.keep_out_shapes) if keep_outs else None
        self.reach = max((float(np.max(np.hypot(c[:, 0], c[:, 1]))) for c in corners), default=0.0)
        leading = []
        for c in self.corners:
            front, rear = leading_width(c)
            side = self.field.side
            leading.append((float(c[:, 0].max()), front / 2 + side, float(c[:, 0].min()), rear / 2 + side))
        self._leading = np.array(leading, dtype=float).reshape(-1, 4)

    def footprints(self, poses: NDArray[np.float64]) -> list[Polygon]:
        return list(self._feet(poses))

    def _feet(self, poses: NDArray[np.float64]) -> NDArray[np.object_]:
        rings = np.stack([placed(c, *p) for c, p in zip(self.corners, poses, strict=True)])
        feet: NDArray[np.object_] = shapely.polygons(rings)
        return feet

    def _fields(self, poses: NDArray[np.float64], speeds: NDArray[np.float64]) -> list[Polygon | None]:
        """Every truck's protective field (``field_polygon``, all at once)."""
        p = self.field
        speed = np.abs(speeds)
        length = p.base + speed * p.reaction + speed * speed / (2.0 * p.braking)
        forwards = speeds > 0
        x0 = np.where(forwards, self._leading[:, 0], self._leading[:, 2])
        half = np.where(forwards, self._leading[:, 1], self._leading[:, 3])
        x1 = np.where(forwards, x0 + length, x0 - length)
        local = np.stack([np.stack([x0, -half], 1), np.stack([x1, -half], 1), np.stack([x1, half], 1),
                          np.stack([x0, half], 1)], 1)  # fmt: skip
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        world = np.empty_like(local)
        world[..., 0] = local[..., 0] * c[:, None] - local[..., 1] * s[:, None] + poses[:, None, 0]
        world[..., 1] = local[..., 0] * s[:, None] + local[..., 1] * c[:, None] + poses[:, None, 1]
        shapes = shapely.polygons(world)
        return [shapes[i] if speed[i] >= p.moving else None for i in range(len(speeds))]

    def check(self, poses: NDArray[np.float64], body_speeds: NDArray[np.float64]) -> BodyReport:
        """Contacts, fields and the least distance for trucks at ``poses`` (n × 3) moving at ``body_speeds``."""
        feet = self._feet(poses)
        n = len(feet)
        contacts: list[Contact] = []
        least, pair = math.inf, None
        if n > 1:
            tree = STRtree(feet)
            near_pairs = tree.query(feet, predicate="dwithin", distance=NEAR)
            for i, j in zip(*near_pairs, strict=True):
                if i >= j:
                    continue
                distance = float(shapely.distance(feet[i], feet[j]))
                if distance < least:
                    least, pair = distance, (self.names[i], self.names[j])
                if distance == 0.0:
                    point = feet[i].intersection(feet[j]).representative_point()
                    contacts.append(Contact(self.names[i], self.names[j], "truck", point.x, point.y))
            if pair is None:  # nobody near anyone: the least distance is beyond NEAR
                least = NEAR
        if self._keep_tree is not None:
            for i, k in zip(*self._keep_tree.query(feet, predicate="intersects"), strict=True):
                foot = feet[int(i)]
                point = foot.intersection(self.keep_out_shapes[int(k)]).representative_point()
                contacts.append(Contact(self.names[int(i)], self.keep_out_ids[int(k)], "keep_out", point.x, point.y))
        fields: list[str | None] = [None] * n
        areas = self._fields(poses, body_speeds)
        moving = [i for i, a in enumerate(areas) if a is not None]
        if moving:
            shapes = np.array([areas[i] for i in moving], dtype=object)
            if n > 1:
                for a, j in zip(*tree.query(shapes, predicate="intersects"), strict=True):
                    i = moving[int(a)]
                    if int(j) != i and fields[i] is None:
                        fields[i] = self.names[int(j)]
            if self._keep_tree is not None:
                for a, k in zip(*self._keep_tree.query(shapes, predicate="intersects"), strict=True):
                    i = moving[int(a)]
                    if fields[i] is None:
                        fields[i] = self.keep_out_ids[int(k)]
        return BodyReport(contacts, fields, least, pair)
