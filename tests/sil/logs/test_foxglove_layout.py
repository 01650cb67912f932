"""The Foxglove layout (``docs/foxglove/formation-sil-layout.json``) against a real flight log.

A real ``sil run`` (Case 1, 3 UAVs, 3 s) writes the log. Every topic the layout names must be a
channel of that log; every message path (``/topic.field[0].sub``) must resolve, field by field,
in the schema the log embeds for that channel (the protobuf descriptors or the JSON schema, as
Foxglove reads them) and in the channel's first message; every frame it names must be a frame of
``/tf``. So a renamed channel or field fails here instead of leaving an empty panel.
"""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from mcap.reader import make_reader
from sil_processes import SIL, WORK_DIR

from sil.logs.reader import LogContents, decode, read_log

ROOT = Path(__file__).resolve().parents[3]
LAYOUT = ROOT / "docs" / "foxglove" / "formation-sil-layout.json"
DOC = ROOT / "docs" / "foxglove.md"
#: The panel types the layout may use (Foxglove's ids: the Log panel's is ``RosOut``).
PANEL_TYPES = {"3D", "Plot", "RosOut", "RawMessages", "Tab"}
#: The schemas the 3D panel draws.
SCENE_SCHEMAS = {"foxglove.SceneUpdate", "foxglove.FrameTransforms", "foxglove.PoseInFrame"}
#: A message path as the layout writes them: a topic, then ``.field`` or ``.field[index]``
#: (Foxglove's grammar allows more; the layout keeps to what this test can check).
_PATH = re.compile(r"(?P<topic>(?:/[A-Za-z0-9_-]+)+)(?P<fields>(?:\.[A-Za-z0-9_-]+(?:\[\d+\])?)*)")
_ELEMENT = re.compile(r"\.(?P<name>[A-Za-z0-9_-]+)(?:\[(?P<index>\d+)\])?")
_NUMERIC = {
    FieldDescriptor.CPPTYPE_INT32, FieldDescriptor.CPPTYPE_INT64, FieldDescriptor.CPPTYPE_UINT32,
    FieldDescriptor.CPPTYPE_UINT64, FieldDescriptor.CPPTYPE_DOUBLE, FieldDescriptor.CPPTYPE_FLOAT,
    FieldDescriptor.CPPTYPE_BOOL, FieldDescriptor.CPPTYPE_ENUM,
}


