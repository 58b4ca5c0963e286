# SPDX-License-Identifier: Apache-2.0
"""Bag writer/reader: rosbag2 Jazzy MCAP layout, round trips through three readers, truncation, errors."""

from __future__ import annotations

import importlib
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosidl_parser.definition import AbstractNestedType, NamespacedType

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Quaternion, QuaternionStamped, Transform, Twist, Vector3, Vector3Stamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from vtolft_ros.bag import msgdefs
from vtolft_ros.bag.reader import BagReader, McapScan, open_bag
from vtolft_ros.bag.writer import BagWriter, parse_qos_profiles_yaml, qos_profiles_yaml, write_metadata_from_mcap
from vtolft_ros.errors import BagError

from bagkit import MessageBagWriter

SHARE = Path(sys.prefix) / "share"
N = 40  # messages per topic in the main fixture
T0 = 1_700_000_000_000_000_000

# --------------------------------------------------------------------------------------- messages


def _stamp(i: int) -> Time:
    return Time(sec=1000 + i, nanosec=(i * 7919) % 1_000_000_000)


def make_odometry(i: int) -> Odometry:
    m = Odometry()
    m.header.stamp = _stamp(i)
    m.header.frame_id = "world"
    m.child_frame_id = "base_link"
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = 0.5 * i, -1.25 * i, 3.0 + i
    m.pose.pose.orientation = Quaternion(x=0.1, y=-0.2, z=0.3, w=0.9273618495495703)
    m.pose.covariance = [float(i + k) for k in range(36)]
    m.twist.twist.linear = Vector3(x=1.0 * i, y=2.0, z=-3.0)
    m.twist.twist.angular = Vector3(x=0.01 * i, y=0.02, z=0.03)
    m.twist.covariance = [float(-k) for k in range(36)]
    return m


def make_vector3_stamped(i: int) -> Vector3Stamped:
    return Vector3Stamped(header=_make_header(i, "base_link"), vector=Vector3(x=i * 1e-3, y=-i * 2e-3, z=9.81 + i))


def _make_header(i: int, frame: str):
    from std_msgs.msg import Header
    return Header(stamp=_stamp(i), frame_id=frame)


def make_joint_state(i: int) -> JointState:
    k = 1 + i % 4  # variable-length arrays
    return JointState(header=_make_header(i, ""), name=[f"rotor_{j + 1}" for j in range(k)],
                      position=[0.25 * j for j in range(k)], velocity=[],
                      effort=[float(i) + 0.5 * j for j in range(k)])


def make_multi_array(i: int) -> Float64MultiArray:
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label="rotor", size=4, stride=4)]
    m.layout.data_offset = i % 3
    m.data = [0.0, 0.1 * (i % 10), 0.0, 0.999]
    return m


def make_diagnostics(i: int) -> DiagnosticArray:
    st = DiagnosticStatus(level=bytes([i % 4]), name=f"vtol/plant_{i}", message="ok" if i % 2 else "stale data",
                          hardware_id="sim", values=[KeyValue(key="steps", value=str(i)),
                                                      KeyValue(key="unicode", value="Δt µs")])
    return DiagnosticArray(header=_make_header(i, ""), status=[st, DiagnosticStatus(name="empty")])


def make_clock(i: int) -> Clock:
    return Clock(clock=_stamp(i))


def make_quaternion_stamped(i: int) -> QuaternionStamped:
    return QuaternionStamped(header=_make_header(i, "world"), quaternion=Quaternion(x=0.0, y=0.0, z=np.sin(i / 10),
                                                                                   w=np.cos(i / 10)))


def make_trajectory(i: int) -> MultiDOFJointTrajectory:
    p = MultiDOFJointTrajectoryPoint()
    p.transforms = [Transform(translation=Vector3(x=float(i), y=2.0, z=-1.0), rotation=Quaternion(w=1.0))]
    p.velocities = [Twist(linear=Vector3(x=0.1 * i))]
    p.accelerations = [Twist(angular=Vector3(z=-0.2 * i))]
    p.time_from_start = Duration(sec=i, nanosec=5)
    return MultiDOFJointTrajectory(header=_make_header(i, "world"), joint_names=["base_link"], points=[p])


