"""``forkfleet replay --foxglove``: the copy keeps every forkfleet message and adds Foxglove's frames, scene and
poses, each message valid by Foxglove's JSON Schema and by Foxglove's published definitions (the protobuf
package ``foxglove-schemas-protobuf``), and the layout file names topics the copy has."""

from __future__ import annotations

import datetime as dt
import importlib
import json
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from google.protobuf import json_format
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from mcap.reader import make_reader

from tools import cli
from tools.replay.foxglove import FOXGLOVE_TYPES, schema_of

REPO = Path(__file__).resolve().parents[1]


def proto(kind: str) -> Any:
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{kind}_pb2"), kind)


def _protobuf_json(value: Any, name: str = "") -> Any:
    """Foxglove's JSON encoding as protobuf's: times ``{sec, nsec}`` become RFC 3339 stamps or durations."""
    if isinstance(value, dict):
        if set(value) == {"sec", "nsec"}:
            if name == "lifetime":
                return f"{value['sec']}.{value['nsec']:09d}s"
            moment = dt.datetime.fromtimestamp(value["sec"], dt.UTC).strftime("%Y-%m-%dT%H:%M:%S")
            return f"{moment}.{value['nsec']:09d}Z"
        return {k: _protobuf_json(v, k) for k, v in value.items()}
    if isinstance(value, list):
        return [_protobuf_json(v, name) for v in value]
    return value


def _same_fields(schema: dict[str, Any], descriptor: Descriptor, where: str) -> None:
    """The JSON Schema has exactly the protobuf message's fields, recursively."""
    properties = schema.get("properties", {})
    assert set(properties) == set(descriptor.fields_by_name), where
    for name, field in descriptor.fields_by_name.items():
        if field.type == FieldDescriptor.TYPE_MESSAGE and not field.message_type.full_name.startswith("google."):
            sub = properties[name]
            _same_fields(sub.get("items", sub), field.message_type, f"{where}.{name}")


@pytest.fixture(scope="module")
def exported(stack_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("foxglove") / "run-foxglove.mcap"
    files = sorted(stack_recording.glob("*.mcap"))
    assert cli.main(["replay", *map(str, files), "--foxglove", str(out)]) == 0
    return out


@pytest.mark.parametrize("kind", FOXGLOVE_TYPES)
def test_the_schemas_carried_are_foxgloves_own(kind: str) -> None:
    schema = schema_of(kind)
    assert schema["title"] == f"foxglove.{kind}"
    _same_fields(schema, proto(kind).DESCRIPTOR, kind)


@pytest.mark.timeout(240)
def test_the_copy_keeps_everything_and_adds_valid_foxglove_messages(exported: Path, stack_recording: Path) -> None:
    with exported.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        kinds: Counter[str] = Counter()
        topics: Counter[str] = Counter()
        for schema, channel, message in reader.iter_messages():
            topics[channel.topic] += 1
            if schema is None or not schema.name.startswith("foxglove."):
                continue
            kind = schema.name.removeprefix("foxglove.")
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            assert json.loads(schema.data) == schema_of(kind)
            data = json.loads(message.data)
            jsonschema.validate(data, schema_of(kind))
            json_format.ParseDict(_protobuf_json(data), proto(kind)())
            kinds[kind] += 1
    assert set(kinds) == set(FOXGLOVE_TYPES)
    with sorted(stack_recording.glob("*.mcap"))[0].open("rb") as stream:
        original = Counter(channel.topic for _, channel, _ in make_reader(stream).iter_messages())
    for topic, count in original.items():
        assert topics[topic] >= count, topic  # every forkfleet message copied (rotated parts add up)
    for vehicle in ("forklift-1", "forklift-2"):
        assert topics[f"foxglove/{vehicle}/pose"] == topics[f"fleet/{vehicle}/pose"]
        assert topics[f"foxglove/{vehicle}/scene"] >= 3  # footprint, goal active, goal succeeded
    assert topics["foxglove/tf"] >= topics["fleet/forklift-1/pose"] + topics["fleet/forklift-2/pose"]


def test_the_layout_names_topics_the_copy_has() -> None:
    layout = json.loads((REPO / "docs" / "foxglove-layout.json").read_text())
    config = layout["configById"]
    assert {"foxglove/forklift-1/scene", "foxglove/forklift-2/scene"} <= set(config["3D!fleet"]["topics"])
    for panel, settings in config.items():
        for path in settings.get("paths", []):
            topic, field = path["value"].rsplit(".", 1)
            assert topic.startswith('"fleet/') and topic.endswith('"') and field, (panel, path)

    def panels(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert set(panels(layout["layout"])) == set(config)
