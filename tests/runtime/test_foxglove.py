"""Foxglove: our foxglove.* JSON Schemas match foxglove-sdk's own definitions, and the live
WebSocket server of ``hil up --foxglove`` advertises and delivers every topic.

The schema test walks the SDK's protobuf descriptors through ``google.protobuf``'s descriptor
pool (not through runtime/foxglove_schemas.py's reading of the raw descriptor set), and holds
the committed ``schemas/foxglove.*.json`` against them: names, nesting and kinds. Foxglove's
published JSON schemas (``@foxglove/schemas``, vendored in foxglove_official/) are the second
reference: the committed files require what they require, and every ``foxglove.*`` payload of a
recorded run validates against the official schema of its type and carries exactly its fields.
The live test is a real ``websockets`` client that speaks the Foxglove WebSocket protocol.
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from pathlib import Path

import foxglove.messages
import jsonschema
import pytest
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from hil_testkit import LiveHil, listen, pick_port, read_mcap, run_hil

from runtime import config as config_mod
from runtime.cli import find_config
from runtime.codec import builtin_schema_dir

OFFICIAL = Path(__file__).with_name("foxglove_official")

TYPES = sorted(p.stem.split(".", 1)[1] for p in builtin_schema_dir().glob("foxglove.*.json"))
V1 = "foxglove.websocket.v1"
SDK_V1 = "foxglove.sdk.v1"
"""The protocol's name, and the name newer Foxglove clients offer first for the same protocol."""

_NUMBER = {FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT}
_STRING = {FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES}
_TIME = {"google.protobuf.Timestamp", "google.protobuf.Duration"}


def sdk_descriptor(type_name: str) -> Descriptor:
    """The message descriptor of ``foxglove.<type_name>`` as foxglove-sdk ships it."""
    schema = getattr(foxglove.messages, type_name).get_schema()
    assert schema.encoding == "protobuf"
    files = list(descriptor_pb2.FileDescriptorSet.FromString(schema.data).file)
    pool = descriptor_pool.DescriptorPool()
    while files:  # add each file once its dependencies are in the pool
        for f in list(files):
            if all(_has(pool, d) for d in f.dependency):
                pool.Add(f)
                files.remove(f)
    return pool.FindMessageTypeByName(schema.name)


def _has(pool: descriptor_pool.DescriptorPool, name: str) -> bool:
    try:
        pool.FindFileByName(name)
        return True
    except KeyError:
        return False


def _repeated(field: FieldDescriptor) -> bool:
    flag = getattr(field, "is_repeated", None)
    if flag is not None:
        return bool(flag)
    return field.label == FieldDescriptor.LABEL_REPEATED


def assert_matches(desc: Descriptor, schema: dict, path: str) -> None:
    """``schema`` is the JSON form of ``desc``: same field names, nesting and kinds."""
    assert schema.get("type") == "object", path
    props = schema.get("properties", {})
    assert sorted(props) == sorted(f.name for f in desc.fields), path
    for field in desc.fields:
        where = f"{path}.{field.name}"
        node = props[field.name]
        if _repeated(field):
            assert node.get("type") == "array", where
            node = node["items"]
        if field.type == FieldDescriptor.TYPE_MESSAGE and field.message_type.full_name in _TIME:
            assert node["type"] == "object", where
            assert sorted(node["properties"]) == ["nsec", "sec"], where
            assert {v["type"] for v in node["properties"].values()} == {"integer"}, where
        elif field.type == FieldDescriptor.TYPE_MESSAGE:
            assert_matches(field.message_type, node, where)
        elif field.type == FieldDescriptor.TYPE_ENUM:
            assert node["type"] == "integer", where
            assert sorted(node["enum"]) == sorted(v.number for v in field.enum_type.values), where
        elif field.type in _NUMBER:
            assert node["type"] == "number", where
        elif field.type in _STRING:
            assert node["type"] == "string", where
        elif field.type == FieldDescriptor.TYPE_BOOL:
            assert node["type"] == "boolean", where
        else:
            assert node["type"] == "integer", where


def test_every_visualizer_type_has_a_schema() -> None:
    assert set(TYPES) >= {"FrameTransform", "PoseInFrame", "SceneUpdate", "Log"}


@pytest.mark.parametrize("type_name", TYPES)
def test_foxglove_schemas_match_the_sdk_descriptors(type_name: str) -> None:
    schema = json.loads((builtin_schema_dir() / f"foxglove.{type_name}.json").read_text())
    assert schema["title"] == f"foxglove.{type_name}"
    desc = sdk_descriptor(type_name)
    assert desc.full_name == f"foxglove.{type_name}"
    assert_matches(desc, schema, type_name)


def test_the_comparison_catches_a_wrong_field() -> None:
    schema = json.loads((builtin_schema_dir() / "foxglove.PoseInFrame.json").read_text())
    schema["properties"]["pose"]["properties"]["position"]["properties"]["x"]["type"] = "string"
    with pytest.raises(AssertionError, match=r"pose\.position\.x"):
        assert_matches(sdk_descriptor("PoseInFrame"), schema, "PoseInFrame")