TOPICS = {
    "/vtol/odometry": ("nav_msgs/msg/Odometry", make_odometry),
    "/vtol/thrust_setpoint": ("geometry_msgs/msg/Vector3Stamped", make_vector3_stamped),
    "/vtol/rotor_thrust": ("sensor_msgs/msg/JointState", make_joint_state),
    "/vtol/fault": ("std_msgs/msg/Float64MultiArray", make_multi_array),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", make_diagnostics),
    "/clock": ("rosgraph_msgs/msg/Clock", make_clock),
    "/vtol/attitude_setpoint": ("geometry_msgs/msg/QuaternionStamped", make_quaternion_stamped),
    "/vtol/reference": ("trajectory_msgs/msg/MultiDOFJointTrajectory", make_trajectory),
}


def _rclpy_class(type_name: str):
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def _leaf(v):
    if isinstance(v, (bytes, bytearray)):
        return int.from_bytes(v, "little") if len(v) == 1 else list(v)
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float):
        return float(v)
    return v


def norm(obj, cls):
    """Field values of a message from any reader (rclpy, mcap_ros2, rosbags) as plain Python data."""
    out = {}
    for (name, _), slot in zip(cls.get_fields_and_field_types().items(), cls.SLOT_TYPES):
        out[name] = _norm_value(getattr(obj, name), slot)
    return out


def _norm_value(v, slot):
    if isinstance(slot, NamespacedType):
        return norm(v, _rclpy_class("/".join(slot.namespaces + [slot.name])))
    if isinstance(slot, AbstractNestedType):
        return [_norm_value(x, slot.value_type) for x in v]
    return _leaf(v)


def expected_messages():
    """[(topic, log_time_ns, rclpy message)] in log-time order; topics interleaved."""
    out = []
    for i in range(N):
        for k, (topic, (_type, make)) in enumerate(TOPICS.items()):
            out.append((topic, T0 + i * 10_000_000 + k * 1000, make(i)))
    return out


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "run1"
    with MessageBagWriter(path, qos_profiles_yaml=qos_profiles_yaml(depth=7)) as w:
        for topic, t, msg in expected_messages():
            w.write_message(topic, msg, t)
    return path


def _json_hash(type_name: str) -> str:
    pkg, ns, name = type_name.split("/")
    doc = json.loads((SHARE / pkg / ns / f"{name}.json").read_text())
    return next(e["hash_string"] for e in doc["type_hashes"] if e["type_name"] == type_name)


def _expected_norm():
    return [(topic, t, norm(msg, type(msg))) for topic, t, msg in expected_messages()]


# ------------------------------------------------------------------------------------ round trips


def test_layout_is_a_bag_directory(bag):
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]


def test_own_reader_round_trip(bag):
    r = open_bag(bag)
    assert not r.truncated and r.problems == []
    assert r.topics == {t: ty for t, (ty, _) in TOPICS.items()}
    assert r.message_counts == {t: N for t in TOPICS}
    got = [(topic, t, norm(m, _rclpy_class(r.topics[topic]))) for topic, t, m in r.messages()]
    assert got == _expected_norm()
    # topic filter keeps the order and only the asked topic
    only = [t for _, t, _ in r.messages("/vtol/fault")]
    assert only == [t for topic, t, _ in expected_messages() if topic == "/vtol/fault"]


