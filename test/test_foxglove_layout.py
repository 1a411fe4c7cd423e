"""``config/seca_foxglove_layout.json``: every message path of every panel names a
topic of the contract (the Topics table of INTERFACES.md, below) and a numeric
field that exists in that topic's message definition, read from the ``.msg`` files
installed with the ROS 2 message packages (``seca_ros.io.msgdefs``); a typo in a
topic, a field or an array index fails here, not silently in Foxglove."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from seca_ros import topics
from seca_ros.io.msgdefs import PRIMITIVE_TYPES, message_text, split_type

REPO = Path(__file__).resolve().parent.parent
LAYOUT = REPO / "config" / "seca_foxglove_layout.json"

#: The Topics table of INTERFACES.md (default namespace /seca).
CONTRACT = {
    "/seca/motor/state": "sensor_msgs/msg/JointState",
    "/seca/truth/load_torque": "geometry_msgs/msg/WrenchStamped",
    "/seca/truth/clutch": "geometry_msgs/msg/WrenchStamped",
    "/seca/rise/load_torque": "geometry_msgs/msg/WrenchStamped",
    "/seca/pi/load_torque": "geometry_msgs/msg/WrenchStamped",
    "/seca/rise/clutch": "geometry_msgs/msg/WrenchStamped",
    "/seca/pi/clutch": "geometry_msgs/msg/WrenchStamped",
    "/seca/fused/load_torque": "geometry_msgs/msg/WrenchStamped",
    "/seca/fused/clutch": "geometry_msgs/msg/WrenchStamped",
    "/seca/fused/kiss_point": "geometry_msgs/msg/PointStamped",
    "/seca/truth/kiss_point": "geometry_msgs/msg/PointStamped",
    "/seca/fused/clutch_sigma": "geometry_msgs/msg/WrenchStamped",
    "/seca/reference/clutch": "geometry_msgs/msg/WrenchStamped",
    "/seca/motor/voltage_cmd": "std_msgs/msg/Float64",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}
NUMERIC = PRIMITIVE_TYPES - {"string", "char"}
_FIELD = re.compile(r"^\s*([A-Za-z0-9_/]+)(\[[0-9]*\]|\[<=[0-9]+\])?(<=[0-9]+)?\s+"
                    r"([a-z][a-z0-9_]*)\s*(?:$|[^=\s])")
_SEGMENT = re.compile(r"^([a-z][a-z0-9_]*)(?:\[(\d+)\])?$")


def fields(msgtype: str) -> dict[str, tuple[str, bool]]:
    """name -> (field type as a full ``pkg/msg/Type`` or primitive, is_array)."""
    pkg, _, _ = split_type(msgtype)
    out = {}
    for line in message_text(msgtype).splitlines():
        line = line.split("#", 1)[0]
        words = line.split()
        if len(words) < 2 or "=" in words[1] or (len(words) > 2 and words[2].startswith("=")):
            continue  # blank, or a constant (``int8 OK=0``, ``byte OK = 0``)
        m = _FIELD.match(line + " ")
        if not m:
            continue
        ftype, array, _bound, name = m.groups()
        if ftype not in PRIMITIVE_TYPES:
            if "/" not in ftype:
                ftype = f"{pkg}/{ftype}" if ftype != "Header" else "std_msgs/Header"
            ftype = ftype if "/msg/" in ftype else ftype.replace("/", "/msg/", 1)
        out[name] = (ftype, array is not None)
    return out


def check_path(value: str) -> str:
    """The field type a Foxglove message path ends at; AssertionError if it does not exist."""
    topic, _, rest = value.partition(".")
    assert topic in CONTRACT, f"{value}: topic {topic!r} is not in the contract"
    msgtype = CONTRACT[topic]
    assert rest, f"{value}: no field"
    for segment in rest.split("."):
        m = _SEGMENT.match(segment)
        assert m, f"{value}: bad path segment {segment!r}"
        assert msgtype not in PRIMITIVE_TYPES, f"{value}: {segment!r} below a {msgtype}"
        name, index = m.group(1), m.group(2)
        known = fields(msgtype)
        assert name in known, f"{value}: {msgtype} has no field {name!r} ({sorted(known)})"
        msgtype, is_array = known[name]
        assert is_array == (index is not None), f"{value}: {name} needs " + (
            "an index" if is_array else "no index")
    return msgtype


def layout_paths() -> list[tuple[str, str]]:
    doc = json.loads(LAYOUT.read_text())
    out = []
    for panel_id, config in doc["configById"].items():
        for path in config.get("paths", []):
            out.append((panel_id, path["value"]))
    return out


def panels_in_tree(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return panels_in_tree(node["first"]) + panels_in_tree(node["second"])


def test_fields_reader_sees_the_real_definitions():
    f = fields("geometry_msgs/msg/WrenchStamped")
    assert f == {"header": ("std_msgs/msg/Header", False),
                 "wrench": ("geometry_msgs/msg/Wrench", False)}
    js = fields("sensor_msgs/msg/JointState")
    assert js["position"] == ("float64", True) and js["name"] == ("string", True)
    assert check_path("/seca/motor/state.header.stamp.sec") == "int32"
    for bad in ("/seca/truth/clutch.wrench.torque.w", "/seca/motor/state.position",
                "/seca/motor/states.position[0]", "/seca/truth/clutch.wrench[0].torque.z",
                "/seca/fused/kiss_point.point.x.y"):
        with pytest.raises(AssertionError):
            check_path(bad)


def test_every_layout_path_names_a_contract_topic_and_a_numeric_field():
    paths = layout_paths()
    assert len(paths) >= 12
    for panel, value in paths:
        assert check_path(value) in NUMERIC, f"{panel}: {value} is not a number"


def test_layout_covers_the_estimates_motor_state_kiss_point_and_trust():
    values = {v for _, v in layout_paths()}
    for source in ("truth", "rise", "pi", "fused"):
        for topic in ("load_torque", "clutch"):
            assert f"/seca/{source}/{topic}.wrench.torque.z" in values
    for field in ("position", "velocity", "effort"):
        assert f"/seca/motor/state.{field}[0]" in values
    assert {"/seca/truth/kiss_point.point.x", "/seca/fused/kiss_point.point.x"} <= values
    # the trust of the fused torque (SECA_MODEL.md §9) and a torque sensor's reading
    assert {"/seca/fused/clutch_sigma.wrench.torque.z",
            "/seca/reference/clutch.wrench.torque.z"} <= values


def test_layout_tree_shows_every_panel_once():
    doc = json.loads(LAYOUT.read_text())
    shown = panels_in_tree(doc["layout"])
    assert sorted(shown) == sorted(doc["configById"]) and len(set(shown)) == len(shown)
    for panel_id, config in doc["configById"].items():
        assert panel_id.split("!", 1)[0] == "Plot"
        for path in config["paths"]:
            assert path["timestampMethod"] in ("receiveTime", "headerStamp")
            assert path["enabled"] is True


def test_live_view_offers_every_layout_topic_with_the_contract_type():
    """Live as on a bag: the live view's default channels hold every topic the layout
    plots, typed as the contract types them (its schemas are the bag's: the same
    ``msgdefs.full_definition``, checked in test/nodes/test_live_view.py); a panel that
    plots the receive time gets the live view's log time, which is the receive time."""
    from seca_ros import topics as T
    from seca_ros.nodes.live_view import DEFAULT_TOPICS

    offered = {t if t.startswith("/") else f"/seca/{t}" for t in DEFAULT_TOPICS}
    used = {value.partition(".")[0] for _, value in layout_paths()}
    assert used <= offered, used - offered
    assert "/clock" not in offered
    assert offered == set(T.CONTRACT_TYPES) - {"/clock"}
    for topic, msgtype in CONTRACT.items():
        assert T.CONTRACT_TYPES[topic] == msgtype, topic


def test_the_package_topic_table_is_the_contract():
    """seca_ros.topics.CONTRACT_TYPES (recorder, live view) against the table of
    INTERFACES.md as transcribed here, independently of the package."""
    assert topics.CONTRACT_TYPES == CONTRACT
