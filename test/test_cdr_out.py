# SPDX-License-Identifier: Apache-2.0
"""The wire codecs (vtolft_ros.wire) agree with rclpy's (de)serialisation and are exact CDR.

Every encoder in vtolft_ros.wire must produce bytes that rclpy deserializes into
exactly the message the matching vtolft_ros.nodes.convert builder makes (rclpy's own output is
not byte-comparable: it leaves padding bytes uninitialised, and pads JointState at the end), and
that the parsers read back, and that rosbags (strict about the length) decodes and re-encodes to
the same bytes (exact size, zero padding). The fast readers the nodes subscribe with must see the
fields rclpy's deserialisation sees, and hand anything else to it.
"""

import math

import pytest
from hypothesis import given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from vtolft_ros import wire as O
from vtolft_ros.nodes import convert as C
from vtolft_ros.nodes.common import FAST_READERS

finite = st.floats(-1e9, 1e9, allow_nan=False)
stamps = st.integers(0, (2**31 - 1) * 1_000_000_000 + 999_999_999)
vec3 = st.tuples(finite, finite, finite)
frames = st.sampled_from([C.WORLD, C.BODY, "", "map", "a_rather_long_frame_name/with/slashes"])


def _exact(data: bytes, type_name: str) -> bool:
    """rosbags (strict about the length) decodes ``data`` and re-encodes it to the same bytes (zero padding)."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    return bytes(ts.serialize_cdr(ts.deserialize_cdr(data, type_name), type_name)) == data


def _types():
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    return QuaternionStamped, Vector3Stamped, Odometry, Clock, JointState, MultiDOFJointTrajectory


@settings(max_examples=200, deadline=None)
@given(stamps, vec3, frames)
def test_vector3_stamped(t_ns, v, frame):
    _, Vector3Stamped, *_ = _types()
    data = O.vector3_stamped(t_ns, v, frame)
    assert deserialize_message(data, Vector3Stamped) == C.vector3_stamped(t_ns, v, frame)
    assert len(data) == len(serialize_message(C.vector3_stamped(t_ns, v, frame)))
    assert _exact(data, "geometry_msgs/msg/Vector3Stamped")
    assert O.parse_vector3_stamped(data) == (t_ns, tuple(float(x) for x in v))


@settings(max_examples=200, deadline=None)
@given(stamps, st.tuples(finite, finite, finite, finite), frames)
def test_quaternion_stamped(t_ns, q, frame):
    QuaternionStamped, *_ = _types()
    data = O.quaternion_stamped(t_ns, q, frame)
    assert deserialize_message(data, QuaternionStamped) == C.quaternion_stamped(t_ns, q, frame)
    assert O.parse_quaternion_stamped(data) == (t_ns, tuple(q))


@settings(max_examples=200, deadline=None)
@given(stamps, st.lists(finite, min_size=13, max_size=13))
def test_odometry(t_ns, x):
    _, _, Odometry, *_ = _types()
    n = math.sqrt(sum(c * c for c in x[6:10])) or 1.0
    x[6:10] = [c / n for c in x[6:10]]          # the body velocity is the state's world velocity rotated by q
    data = O.odometry(t_ns, x)
    assert deserialize_message(data, Odometry) == C.odometry(t_ns, x)
    assert len(data) == len(serialize_message(C.odometry(t_ns, x)))
    assert _exact(data, "nav_msgs/msg/Odometry")
    s, (p, q, _vb, w) = O.parse_odometry(data)
    assert (s, p, q, w) == (t_ns, tuple(x[0:3]), tuple(x[6:10]), tuple(x[10:13]))


@settings(max_examples=200, deadline=None)
@given(stamps, st.tuples(finite, finite, finite, finite), st.tuples(finite, finite, finite, finite),
       st.sampled_from(["effort", "position", "both"]), frames)
def test_joint_state(t_ns, values, other, which, frame):
    *_, JointState, _ = _types()
    kw = {"effort": values, "position": other} if which == "both" else {which: values}
    data = O.joint_state(t_ns, frame, **kw)
    assert deserialize_message(data, JointState) == C.joint_state(t_ns, frame, **kw)
    assert _exact(data, "sensor_msgs/msg/JointState")
    if which == "both":      # the fault estimate: v^ in position, confidence in effort
        assert O.parse_joint_state_position_effort(data) == (t_ns, (*other, *values))
    else:
        parse = O.parse_joint_state_effort if which == "effort" else O.parse_joint_state_position
        assert parse(data) == (t_ns, tuple(values))


def test_joint_state_takes_arrays_of_four():
    with pytest.raises(ValueError):
        O.joint_state(0, effort=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError):
        O.joint_state(0)
    with pytest.raises(ValueError):
        O.joint_state(0, effort=(1.0,) * 4, position=(1.0,) * 5)


_text = st.text(alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=12)


@settings(max_examples=100, deadline=None)
@given(stamps, _text, st.integers(0, 3), _text, st.dictionaries(_text, _text, max_size=4))
def test_diagnostics(t_ns, name, level, message, values):
    from diagnostic_msgs.msg import DiagnosticArray
    data = O.diagnostics(t_ns, name, level, message, values)
    assert deserialize_message(data, DiagnosticArray) == C.diagnostics(t_ns, name, level, message, values)
    assert _exact(data, "diagnostic_msgs/msg/DiagnosticArray")
    assert O.parse_diagnostics(data) == (t_ns, [(level, name, message, {str(k): str(v) for k, v in values.items()})])


@settings(max_examples=200, deadline=None)
@given(stamps, vec3, vec3, vec3)
def test_reference(t_ns, p, v, a):
    *_, MultiDOFJointTrajectory = _types()
    data = O.reference(t_ns, (p, v, a))
    assert deserialize_message(data, MultiDOFJointTrajectory) == C.reference(t_ns, (p, v, a))
    assert len(data) == len(serialize_message(C.reference(t_ns, (p, v, a))))
    assert _exact(data, "trajectory_msgs/msg/MultiDOFJointTrajectory")
    s, vals = O.parse_reference(data)
    assert s == t_ns
    assert C.from_reference(deserialize_message(data, MultiDOFJointTrajectory)) == (
        tuple(p), tuple(v), tuple(a))


@settings(max_examples=100, deadline=None)
@given(stamps)
def test_clock(t_ns):
    *_, Clock, _, _ = _types()
    assert serialize_message(Clock(clock=C.stamp(t_ns))) == O.clock(t_ns)


# -- the fast readers ------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(stamps, st.tuples(finite, finite, finite, finite), frames)
def test_fast_readers_see_what_rclpy_sees(t_ns, vals, frame):
    QuaternionStamped, Vector3Stamped, _, _, JointState, _ = _types()
    msgs = {"geometry_msgs/msg/QuaternionStamped": C.quaternion_stamped(t_ns, vals, frame),
            "geometry_msgs/msg/Vector3Stamped": C.vector3_stamped(t_ns, vals[:3], frame),
            "sensor_msgs/msg/JointState": C.joint_state(t_ns, frame, effort=vals)}
    for name, m in msgs.items():
        fast = FAST_READERS[name](serialize_message(m))     # rclpy's own bytes, padding and all
        assert (fast.header.stamp.sec, fast.header.stamp.nanosec) == (m.header.stamp.sec, m.header.stamp.nanosec)
        if name.endswith("QuaternionStamped"):
            q = m.quaternion
            assert (fast.quaternion.w, fast.quaternion.x, fast.quaternion.y, fast.quaternion.z) == (q.w, q.x, q.y, q.z)
        elif name.endswith("Vector3Stamped"):
            assert (fast.vector.x, fast.vector.y, fast.vector.z) == (m.vector.x, m.vector.y, m.vector.z)
        else:
            assert tuple(fast.effort) == tuple(m.effort)


def test_fast_readers_refuse_other_layouts():
    """Big-endian or truncated bytes raise (the node then falls back to rclpy's deserialisation)."""
    good = O.vector3_stamped(5, (1.0, 2.0, 3.0), C.WORLD)
    for name, reader in FAST_READERS.items():
        for bad in (b"", good[:10], b"\x00\x00" + good[2:]):
            with pytest.raises(ValueError):
                reader(bad)
