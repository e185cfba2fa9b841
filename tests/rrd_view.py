"""What a saved ``.rrd`` shows: its blueprint's views read back, each view's entity filter resolved with Rerun's
own rules against the entities the recording holds, and what kind of data each entity carries.

Rerun's filter rules (its ``ViewContents`` queries): each line is ``+ path`` or ``- path`` (``+`` when omitted);
``$origin`` stands for the view's origin; a path ending in ``/**`` matches the path and everything under it,
otherwise only the path itself; ``**`` anywhere else is not a wildcard (``/fleet/**/cmd`` matches nothing). Of
the rules that match an entity, the most specific (the longest path) decides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rerun.chunk import RrdReader

DRAWN_BY = {
    "3D": ("Transform3D", "Boxes3D", "LineStrips3D", "Points3D", "Arrows3D"),
    "TimeSeries": ("Scalars",),
    "TextLog": ("TextLog",),
    "StateTimeline": ("StateChange",),
    "TextDocument": ("TextDocument",),
}
"""The archetypes each view class draws."""


@dataclass
class View:
    kind: str
    name: str
    origin: str
    queries: list[str] = field(default_factory=list)


def views(path: Path) -> list[View]:
    """The blueprint's views, with their class, name, origin and content queries."""
    reader = RrdReader(str(path))
    found: dict[str, View] = {}
    queries: dict[str, list[str]] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        entity = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if entity.startswith("/view/") and entity.count("/") == 2 and "ViewBlueprint:class_identifier" in names:
            row = {n: batch.column(n).to_pylist()[-1] for n in names if n.startswith("ViewBlueprint:")}
            found[entity] = View(
                row["ViewBlueprint:class_identifier"][0],
                (row.get("ViewBlueprint:display_name") or [""])[0],
                (row.get("ViewBlueprint:space_origin") or ["/"])[0],
            )
        elif entity.endswith("/ViewContents") and "ViewContents:query" in names:
            queries[entity.removesuffix("/ViewContents")] = list(batch.column("ViewContents:query").to_pylist()[-1])
    for entity, view in found.items():
        view.queries = queries.get(entity, ["$origin/**"])
    return list(found.values())


def entities(path: Path) -> dict[str, set[str]]:
    """Every entity of the recording and the archetypes it carries."""
    out: dict[str, set[str]] = {}
    for chunk in RrdReader(str(path)).stream():
        kinds = out.setdefault(str(chunk.entity_path), set())
        kinds |= {n.split(":", 1)[0] for n in chunk.to_record_batch().schema.names if ":" in n}
    return out


def _rule(line: str, origin: str) -> tuple[bool, str]:
    line = line.strip()
    include = not line.startswith("-")
    path = line.lstrip("+-").strip().replace("$origin", origin.rstrip("/") or "")
    return include, path


def _matches(path: str, entity: str) -> bool:
    if path.endswith("/**"):
        prefix = path[: -len("/**")]
        return entity == prefix or entity.startswith(prefix + "/") or prefix == ""
    return entity == path


def resolve(view: View, known: dict[str, set[str]]) -> set[str]:
    """The entities the view's filter takes, by Rerun's rules."""
    rules = [_rule(q, view.origin) for q in view.queries]
    taken = set()
    for entity in known:
        deciding = [(len(p), inc) for inc, p in rules if _matches(p, entity)]
        if deciding and max(deciding)[1]:
            taken.add(entity)
    return taken


def shown(view: View, known: dict[str, set[str]]) -> set[str]:
    """The entities the view takes that it can also draw."""
    kinds = DRAWN_BY.get(view.kind, ())
    return {e for e in resolve(view, known) if known[e] & set(kinds)}
