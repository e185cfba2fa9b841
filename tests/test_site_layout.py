"""Site layouts: LIF files read with clear errors, ``forkfleet layout check`` finding each kind of error with the
id at fault (exit 2), the reference warehouse as committed equal to its generator, and routes on it."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest

from schemas.lif import LifFile
from schemas.vehicle import PAPER_TRUCK
from services.common.site.check import check_site
from services.common.site.layout import LayoutError, load_layout, load_site, parse_lif
from services.common.site.resources import site_starts
from services.common.site.routes import Motion, NoRoute, Router
from sim import warehouse
from tools.cli import main as forkfleet

SITES = Path(__file__).resolve().parents[1] / "deploy" / "sites"


def test_the_committed_reference_warehouse_is_what_the_generator_writes() -> None:
    assert json.loads((SITES / "warehouse.lif.json").read_text()) == warehouse.lif()
    assert json.loads((SITES / "warehouse.site.json").read_text()) == warehouse.site()


def test_the_reference_warehouse_is_a_real_small_site_and_checks_clean(capsys: pytest.CaptureFixture[str]) -> None:
    site = load_site(SITES / "warehouse.site.json")
    layout = site.layout
    xs = [n.nodePosition.x for n in layout.nodes]
    ys = [n.nodePosition.y for n in layout.nodes]
    assert max(xs) - min(xs) > 40 and max(ys) - min(ys) > 20
    assert len(layout.stations) >= 20
    assert (
        forkfleet(["layout", "check", str(SITES / "warehouse.lif.json"), "--site", str(SITES / "warehouse.site.json")])
        == 0
    )
    out = capsys.readouterr().out
    assert "0 errors" in out


def test_the_lif_file_round_trips_through_its_models() -> None:
    data = warehouse.lif()
    data["layouts"][0]["nodes"][0]["vendorExtra"] = {"colour": "red"}  # kept, not lost
    lif = LifFile.model_validate(data)
    again = json.loads(lif.model_dump_json(exclude_none=True))
    assert again["layouts"][0]["nodes"][0]["vendorExtra"] == {"colour": "red"}
    assert LifFile.model_validate(again) == lif


def test_a_lif_file_of_the_wrong_shape_is_an_error_naming_the_field() -> None:
    data = warehouse.lif()
    del data["layouts"][0]["nodes"][3]["nodePosition"]
    with pytest.raises(LayoutError, match=r"layouts\.0\.nodes\.3\.nodePosition"):
        parse_lif(data, "bad.lif.json")


def _written(tmp_path: Path, lif: dict[str, Any], site: dict[str, Any] | None = None) -> tuple[Path, Path | None]:
    lif_path = tmp_path / "site.lif.json"
    lif_path.write_text(json.dumps(lif))
    if site is None:
        return lif_path, None
    site_path = tmp_path / "site.site.json"
    site_path.write_text(json.dumps({"layout": lif_path.name, **site}))
    return lif_path, site_path


def _problems(tmp_path: Path, lif: dict[str, Any], site: dict[str, Any] | None = None) -> list[str]:
    lif_path, site_path = _written(tmp_path, lif, site)
    loaded = load_layout(lif_path, site_path)
    profiles = {PAPER_TRUCK.name: PAPER_TRUCK}
    return [str(p) for p in check_site(loaded, profiles, site_starts(loaded, profiles)) if p.severity == "error"]


def _layout(lif: dict[str, Any]) -> dict[str, Any]:
    layout: dict[str, Any] = lif["layouts"][0]
    return layout


def _edge(lif: dict[str, Any], edge_id: str) -> dict[str, Any]:
    return next(e for e in _layout(lif)["edges"] if e["edgeId"] == edge_id)


def _node(lif: dict[str, Any], node_id: str) -> dict[str, Any]:
    return next(n for n in _layout(lif)["nodes"] if n["nodeId"] == node_id)


def _broken(change: str) -> tuple[dict[str, Any], dict[str, Any] | None]:
    lif = copy.deepcopy(warehouse.lif())
    site: dict[str, Any] | None = None
    if change == "unknown node":
        _edge(lif, "A1-A2")["endNodeId"] = "NOWHERE"
    elif change == "duplicate":
        _layout(lif)["nodes"].append(copy.deepcopy(_node(lif, "M05")))
    elif change == "station":
        _layout(lif)["stations"][4]["interactionNodeIds"] = []
    elif change == "keep-out":
        site = {"keep_out": [{"id": "pillar", "polygon": [[12.3, 13.6], [13.3, 13.6], [13.3, 14.6], [12.3, 14.6]]}]}
    elif change == "undrivable":
        _edge(lif, "M05-M06")["vehicleTypeEdgeProperties"][0]["maxSpeed"] = 0.01
    elif change == "unreachable":
        node = copy.deepcopy(_node(lif, "M05"))
        node["nodeId"], node["nodePosition"] = "ISLAND", {"x": 30.0, "y": 1.0}
        _layout(lif)["nodes"].append(node)
    elif change == "start":
        site = {"start_nodes": {"forklift-1": "P1", "forklift-2": "NOPE"}, "vehicles": 2}
    return lif, site


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ("unknown node", "error: A1-A2: its end node 'NOWHERE' is not in the layout"),
        ("duplicate", "error: M05: node id used 2 times"),
        ("station", "error: S-A5: has no interaction node"),
        ("keep-out", "error: B2: lies inside keep-out pillar"),
        ("undrivable", "error: M05-M06: maxSpeed 0.01 m/s is below 0.05 m/s"),
        ("unreachable", "error: ISLAND: no truck can reach it from where the trucks start"),
        ("start", "error: forklift-2: start node 'NOPE' is not on the layout"),
    ],
)
def test_layout_check_names_each_kind_of_error_with_the_id_at_fault(
    tmp_path: Path, change: str, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    lif, site = _broken(change)
    if change in ("unknown node", "duplicate"):
        lif_path, site_path = _written(tmp_path, lif, site)
        args = ["layout", "check", str(lif_path)] + (["--site", str(site_path)] if site_path else [])
        assert forkfleet(args) == 2
        assert expected in capsys.readouterr().out
        return
    assert expected in _problems(tmp_path, lif, site)


def test_layout_check_of_a_file_that_is_not_json_says_so_and_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.lif.json"
    bad.write_text("{ not json")
    assert forkfleet(["layout", "check", str(bad)]) == 2
    assert "bad.lif.json" in capsys.readouterr().err


def test_layout_show_draws_the_site(tmp_path: Path) -> None:
    out = tmp_path / "layout.png"
    assert forkfleet(["layout", "show", str(SITES / "warehouse.lif.json"), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _router() -> Router:
    site = load_site(SITES / "warehouse.site.json")
    return Router(site.map_for(PAPER_TRUCK.name), Motion.for_profile(PAPER_TRUCK, site.traffic.rotation_threshold))


def test_a_route_keeps_to_the_one_way_aisles_and_docks_forks_first() -> None:
    router = _router()
    route = router.route("P1", -math.pi / 2, "B3D")
    edges = [s.edge.id for s in route.steps]
    # Aisle B runs south: the truck enters it from the top (through a northbound aisle), never north up it.
    assert edges[-3:] == ["B5-B4", "B4-B3", "B3-B3D"]
    assert not {"B1-B2", "B2-B3", "B3-B4", "B4-B5"} & set(edges)
    assert route.steps[-1].edge.heading == pytest.approx(math.pi)  # forks into the bay
    assert route.time > 0


def test_a_route_passes_nodes_without_stopping_unless_it_turns() -> None:
    router = _router()
    route = router.route("M01", 0.0, "M09")
    assert route.steps[-1].edge.end == "M09"
    assert [s.stop for s in route.steps] == [True] + [False] * (len(route.steps) - 1)
    assert all(s.turn == 0.0 for s in route.steps) and route.final_turn == 0.0


def test_no_route_says_why() -> None:
    router = _router()
    with pytest.raises(NoRoute, match="not on the layout"):
        router.route("P1", 0.0, "NOWHERE")
