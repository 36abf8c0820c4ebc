"""``hil export RUN.mcap --ros2 OUT``: a recorded run as a rosbag2 (MCAP storage) of the mapped
topics, for ROS 2's own tools (ros2 bag, rqt, PlotJuggler).

The messages are the ros2 bridge's (nodes/ros2/mapping.py: the run's own mapping when its stack
has a ``ros2`` node, else the defaults), plus ``thrusters/cmd`` as the WrenchStamped a ROS 2
controller would have sent. They are serialized to CDR by ``rosbags`` (its Jazzy type store)
and written by its rosbag2 writer; each message's bag time and header stamp are its recorded
stamp. Reaches ``hil`` through the ``auv_hil.commands`` entry point (runtime/ never imports
nodes/).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nodes.ros2 import mapping

WRENCH = "geometry_msgs/msg/WrenchStamped"


def add_parsers(subparsers: Any) -> None:
    """Register ``hil export`` on ``hil``'s subparsers."""
    p = subparsers.add_parser("export", help="write a recorded run in another format (--ros2)")
    p.add_argument("run", help="the run's MCAP file")
    p.add_argument("--ros2", metavar="OUT", required=True, help="rosbag2 folder to write (MCAP)")
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    """Write the bag; 1 with one sentence when the run or the output cannot be used."""
    try:
        counts = export(Path(args.run), Path(args.ros2))
    except (OSError, ValueError, ImportError) as error:
        print(f"hil: export: {error}", file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f"wrote {total} messages on {len(counts)} topics to {args.ros2}")
    for topic, n in sorted(counts.items()):
        print(f"  {topic:32s} {n}")
    return 0


def run_routes(config: Mapping[str, Any]) -> tuple[str, dict[str, mapping.Route], mapping.Route]:
    """The vehicle, the out routes and the wrench route of a recorded stack config: those of
    its ros2 node, else the defaults."""
    from runtime.schema import apply_defaults

    vehicle = config.get("vehicle", {}).get("id", "sirene")
    section: Mapping[str, Any] = {}
    for name, node in (config.get("nodes") or {}).items():
        if isinstance(node, Mapping) and node.get("type", name) == "ros2":
            section = node
    schema = {"type": "object", "properties": mapping.MAPPING_SCHEMA}
    params = apply_defaults(schema, {k: section[k] for k in mapping.MAPPING_SCHEMA if k in section})
    routes = mapping.routes(params, vehicle, "nodes.ros2")
    wrench = mapping.resolve_name(mapping.DEFAULT_IN["thrusters/cmd"], vehicle, "in")
    cmd = routes["in"].get("thrusters/cmd") or mapping.Route(
        "thrusters/cmd", wrench, "", "", 10, True
    )
    cmd = mapping.Route("thrusters/cmd", cmd.ros_topic, f"{vehicle}/base_link", "", 10, True)
    return vehicle, routes["out"], cmd


def to_wrench(message: Mapping[str, Any], route: mapping.Route, m: Any) -> Any:
    """thrusters/cmd -> WrenchStamped (force.x = tau_u, torque.z = tau_r), as sent from ROS 2."""
    msg = m.WrenchStamped()
    msg.header.stamp = mapping.ros_time(mapping.stamp_ns(message), m)
    msg.header.frame_id = route.frame
    msg.wrench.force.x = float(message["tau_u"])
    msg.wrench.torque.z = float(message["tau_r"])
    return msg


def to_rosbags(msg: Any, typestore: Any) -> Any:
    """An rclpy message as the same message of the rosbags type store (field by field)."""
    cls = type(msg)
    import numpy as np  # here, not at the top: ``hil`` imports this module for its parser

    name = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
    fields: dict[str, Any] = {}
    for field in cls.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, "get_fields_and_field_types"):
            value = to_rosbags(value, typestore)
        elif isinstance(value, list) and value and hasattr(value[0], "get_fields_and_field_types"):
            value = [to_rosbags(v, typestore) for v in value]
        elif isinstance(value, bytes) and len(value) == 1:
            value = value[0]  # a ROS 2 byte
        elif isinstance(value, np.ndarray):
            value = np.array(value)
        elif hasattr(value, "tolist") and not isinstance(value, str):
            value = np.array(value.tolist(), dtype=np.float64)
        fields[field] = value
    return typestore.types[name](**fields)


def _config(path: Path) -> dict:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == "config":
                return json.loads(record.metadata.get("yaml", "{}"))
    return {}


def export(run: Path, out: Path) -> dict[str, int]:
    """Write ``out`` (a rosbag2 folder, MCAP storage) from ``run``; messages per ROS 2 topic."""
    from runtime.mcap_log import read_messages

    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError as error:
        raise ImportError(f"{error}: pip install 'auv-hil[ros2]'") from None
    if out.exists():
        raise ValueError(f"{out} exists: give a new folder for the bag")
    if not run.is_file():
        raise ValueError(f"{run}: no such run file")
    m = mapping.messages()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    _, routes, wrench = run_routes(_config(run))
    converters = {t: (r, mapping.OUT_TYPES[t], mapping.to_ros) for t, r in routes.items()}
    converters["thrusters/cmd"] = (wrench, WRENCH, lambda _t, msg, r, m: to_wrench(msg, r, m))
    counts: dict[str, int] = {}
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections: dict[str, Any] = {}
        for record in read_messages(run, set(converters)):
            try:
                message = json.loads(record.data)
            except ValueError:
                continue  # a payload the recorder kept but no reader took: not a message
            if not isinstance(message, dict) or "stamp" not in message:
                continue
            route, type_name, convert = converters[record.topic]
            try:
                ros = convert(record.topic, message, route, m)
            except (KeyError, TypeError, ValueError):
                continue  # one that broke its schema (recorded as sent): not exported
            if record.topic not in connections:
                connections[record.topic] = writer.add_connection(
                    route.ros_topic, type_name, typestore=typestore
                )
            data = typestore.serialize_cdr(to_rosbags(ros, typestore), type_name)
            writer.write(connections[record.topic], mapping.stamp_ns(message), bytes(data))
            counts[route.ros_topic] = counts.get(route.ros_topic, 0) + 1
    return counts