@pytest.fixture(scope="module")
def layout() -> dict[str, Any]:
    return json.loads(LAYOUT.read_text())


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("foxglove") / "case1.mcap"
    out = subprocess.run([*SIL, "run", "--inprocess", "--case", "1", "--duration", "3",
                          "--log", str(path)],
                         cwd=WORK_DIR, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return path


@pytest.fixture(scope="module")
def contents(log: Path) -> LogContents:
    return read_log(log)


@pytest.fixture(scope="module")
def schemas(log: Path) -> dict[str, tuple[str, str, bytes]]:
    """Topic -> (schema name, schema encoding, schema data), as embedded in the log."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    out = {}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        out[channel.topic] = (schema.name, schema.encoding, schema.data)
    return out


# ------------------------------------------------------------------------- the layout's parts

def panel_type(panel_id: str) -> str:
    return panel_id.split("!", 1)[0]


def layout_leaves(node: Any) -> Iterator[str]:
    """The panel ids of a layout tree (``direction``/``first``/``second``/``splitPercentage``)."""
    if isinstance(node, str):
        yield node
        return
    assert isinstance(node, dict), node
    assert set(node) <= {"direction", "first", "second", "splitPercentage"}, node
    assert node["direction"] in ("row", "column"), node
    assert 0 < node.get("splitPercentage", 50) < 100, node
    yield from layout_leaves(node["first"])
    yield from layout_leaves(node["second"])


def references(panel_id: str, config: dict[str, Any]) -> tuple[list[str], list[str], list[str]]:
    """(topics, message paths, frames) a panel names."""
    kind = panel_type(panel_id)
    topics: list[str] = []
    paths: list[str] = []
    frames: list[str] = []
    if kind == "3D":
        topics += list(config.get("topics", {}))
        if config.get("followTf"):
            frames.append(config["followTf"])
        frames += [layer["frameId"] for layer in config.get("layers", {}).values()
                   if layer.get("frameId")]
    elif kind == "Plot":
        paths += [entry["value"] for entry in config["paths"]]
    elif kind == "RosOut":
        topics.append(config["topicToRender"])
    elif kind == "RawMessages":
        paths.append(config["topicPath"])
    return topics, paths, frames


def strings_with_slash(value: Any) -> Iterator[str]:
    """Every key or string value of a panel's config that starts with ``/`` (a topic)."""
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(key, str) and key.startswith("/"):
                yield key
            yield from strings_with_slash(item)
    elif isinstance(value, list):
        for item in value:
            yield from strings_with_slash(item)
    elif isinstance(value, str) and value.startswith("/"):
        yield value


def split_path(path: str) -> tuple[str, list[tuple[str, int | None]]]:
    match = _PATH.fullmatch(path)
    assert match is not None, f"{path!r} is not a message path this test can check"
    elements = [(m["name"], None if m["index"] is None else int(m["index"]))
                for m in _ELEMENT.finditer(match["fields"])]
    return match["topic"], elements


def all_references(layout: dict[str, Any]) -> tuple[set[str], set[str], set[str]]:
    topics: set[str] = set()
    paths: set[str] = set()
    frames: set[str] = set()
    for panel_id, config in layout["configById"].items():
        t, p, f = references(panel_id, config)
        topics.update(t)
        paths.update(p)
        frames.update(f)
    return topics, paths, frames


# ------------------------------------------------------------------------- schema walking

def protobuf_leaf(name: str, data: bytes, elements: list[tuple[str, int | None]]) -> str:
    """Walk ``elements`` through the protobuf schema ``name``; the kind of what it ends on."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(file)
    message: Descriptor | None = pool.FindMessageTypeByName(name)
    kind = "message"
    for i, (field_name, index) in enumerate(elements):
        assert message is not None, f"{field_name}: the field before it is not a message"
        field = message.fields_by_name.get(field_name)
        where = f"{message.full_name}.{field_name}"
        assert field is not None, f"{where}: no such field ({sorted(message.fields_by_name)})"
        if index is not None:
            assert field.is_repeated, f"{where} is not an array: [{index}]"
        elif field.is_repeated and i < len(elements) - 1:
            raise AssertionError(f"{where} is an array: index it")
        message = field.message_type
        if message is not None:
            kind = "message"
        elif field.is_repeated and index is None:
            kind = "array"
        else:
            kind = "number" if field.cpp_type in _NUMERIC else "other"
    return kind


def json_leaf(name: str, data: bytes, elements: list[tuple[str, int | None]]) -> str:
    """Walk ``elements`` through the JSON schema ``name``; the kind of what it ends on."""
    node: dict[str, Any] = json.loads(data)
    kind = "message"
    for field_name, index in elements:
        properties = node.get("properties", {})
        assert field_name in properties, (
            f"{name} has no field {field_name!r} (it has {sorted(properties)})")
        node = properties[field_name]
        if index is not None:
            assert node.get("type") == "array", f"{name}.{field_name} is not an array"
            node = node["items"]
        types = node.get("type")
        types = set(types) if isinstance(types, list) else {types}
        if "object" in types:
            kind = "message"
        elif "array" in types:
            kind = "array"
        else:
            kind = "number" if types & {"number", "integer", "boolean"} else "other"
    return kind


def value_at(message: Any, elements: list[tuple[str, int | None]]) -> Any:
    """The value a path picks out of a decoded message (a protobuf object or a dict)."""
    value = message
    for field_name, index in elements:
        value = value[field_name] if isinstance(value, dict) else getattr(value, field_name)
        if index is not None:
            assert index < len(value), f"{field_name}[{index}]: only {len(value)} entries"
            value = value[index]
    return value


def foxglove_json_schema_problems(schema: dict[str, Any], where: str) -> list[str]:
    """What Foxglove's JSON-schema reader refuses in ``schema`` (the rules of ``parseJsonSchema``
    in foxglove/mcap ``typescript/support``: every property one ``type`` of boolean, string,
    number, integer, object or array of those; a list of types such as ``["number", "null"]``
    is an error for the whole channel)."""
    if schema.get("type") != "object":
        return [f"{where}: type {schema.get('type')!r}, not 'object'"]
    problems = []
    for name, field in schema.get("properties", {}).items():
        key = f"{where}.{name}"
        kind = field.get("type")
        if "oneOf" in field:
            if not all(isinstance(alt.get("const"), int | float) for alt in field["oneOf"]):
                problems.append(f"{key}: oneOf other than numeric constants")
        elif kind == "object":
            problems += foxglove_json_schema_problems(field, key)
        elif kind == "array":
            item = field.get("items", {})
            if item.get("type") == "object":
                problems += foxglove_json_schema_problems(item, f"{key}[]")
            elif item.get("type") not in ("boolean", "string", "number", "integer"):
                problems.append(f"{key}[]: type {item.get('type')!r}")
        elif kind not in ("boolean", "string", "number", "integer"):
            problems.append(f"{key}: type {kind!r}")
        elif kind == "string" and field.get("contentEncoding") not in (None, "base64"):
            problems.append(f"{key}: contentEncoding {field['contentEncoding']!r}")
    return problems


# ------------------------------------------------------------------------- the tests

def test_the_layout_is_a_foxglove_layout(layout: dict[str, Any]) -> None:
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig",
                           "layout"}
    config = layout["configById"]
    for panel_id in config:
        assert panel_type(panel_id) in PANEL_TYPES and "!" in panel_id, panel_id
    placed = list(layout_leaves(layout["layout"]))
    for panel_id, panel in config.items():
        if panel_type(panel_id) == "Tab":
            assert 0 <= panel["activeTabIdx"] < len(panel["tabs"])
            for tab in panel["tabs"]:
                assert tab["title"]
                placed += list(layout_leaves(tab["layout"]))
    assert sorted(placed) == sorted(config), "every panel placed exactly once"
    for panel_id, panel in config.items():
        topics, paths, _ = references(panel_id, panel)
        named = set(topics) | {split_path(p)[0] for p in paths} | set(paths)
        unchecked = set(strings_with_slash(panel)) - named
        assert not unchecked, f"{panel_id} names {unchecked} where this test does not look"


def test_every_topic_the_layout_names_is_a_channel_of_the_log(
        layout: dict[str, Any], contents: LogContents,
        schemas: dict[str, tuple[str, str, bytes]]) -> None:
    topics, paths, _ = all_references(layout)
    named = topics | {split_path(p)[0] for p in paths}
    missing = sorted(t for t in named if t not in contents.channels)
    assert not missing, f"not channels of the log: {missing}"
    for panel_id, config in layout["configById"].items():
        panel_topics, _, _ = references(panel_id, config)
        for topic in panel_topics:
            expected = SCENE_SCHEMAS if panel_type(panel_id) == "3D" else {"foxglove.Log"}
            assert schemas[topic][0] in expected, (panel_id, topic, schemas[topic][0])


def test_every_message_path_resolves_in_the_schema_and_the_messages(
        layout: dict[str, Any], contents: LogContents,
        schemas: dict[str, tuple[str, str, bytes]]) -> None:
    plotted = {entry["value"] for panel_id, config in layout["configById"].items()
               if panel_type(panel_id) == "Plot" for entry in config["paths"]}
    _, paths, _ = all_references(layout)
    assert plotted, "the layout plots something"
    for path in sorted(paths):
        topic, elements = split_path(path)
        name, encoding, data = schemas[topic]
        if encoding == "protobuf":
            kind = protobuf_leaf(name, data, elements)
        else:
            assert encoding == "jsonschema", (topic, encoding)
            kind = json_leaf(name, data, elements)
        if path in plotted:
            assert kind == "number", f"{path}: a plot needs a number, this is {kind}"
            first = next(contents.messages([topic]))
            value = value_at(decode(first), elements)
            assert isinstance(value, int | float), f"{path} is {value!r} in the first message"


def test_pair_labels_name_the_pairs_the_log_holds(
        layout: dict[str, Any], contents: LogContents) -> None:
    """A label ``pair k: UAV i-j`` of ``/formation/distances`` is pair k of the 3-UAV log."""
    first = decode(next(contents.messages(["/formation/distances"])))
    labelled = 0
    for panel_id, config in layout["configById"].items():
        for entry in config.get("paths", []) if panel_type(panel_id) == "Plot" else []:
            topic, elements = split_path(entry["value"])
            label = re.fullmatch(r"pair (\d+): UAV (\d+)-(\d+)", entry.get("label", ""))
            if topic != "/formation/distances" or elements[-1][1] is None:
                continue
            assert label is not None, f"{entry['value']}: label it 'pair k: UAV i-j'"
            k, i, j = map(int, label.groups())
            assert k == elements[-1][1] and (first["i"][k], first["j"][k]) == (i, j), entry
            labelled += 1
    assert labelled


def test_every_frame_the_layout_names_is_a_frame_of_tf(
        layout: dict[str, Any], contents: LogContents) -> None:
    _, _, frames = all_references(layout)
    known: set[str] = set()
    for message in contents.messages(["/tf"]):
        for transform in decode(message).transforms:
            known.update((transform.parent_frame_id, transform.child_frame_id))
    assert frames and frames <= known, f"{frames - known} are not frames of /tf ({known})"


def test_the_json_channels_the_layout_plots_follow_foxglove_json_schema_rules(
        layout: dict[str, Any], schemas: dict[str, tuple[str, str, bytes]]) -> None:
    _, paths, _ = all_references(layout)
    problems = []
    for topic in sorted({split_path(p)[0] for p in paths}):
        _, encoding, data = schemas[topic]
        if encoding == "jsonschema":
            problems += foxglove_json_schema_problems(json.loads(data), topic)
    assert not problems, "\n".join(problems)


def test_the_doc_names_every_channel_the_layout_uses(layout: dict[str, Any]) -> None:
    text = DOC.read_text()
    topics, paths, _ = all_references(layout)
    for topic in topics | {split_path(p)[0] for p in paths}:
        generic = re.sub(r"^/uav/\d+/", "/uav/<i>/", topic)
        assert f"`{topic}`" in text or f"`{generic}`" in text, f"docs/foxglove.md: {topic}"
    assert LAYOUT.name in text
