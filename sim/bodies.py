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
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from schemas.site import KeepOut
from services.common.site.geometry import placed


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

    def footprints(self, poses: NDArray[np.float64]) -> list[Polygon]:
        return [Polygon(placed(c, *p)) for c, p in zip(self.corners, poses, strict=True)]

    def check(self, poses: NDArray[np.float64], body_speeds: NDArray[np.float64]) -> BodyReport:
        """Contacts, fields and the least distance for trucks at ``poses`` (n × 3) moving at ``body_speeds``."""
        feet = self.footprints(poses)
        n = len(feet)
        contacts: list[Contact] = []
        least, pair = math.inf, None
        centres = poses[:, :2]
        near_limit = 2 * self.reach + 3.0
        if n > 1:
            gaps = np.hypot(centres[:, None, 0] - centres[None, :, 0], centres[:, None, 1] - centres[None, :, 1])
            for i, j in zip(*np.nonzero(np.triu(gaps < near_limit, 1)), strict=True):
                distance = feet[i].distance(feet[j])
                if distance < least:
                    least, pair = distance, (self.names[i], self.names[j])
                if distance == 0.0:
                    point = feet[i].intersection(feet[j]).representative_point()
                    contacts.append(Contact(self.names[i], self.names[j], "truck", point.x, point.y))
        if self._keep_tree is not None:
            for i, foot in enumerate(feet):
                for k in self._keep_tree.query(foot, predicate="intersects"):
                    point = foot.intersection(self.keep_out_shapes[int(k)]).representative_point()
                    contacts.append(Contact(self.names[i], self.keep_out_ids[int(k)], "keep_out", point.x, point.y))
        fields: list[str | None] = []
        for i in range(n):
            fields.append(self._field_hit(i, poses, body_speeds[i], feet))
        return BodyReport(contacts, fields, least, pair)

    def _field_hit(self, i: int, poses: NDArray[np.float64], speed: float, feet: list[Polygon]) -> str | None:
        area = field_polygon(self.corners[i], (poses[i, 0], poses[i, 1], poses[i, 2]), float(speed), self.field)
        if area is None:
            return None
        for j, foot in enumerate(feet):
            if j != i and abs(poses[j, 0] - poses[i, 0]) < 2 * self.reach + 3 and area.intersects(foot):
                return self.names[j]
        if self._keep_tree is not None:
            hits = self._keep_tree.query(area, predicate="intersects")
            if len(hits):
                return self.keep_out_ids[int(hits[0])]
        return None