def test_mcap_library_round_trip_and_layout(bag):
    with open(bag / "run1_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        by_channel = {c.topic: summary.statistics.channel_message_counts[cid] for cid, c in summary.channels.items()}
        in_meta = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
        assert by_channel == in_meta
        assert summary.statistics.message_count == meta["message_count"] == N * len(TOPICS)
        for c in summary.channels.values():
            type_name = TOPICS[c.topic][0]
            schema = summary.schemas[c.schema_id]
            assert c.message_encoding == "cdr"
            assert schema.name == type_name and schema.encoding == "ros2msg"
            assert set(c.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert c.metadata["topic_type_hash"] == _json_hash(type_name)
            assert parse_qos_profiles_yaml(c.metadata["offered_qos_profiles"])[0]["depth"] == 7
            assert schema.data.decode() == msgdefs.message_definition(type_name)
        stamped = [s for s in summary.schemas.values() if s.name != "std_msgs/msg/Float64MultiArray"
                   and s.name != "rosgraph_msgs/msg/Clock"]
        for s in stamped:
            assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in s.data.decode(), s.name
        # the rosbag2 metadata record rosbag2's update_metadata writes
        records = list(reader.iter_metadata())
        assert [m.name for m in records] == ["rosbag2"]
        embedded = yaml.safe_load(records[0].metadata["serialized_metadata"])
        assert embedded == meta
        got = [(c.topic, m.log_time, norm(d, _rclpy_class(s.name)))
               for s, c, m, d in reader.iter_decoded_messages(log_time_order=True)]
    assert got == _expected_norm()


def test_rosbags_anyreader_round_trip(bag):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as ar:
        conns = {c.topic: c for c in ar.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {t: ty for t, (ty, _) in TOPICS.items()}
        assert {t: c.msgcount for t, c in conns.items()} == {t: N for t in TOPICS}
        for t, c in conns.items():
            assert c.digest == _json_hash(TOPICS[t][0])
            (qos,) = c.ext.offered_qos_profiles
            assert qos.depth == 7 and qos.reliability.name == "RELIABLE" and qos.durability.name == "VOLATILE"
        got = [(c.topic, t, norm(ar.deserialize(raw, c.msgtype), _rclpy_class(c.msgtype)))
               for c, t, raw in ar.messages()]
    assert got == _expected_norm()


def test_metadata_yaml_is_rosbag2_version_9(bag):
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    assert list(doc) == ["rosbag2_bagfile_information"]
    info = doc["rosbag2_bagfile_information"]
    assert list(info) == ["version", "storage_identifier", "duration", "starting_time", "message_count",
                          "topics_with_message_count", "compression_format", "compression_mode",
                          "relative_file_paths", "files", "custom_data", "ros_distro"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    times = [t for _, t, _ in expected_messages()]
    assert info["starting_time"] == {"nanoseconds_since_epoch": min(times)}
    assert info["duration"] == {"nanoseconds": max(times) - min(times)}
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["files"] == [{"path": "run1_0.mcap", "starting_time": {"nanoseconds_since_epoch": min(times)},
                              "duration": {"nanoseconds": max(times) - min(times)}, "message_count": N * len(TOPICS)}]
    for entry in info["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        assert list(tm) == ["name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash"]
        assert tm["type"] == TOPICS[tm["name"]][0] and tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"] == _json_hash(tm["type"])
        # version 9: a list of profiles with policy names (in the MCAP channel it is a YAML string)
        assert tm["offered_qos_profiles"] == [{
            "history": "keep_last", "depth": 7, "reliability": "reliable", "durability": "volatile",
            "deadline": {"sec": 9223372036, "nsec": 854775807}, "lifespan": {"sec": 9223372036, "nsec": 854775807},
            "liveliness": "automatic", "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
            "avoid_ros_namespace_conventions": False}]
        assert entry["message_count"] == N


def test_read_series(bag):
    r = open_bag(bag)
    out = r.read_series(["/vtol/odometry", "/vtol/thrust_setpoint"], {
        "/vtol/odometry": lambda m: (m.pose.pose.position.x, m.pose.pose.position.z),
        "/vtol/thrust_setpoint": lambda m: m.vector.z})
    t, v = out["/vtol/odometry"]
    assert v.shape == (N, 2) and t.shape == (N,)
    np.testing.assert_allclose(v[:, 0], 0.5 * np.arange(N))
    np.testing.assert_allclose(t, (T0 + np.arange(N) * 10_000_000) * 1e-9)
    np.testing.assert_allclose(out["/vtol/thrust_setpoint"][1][:, 0], 9.81 + np.arange(N))
    with pytest.raises(BagError, match="no topic"):
        r.read_series(["/nope"], {"/nope": lambda m: 0.0})


# ----------------------------------------------------------------------------- message definitions


def _msg(pkg_type: str) -> str:
    pkg, name = pkg_type.split("/")
    return (SHARE / pkg / "msg" / f"{name}.msg").read_text()


def test_message_definition_concatenates_like_rosbag2():
    sep = "\n" + "=" * 80 + "\n"
    expected = (_msg("geometry_msgs/Vector3Stamped")
                + sep + "MSG: geometry_msgs/Vector3\n" + _msg("geometry_msgs/Vector3")
                + sep + "MSG: std_msgs/Header\n" + _msg("std_msgs/Header")
                + sep + "MSG: builtin_interfaces/Time\n" + _msg("builtin_interfaces/Time"))
    assert msgdefs.message_definition("geometry_msgs/msg/Vector3Stamped") == expected
    assert msgdefs.message_definition("geometry_msgs/Vector3Stamped") == expected  # short form too
    assert "# Standard metadata for higher-level stamped data types." in expected  # comments kept


def test_message_definition_dedups_and_resolves_same_package_types():
    text = msgdefs.message_definition("nav_msgs/msg/Odometry")
    blocks = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(blocks) == len(set(blocks))
    # 'Pose pose' in geometry_msgs/PoseWithCovariance resolves within geometry_msgs; Vector3 once only
    assert blocks == ["MSG: geometry_msgs/PoseWithCovariance", "MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point",
                      "MSG: geometry_msgs/Quaternion", "MSG: geometry_msgs/TwistWithCovariance",
                      "MSG: geometry_msgs/Twist", "MSG: geometry_msgs/Vector3", "MSG: std_msgs/Header",
                      "MSG: builtin_interfaces/Time"]
    diag = msgdefs.message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert "byte OK=0" in diag and "\nMSG: diagnostic_msgs/KeyValue\n" in diag  # constants kept, KeyValue[] found


def test_type_hash_and_unknown_types():
    assert msgdefs.type_hash("rosgraph_msgs/msg/Clock") == _json_hash("rosgraph_msgs/msg/Clock")
    with pytest.raises(BagError, match=r"unknown message type 'nope_msgs/msg/Thing'.*looked in .*nope_msgs"):
        msgdefs.message_definition("nope_msgs/msg/Thing")
    with pytest.raises(BagError, match="not understood"):
        msgdefs.message_definition("Odometry")
    with pytest.raises(BagError, match="unknown message type"):
        msgdefs.type_hash("geometry_msgs/msg/NoSuchType")


# ----------------------------------------------------------------------------------- truncation


def _write_numbered(path: Path, n: int, *, chunk_size: int = 4000, flush_interval_s=None, times=None,
                    keep_open: bool = False):
    w = MessageBagWriter(path, chunk_size=chunk_size, flush_interval_s=flush_interval_s)
    for i in range(n):
        msg = Vector3Stamped(vector=Vector3(x=float(i)))
        w.write_message("/vtol/a" if i % 3 else "/vtol/b", msg, times[i] if times is not None else T0 + i * 1000)
    if not keep_open:
        w.close()
    return w


def test_killed_writer_part_file_recovers_completed_chunks(tmp_path):
    n = 2000
    w = _write_numbered(tmp_path / "live", n, keep_open=True)
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(w.part_path, killed)  # what a SIGKILL leaves behind
    w.close()
    r = open_bag(killed)
    assert r.truncated and any(".part" in p for p in r.problems) and any("metadata.yaml" in p for p in r.problems)
    xs = [m.vector.x for _, _, m in r.messages()]
    assert 0.8 * n < len(xs) < n  # everything but the open chunk
    assert xs == [float(i) for i in range(len(xs))]  # a prefix, in order
    assert r.message_count == len(xs)
    # recovery turns it into a normal bag that rosbags can read too
    write_metadata_from_mcap(killed)
    assert sorted(p.name for p in killed.iterdir()) == ["live_0.mcap", "metadata.yaml"]
    r2 = open_bag(killed)
    assert not r2.truncated and [m.vector.x for _, _, m in r2.messages()] == xs
    from rosbags.highlevel import AnyReader
    with AnyReader([killed]) as ar:
        assert sum(c.msgcount for c in ar.connections) == len(xs)
    meta = yaml.safe_load((killed / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == len(xs) and meta["version"] == 9


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.77, 0.99])
def test_file_cut_midway_yields_a_prefix(tmp_path, fraction):
    n = 1500
    _write_numbered(tmp_path / "full", n)
    data = (tmp_path / "full" / "full_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    r = open_bag(cut)
    assert r.truncated
    xs = [m.vector.x for _, _, m in r.messages()]
    assert 0 < len(xs) <= n and xs == [float(i) for i in range(len(xs))]
    assert len(xs) >= (fraction - 0.05) * n  # at most ~one 4 kB chunk lost beyond the cut
    assert (len(xs) == n) == (fraction == 0.99)  # the last 1% is summary: all messages survive


def test_cut_before_first_chunk_is_unrecoverable(tmp_path):
    _write_numbered(tmp_path / "full", 100, chunk_size=1_000_000)
    data = (tmp_path / "full" / "full_0.mcap").read_bytes()
    (tmp_path / "head.mcap").write_bytes(data[:200])
    with pytest.raises(BagError, match="truncated beyond recovery"):
        open_bag(tmp_path / "head.mcap")
    (tmp_path / "magic.mcap").write_bytes(data[:5])
    with pytest.raises(BagError, match="truncated beyond recovery"):
        open_bag(tmp_path / "magic.mcap")


def test_time_based_flush_bounds_what_a_kill_loses(tmp_path):
    w = _write_numbered(tmp_path / "live", 10, chunk_size=10_000_000, flush_interval_s=0.05, keep_open=True)
    assert sum(McapScan(w.part_path).channel_counts.values()) == 0  # all 10 still in the open chunk
    time.sleep(0.06)
    w.maybe_flush()  # what the recorder's spin loop calls
    assert sum(McapScan(w.part_path).channel_counts.values()) == 10
    w.close()


def test_log_time_order_across_overlapping_chunks(tmp_path):
    rng = np.random.default_rng(3)
    n = 600
    times = [int(T0 + t) for t in rng.integers(0, 10**6, size=n)]  # out of order, overlapping chunks
    w = _write_numbered(tmp_path / "shuffled", n, chunk_size=2000, times=times, keep_open=True)
    part_copy = tmp_path / "part_copy.mcap"
    shutil.copy(w.part_path, part_copy)
    w.close()
    expected = sorted((t, i) for i, t in enumerate(times))
    for path in (tmp_path / "shuffled", part_copy):  # summary-indexed and scanned
        got = [(t, int(m.vector.x)) for _, t, m in open_bag(path).messages()]
        assert [t for t, _ in got] == sorted(t for t, _ in got)
        if path != part_copy:
            assert got == expected  # ties broken by file order = write order
        else:
            assert set(got) <= set(expected)


# -------------------------------------------------------------------------------------- errors


def test_reader_errors_name_the_path_and_problem(tmp_path):
    with pytest.raises(BagError, match=r"does not exist"):
        open_bag(tmp_path / "nope")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(BagError, match=r"emptydir is not a bag: it contains no \.mcap file"):
        open_bag(tmp_path / "emptydir")
    (tmp_path / "x.mcap").write_text("this is a text file, not a bag\n")
    with pytest.raises(BagError, match=r"x\.mcap is not an MCAP file"):
        open_bag(tmp_path / "x.mcap")
    (tmp_path / "textbag").mkdir()
    (tmp_path / "textbag" / "x.mcap").write_text("hello\n")
    with pytest.raises(BagError, match="not an MCAP file"):
        open_bag(tmp_path / "textbag")
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagError, match=r"zero\.mcap is empty"):
        open_bag(tmp_path / "zero.mcap")
    (tmp_path / "badmeta").mkdir()
    (tmp_path / "badmeta" / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  relative_file_paths: [a_0.mcap]\n")
    with pytest.raises(BagError, match="lists 'a_0.mcap' but that file is missing"):
        open_bag(tmp_path / "badmeta")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "metadata.yaml").write_text(": : :\n- [")
    with pytest.raises(BagError, match="not a valid rosbag2 metadata file"):
        open_bag(tmp_path / "garbage")


def test_reader_decode_error_is_a_bag_error(tmp_path):
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/vtol/odometry", "nav_msgs/msg/Odometry")
        w.write("/vtol/odometry", b"\x00\x01\x00\x00garbage", T0)
    r = open_bag(tmp_path / "b")
    assert [d for _, _, d in r.messages(raw=True)] == [b"\x00\x01\x00\x00garbage"]
    with pytest.raises(BagError, match="does not decode with its schema"):
        list(r.messages())


def test_writer_errors_and_idempotent_close(tmp_path):
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "file").write_text("x")
    with pytest.raises(BagError, match="not empty"):
        BagWriter(occupied)
    w = BagWriter(tmp_path / "w")
    with pytest.raises(BagError, match="not an absolute ROS topic name"):
        w.add_topic("odometry", "nav_msgs/msg/Odometry")
    with pytest.raises(BagError, match="unknown message type"):
        w.add_topic("/x", "nope_msgs/msg/X")
    with pytest.raises(BagError, match="was not added"):
        w.write("/vtol/odometry", b"", T0)
    w.add_topic("/x", "std_msgs/msg/Float64MultiArray")
    with pytest.raises(BagError, match="already added with type"):
        w.add_topic("/x", "nav_msgs/msg/Odometry")
    with pytest.raises(BagError, match="negative timestamp"):
        w.write("/x", b"", -1)
    assert w.close() == w.close() == tmp_path / "w"
    with pytest.raises(BagError, match="already closed"):
        w.write("/x", b"", T0)
    assert not w.part_path.exists() and w.mcap_path.exists() and w.metadata_path.exists()
    r = open_bag(tmp_path / "w")  # a bag without messages is valid
    assert r.message_counts == {"/x": 0} and not r.truncated
    with pytest.raises(BagError, match="not a generated ROS message class"):
        MessageBagWriter(tmp_path / "s").write_message("/y", object(), T0)


def test_storage_tmp_false_writes_final_name_directly(tmp_path):
    w = BagWriter(tmp_path / "direct", storage_tmp=False)
    assert w.part_path == w.mcap_path
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    from rclpy.serialization import serialize_message
    w.write("/clock", serialize_message(make_clock(1)), T0)
    w.close()
    assert sorted(p.name for p in (tmp_path / "direct").iterdir()) == ["direct_0.mcap", "metadata.yaml"]
    assert open_bag(tmp_path / "direct").message_counts == {"/clock": 1}


def test_bare_mcap_file_and_reader_attributes(bag):
    r = BagReader(bag / "run1_0.mcap")
    assert not r.truncated and r.metadata is None and r.message_count == N * len(TOPICS)
    assert r.type_hashes["/clock"] == _json_hash("rosgraph_msgs/msg/Clock")
    assert r.start_time_ns == T0 and r.schema_text["nav_msgs/msg/Odometry"].startswith("# This represents")
    assert open_bag(bag).metadata["version"] == 9


def test_bounded_strings_bounded_arrays_and_inline_comments(tmp_path):
    from rmw_dds_common.msg import Gid, NodeEntitiesInfo, ParticipantEntitiesInfo
    from shape_msgs.msg import SolidPrimitive

    text = msgdefs.message_definition("shape_msgs/msg/SolidPrimitive")
    assert "float64[<=3] dimensions  # At no point" in text  # kept verbatim, comment and all
    assert "\nMSG: geometry_msgs/Polygon\n" in text
    info = ParticipantEntitiesInfo(gid=Gid(data=list(range(16))), node_entities_info_seq=[
        NodeEntitiesInfo(node_namespace="/vtol", node_name="plant", reader_gid_seq=[Gid()], writer_gid_seq=[])])
    shape = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[1.0, 2.0, 3.0])
    with MessageBagWriter(tmp_path / "b") as w:
        w.write_message("/p", info, T0)
        w.write_message("/s", shape, T0 + 1)
    read = open_bag(tmp_path / "b").messages()
    got = {topic: norm(m, type(orig)) for (topic, _, m), orig in zip(read, (info, shape))}
    assert got == {"/p": norm(info, type(info)), "/s": norm(shape, type(shape))}


# Property: whatever the sequence lengths, MessageBagWriter stores exactly the CDR bytes (rosbags is strict
# about the length, rmw_serialize over-reports it for float64 sequences). ROS strings cannot hold NUL.
from hypothesis import given, settings, strategies as st  # noqa: E402

_floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
_ros_text = st.text(alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=9)


@settings(max_examples=40, deadline=None)
@given(names=st.lists(_ros_text, max_size=4), pos=st.lists(_floats, max_size=3),
       vel=st.lists(_floats, max_size=3), eff=st.lists(_floats, max_size=3), frame=_ros_text,
       data=st.lists(_floats, max_size=5))
def test_message_writer_bytes_are_exact_cdr(tmp_path_factory, names, pos, vel, eff, frame, data):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    js = JointState(name=names, position=pos, velocity=vel, effort=eff)
    js.header.frame_id = frame
    fa = Float64MultiArray(data=data)
    path = tmp_path_factory.mktemp("prop") / "b"
    with MessageBagWriter(path) as w:
        w.write_message("/js", js, T0)
        w.write_message("/fa", fa, T0 + 1)
    for (topic, _, raw), orig in zip(open_bag(path).messages(raw=True), (js, fa)):
        type_name = "sensor_msgs/msg/JointState" if topic == "/js" else "std_msgs/msg/Float64MultiArray"
        decoded = ts.deserialize_cdr(raw, type_name)  # raises on any length mismatch
        assert norm(decoded, type(orig)) == norm(orig, type(orig))


_CHUNK_TOPICS = [f"/vtol/t{i}" for i in range(14)]
_CHUNK_MSG = b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00"


def _write_chunks(w: BagWriter, first: int, n_chunks: int) -> None:
    """14 topics (as a recorder of the loop), one chunk per 14 messages (a flush each time)."""
    for c in range(first, first + n_chunks):
        for i, t in enumerate(_CHUNK_TOPICS):
            w.write(t, _CHUNK_MSG, c * 100 + i, c * 100 + i)
        w.flush()


def _chunk_writer(path: Path) -> BagWriter:
    w = BagWriter(path, flush_interval_s=None)
    for t in _CHUNK_TOPICS:
        w.add_topic(t, "std_msgs/msg/String", "[]")
    return w


def _chunked_bag(path: Path, n_chunks: int, store: bool = True) -> Path:
    w = _chunk_writer(path)
    if not store:
        w._chunk_indexes = None  # mcap's own ChunkIndex objects (the reference for the store)
    _write_chunks(w, 0, n_chunks)
    w.close()
    return path / "bag_0.mcap"


def test_chunk_indexes_kept_out_of_memory_write_the_same_file(tmp_path):
    """The summary's chunk indexes go to an anonymous temporary file as each chunk is written: the file
    is the same byte for byte as with mcap's in-memory ChunkIndex objects, every chunk indexed, and
    the bag directory holds nothing else while recording nor after."""
    a = _chunked_bag(tmp_path / "a" / "bag", 300, store=True)
    b = _chunked_bag(tmp_path / "b" / "bag", 300, store=False)
    assert a.read_bytes() == b.read_bytes()
    summary = make_reader(open(a, "rb")).get_summary()
    assert len(summary.chunk_indexes) == 300
    assert all(len(ci.message_index_offsets) == 14 for ci in summary.chunk_indexes)
    assert sorted(p.name for p in a.parent.iterdir()) == ["bag_0.mcap", "metadata.yaml"]

    w = _chunk_writer(tmp_path / "c" / "bag")
    _write_chunks(w, 0, 200)                    # > BLOCK bytes of records: some are in the file
    assert sorted(p.name for p in w.path.iterdir()) == ["bag_0.mcap.part"]
    w.close()
    assert len(make_reader(open(w.mcap_path, "rb")).get_summary().chunk_indexes) == 200


def test_writer_memory_does_not_grow_with_the_chunks_written(tmp_path):
    """A recorder closes a chunk every flush_interval (0.5 s): 1000 more chunks (~8 min of recording)
    must not grow the writer's memory (it grew ~0.3 kB per chunk with the indexes kept as bytes,
    ~1.5 kB with mcap's objects: the recorder's RSS growth in long realtime runs)."""
    import tracemalloc

    w = _chunk_writer(tmp_path / "bag")
    _write_chunks(w, 0, 100)     # warm-up: first chunk, first block of the store
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        _write_chunks(w, 100, 1000)
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    w.close()
    assert grown < 24_000, f"the writer kept {grown} bytes more after 1000 chunks"
    summary = make_reader(open(w.mcap_path, "rb")).get_summary()
    assert len(summary.chunk_indexes) == 1100
    assert summary.statistics.message_count == 1100 * 14


def test_chunk_indexes_stay_in_memory_when_their_file_fails(tmp_path):
    """A full disk (writes to the index file fail) loses no chunk index: they stay in memory and the
    summary still indexes every chunk, in order; the file then takes them when it can again."""
    w = _chunk_writer(tmp_path / "bag")
    _write_chunks(w, 0, 120)
    real = w._index_store._file
    fails = {"on": True}

    class FullDisk:
        def __getattr__(self, name):
            return getattr(real, name)

        def write(self, data):
            if fails["on"]:
                real.write(bytes(data[:7]))     # a partial write, then ENOSPC
                raise OSError(28, "No space left on device")
            return real.write(data)

    w._index_store._file = FullDisk()
    _write_chunks(w, 120, 150)
    fails["on"] = False
    _write_chunks(w, 270, 130)
    w.close()
    ref = _chunked_bag(tmp_path / "ref" / "bag", 400, store=False)
    assert w.mcap_path.read_bytes() == ref.read_bytes()


_JITTERED_CHUNKS = r"""
import random, shutil, sys
from vtolft_ros import memtrace
if sys.argv[1] == "fixed" and not memtrace.fixed_mmap_threshold():
    print("no glibc mallopt")
    sys.exit(0)
from vtolft_ros.bag.writer import BagWriter
w = BagWriter(sys.argv[2], flush_interval_s=None)
topics = [f"/vtol/t{i}" for i in range(14)]
for t in topics:
    w.add_topic(t, "std_msgs/msg/String", "[]")
rng, data, t = random.Random(1), bytes(4000), 0
def chunk(n):
    global t
    for i in range(n):
        t += 1000
        w.write(topics[i % 14], data, t, t)
    w.flush()
for _ in range(20):
    chunk(100)
before = memtrace.rss_figures()["rss_kb"]
for i in range(300):     # 0.24-0.4 MB per chunk, now and then 0.9 MB: the traffic of 0.5 s varies
    chunk(int(100 * rng.uniform(0.6, 1.0) * (2.2 if rng.random() < 0.02 else 1.0)))
print(memtrace.rss_figures()["rss_kb"] - before)
w.close()
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator and /proc")
def test_recorder_allocator_gives_chunk_buffers_back(tmp_path):
    """The recorder fixes glibc's mmap threshold (memtrace.fixed_mmap_threshold, in recorder.main): chunks
    of varying size (the messages of one flush_interval) then leave no heap high-water mark behind.
    Measured here with glibc's dynamic threshold (the script's argument "dynamic"): +2.7 MB of RSS over
    these 300 chunks, in steps; fixed: +16 kB."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", _JITTERED_CHUNKS, "fixed", str(tmp_path / "bag")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    if "no glibc mallopt" in out.stdout:
        pytest.skip("no glibc mallopt")
    grown_kb = int(out.stdout.split()[-1])
    # the chunk indexes are in their file: what remains is a few pages of small objects
    assert grown_kb < 600, f"RSS grew {grown_kb} kB over 300 chunks"