def official(type_name: str) -> dict:
    """Foxglove's published JSON schema of ``foxglove.<type_name>``."""
    return json.loads((OFFICIAL / f"foxglove.{type_name}.json").read_text())


def assert_same_shape(ours: dict, theirs: dict, path: str) -> None:
    """Both schemas name the same properties and require the same ones, at every level."""
    if theirs.get("type") == "array":
        assert ours.get("type") == "array", path
        assert_same_shape(ours["items"], theirs["items"], f"{path}[]")
    if theirs.get("type") != "object":
        return
    assert sorted(ours.get("properties", {})) == sorted(theirs["properties"]), path
    assert sorted(ours.get("required", [])) == sorted(theirs.get("required", [])), path
    for name, sub in theirs["properties"].items():
        assert_same_shape(ours["properties"][name], sub, f"{path}.{name}")


def assert_complete(payload: object, schema: dict, path: str) -> None:
    """``payload`` holds every field of ``schema`` and no other, at every level."""
    if schema.get("type") == "array":
        assert isinstance(payload, list), path
        for i, item in enumerate(payload):
            assert_complete(item, schema["items"], f"{path}[{i}]")
    elif schema.get("type") == "object":
        assert isinstance(payload, dict), path
        fields = schema.get("properties", {})
        assert sorted(payload) == sorted(fields), (
            f"{path}: missing {sorted(set(fields) - set(payload))}, "
            f"extra {sorted(set(payload) - set(fields))}"
        )
        for name, sub in fields.items():
            assert_complete(payload[name], sub, f"{path}.{name}")


@pytest.mark.parametrize("type_name", TYPES)
def test_foxglove_schemas_require_what_the_official_ones_require(type_name: str) -> None:
    ours = json.loads((builtin_schema_dir() / f"foxglove.{type_name}.json").read_text())
    assert_same_shape(ours, official(type_name), type_name)


@pytest.fixture(scope="module")
def recorded_foxglove(tmp_path_factory) -> dict[str, list[tuple[str, dict]]]:
    """Every foxglove.* payload of a short recorded way-point run, by type: (topic, payload)."""
    folder = tmp_path_factory.mktemp("foxglove")
    out = folder / "run.mcap"
    args = ("sim", "waypoints_current", "--duration", "6", "--record", str(out), "--quiet")
    done = run_hil(*args, cwd=folder)
    assert done.returncode == 0, done.stdout + done.stderr
    rec = read_mcap(out)
    by_type: dict[str, list[tuple[str, dict]]] = {}
    for topic, schema in rec.schemas.items():
        if schema.name.startswith("foxglove."):
            by_type.setdefault(schema.name.split(".", 1)[1], []).extend(
                (topic, payload) for payload in rec.decoded(topic)
            )
    return by_type


def test_every_recorded_foxglove_payload_is_official_field_for_field(recorded_foxglove) -> None:
    assert sorted(recorded_foxglove) == TYPES  # every type the project publishes was recorded
    for type_name, messages in recorded_foxglove.items():
        schema = official(type_name)
        validator = jsonschema.Draft7Validator(schema)
        for topic, payload in messages:
            errors = [e.message for e in validator.iter_errors(payload)]
            assert not errors, (topic, errors[:3])
            assert_complete(payload, schema, topic)
    scenes = [p for _, p in recorded_foxglove["SceneUpdate"]]
    kinds = {k for p in scenes for e in p["entities"] for k in ("cylinders", "lines", "arrows")
             if e[k]}  # fmt: skip
    assert kinds == {"cylinders", "lines", "arrows"}  # every primitive the visualizer draws


def test_a_missing_or_an_extra_field_fails_the_field_for_field_test(recorded_foxglove) -> None:
    schema = official("SceneUpdate")
    _, scene = recorded_foxglove["SceneUpdate"][0]
    cylinder = next(e for e in scene["entities"] if e["cylinders"])["cylinders"][0]
    missing = cylinder.pop("bottom_scale")
    with pytest.raises(AssertionError, match=r"missing \['bottom_scale'\]"):
        assert_complete(scene, schema, "viz/scene")
    with pytest.raises(jsonschema.ValidationError, match="bottom_scale"):
        jsonschema.validate(scene, schema)
    cylinder["bottom_scale"] = missing
    cylinder["radius"] = 1.0
    with pytest.raises(AssertionError, match=r"extra \['radius'\]"):
        assert_complete(scene, schema, "viz/scene")


