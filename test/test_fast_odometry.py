# SPDX-License-Identifier: Apache-2.0
"""The controllers' fast odometry path reads the same values rclpy's deserialisation does."""

from hypothesis import given, settings, strategies as st

from vtolft_ros.nodes.common import fast_odometry

finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(finite, min_size=13, max_size=13), st.integers(0, 2**31 - 1), st.integers(0, 999_999_999),
       st.text(max_size=12), st.text(max_size=12), st.lists(finite, min_size=36, max_size=36))
def test_fast_odometry_equals_rclpy_deserialisation(vals, sec, nsec, frame, child, cov):
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id, m.child_frame_id = frame, child
    p, o, tl, ta = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear, m.twist.twist.angular
    p.x, p.y, p.z, o.w, o.x, o.y, o.z, tl.x, tl.y, tl.z, ta.x, ta.y, ta.z = vals
    m.pose.covariance = cov
    m.twist.covariance = cov[::-1]
    data = serialize_message(m)
    ref = deserialize_message(data, Odometry)
    fast = fast_odometry(data)
    assert fast is not None
    assert (fast.header.stamp.sec, fast.header.stamp.nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
    for a, b in ((fast.pose.pose.position, ref.pose.pose.position), (fast.twist.twist.linear, ref.twist.twist.linear),
                 (fast.twist.twist.angular, ref.twist.twist.angular)):
        assert (a.x, a.y, a.z) == (b.x, b.y, b.z)
    fo, ro = fast.pose.pose.orientation, ref.pose.pose.orientation
    assert (fo.w, fo.x, fo.y, fo.z) == (ro.w, ro.x, ro.y, ro.z)


def test_garbage_bytes_are_not_taken_for_odometry():
    assert fast_odometry(b"\x00\x01\x00\x00" + b"\xff" * 7) is None
    assert fast_odometry(b"") is None