async def watch(
    port: int, seconds: float, subprotocols: tuple[str, ...] = (V1,)
) -> tuple[str, dict[int, dict], dict[int, list]]:
    """Connect, subscribe to every advertised channel, and collect messages for ``seconds``."""
    deadline = time.monotonic() + 60
    while True:
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=list(subprotocols), max_size=None
            )
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    channels: dict[int, dict] = {}
    messages: dict[int, list] = {}
    async with ws:
        subprotocol = ws.subprotocol
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        channels[ch["id"]] = ch
                        subs.append({"id": ch["id"], "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame[0] == 0x01:  # message data: opcode, subscription id, log time, payload
                sub_id, stamp = struct.unpack_from("<IQ", frame, 1)
                messages.setdefault(sub_id, []).append((stamp, bytes(frame[13:])))
    return subprotocol, channels, messages


@pytest.mark.slow
def test_live_server_advertises_and_delivers_every_topic(tmp_path) -> None:
    port = pick_port()
    up = LiveHil(
        "up",
        "waypoints_current",
        "--duration",
        "20",
        "--no-record",
        "--clock",
        "warp=4",
        "--status-period",
        "100",
        "--foxglove",
        str(port),
        *listen(pick_port()),
        cwd=tmp_path,
    )
    try:
        subprotocol, channels, messages = asyncio.run(watch(port, 12.0))
        assert up.wait(120) == 0, up.text()
    finally:
        up.kill()
    assert subprotocol == V1
    topics = {ch["topic"]: ch for ch in channels.values()}
    for topic in ("nav/state", "thrusters/cmd", "control/debug", "viz/scene", "viz/pose"):
        assert topic in topics, sorted(topics)
    assert topics["viz/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert topics["nav/state"]["schemaName"] == "auv.NavState"
    stack = config_mod.load(find_config("waypoints_current"))
    on_event = {topic for topic, port in stack.topics().items() if port.rate is None}
    silent = sorted(
        ch["topic"]
        for cid, ch in channels.items()
        if cid not in messages and ch["topic"] not in on_event
    )
    assert not silent, f"no message on {silent} (event-only topics: {sorted(on_event)})"
    for cid, ch in channels.items():
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        if cid not in messages:
            continue  # an event-only topic that had no event in this run
        schema = json.loads(ch["schema"])
        stamp, payload = messages[cid][0]
        message = json.loads(payload)
        jsonschema.validate(message, schema)
        assert stamp > 1_000_000_000 * 1_000_000_000  # the message's stamp, in wall-like time


def test_layout_names_only_topics_and_fields_that_exist() -> None:
    from runtime import config
    from runtime.codec import Registry
    from runtime.recorder import topic_types

    root = builtin_schema_dir().parent
    layout = json.loads((root / "configs" / "foxglove" / "auv-hil.json").read_text())
    types = topic_types(config.load(root / "configs" / "waypoints_current.yaml"))
    registry = Registry()
    used: list[str] = []
    for panel in layout["configById"].values():
        used += [p["value"] for p in panel.get("paths", [])]
        used += [panel[k] for k in ("topicPath", "topicToRender") if k in panel]
        used += [f"{t}." for t in panel.get("topics", {})]
    assert len(used) >= 12
    for path in used:
        topic, _, name = path.partition(".")
        assert topic in types, path
        if name:
            assert name in registry.get(types[topic]).schema["properties"], path


def test_bridge_speaks_both_protocol_names_and_refuses_others() -> None:
    """No stack needed: the server itself, a real client, a message through a subscription."""
    from runtime.foxglove_bridge import FoxgloveBridge

    schema = (builtin_schema_dir() / "demo.Signal.json").read_bytes()
    bridge = FoxgloveBridge({"signal/raw": ("demo.Signal", schema)}, port=pick_port())
    payload = b'{"stamp":{"sec":1,"nsec":5},"seq":0,"value":0.5}'

    async def one(subprotocol: str) -> tuple[str, dict, bytes]:
        async with websockets.connect(
            f"ws://127.0.0.1:{bridge.port}", subprotocols=[subprotocol]
        ) as ws:
            info = json.loads(await ws.recv())
            advertise = json.loads(await ws.recv())
            (channel,) = advertise["channels"]
            await ws.send(
                json.dumps(
                    {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]}
                )
            )
            await asyncio.sleep(0.2)
            bridge.publish("signal/raw", payload, 1_000_000_005)
            frame = await asyncio.wait_for(ws.recv(), 5.0)
            assert info["op"] == "serverInfo" and channel["schemaName"] == "demo.Signal"
            return ws.subprotocol, channel, frame

    try:
        for name in (V1, SDK_V1):
            subprotocol, channel, frame = asyncio.run(one(name))
            assert subprotocol == name
            assert frame[0] == 0x01 and struct.unpack_from("<IQ", frame, 1) == (7, 1_000_000_005)
            assert frame[13:] == payload
            jsonschema.validate(json.loads(frame[13:]), json.loads(channel["schema"]))
        with pytest.raises(websockets.InvalidStatus):
            asyncio.run(one("some.other.protocol"))
    finally:
        bridge.close()
