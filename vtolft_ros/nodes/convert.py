# SPDX-License-Identifier: Apache-2.0
"""Message <-> core tuple conversions (the only place that knows both).

Stamps carry sim time: t (s, float) <-> builtin_interfaces/Time via integer nanoseconds.
Odometry follows REP 105: pose of ``base_link`` in ``world``; twist expressed in ``base_link``.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Transform, Twist, Vector3Stamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ..core.quaternion import rotate, rotate_inv
from ..wire import BODY, ROTORS, WORLD, to_ns  # noqa: F401  (the loop's frames and stamps, used as C.WORLD ...)


def stamp(t_ns: int) -> Time:
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def stamp_ns(s) -> int:
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def odometry(t_ns: int, x) -> Odometry:
    """Odometry from a 13-element plant state (p, v world, q, w body)."""
    m = Odometry()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = WORLD
    m.child_frame_id = BODY
    pp = m.pose.pose.position
    pp.x, pp.y, pp.z = x[0], x[1], x[2]
    o = m.pose.pose.orientation
    q = (x[6], x[7], x[8], x[9])
    o.w, o.x, o.y, o.z = q
    vb = rotate_inv(q, (x[3], x[4], x[5]))
    tl = m.twist.twist.linear
    tl.x, tl.y, tl.z = vb
    ta = m.twist.twist.angular
    ta.x, ta.y, ta.z = x[10], x[11], x[12]
    return m


def from_odometry(m: Odometry):
    """(p, v_world, q, w_body) from Odometry (twist in child frame, REP 105)."""
    pp = m.pose.pose.position
    o = m.pose.pose.orientation
    q = (o.w, o.x, o.y, o.z)
    tl = m.twist.twist.linear
    ta = m.twist.twist.angular
    return (pp.x, pp.y, pp.z), rotate(q, (tl.x, tl.y, tl.z)), q, (ta.x, ta.y, ta.z)


def vector3_stamped(t_ns: int, v, frame: str) -> Vector3Stamped:
    m = Vector3Stamped()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = frame
    m.vector.x, m.vector.y, m.vector.z = float(v[0]), float(v[1]), float(v[2])
    return m


def quaternion_stamped(t_ns: int, q, frame: str = WORLD) -> QuaternionStamped:
    m = QuaternionStamped()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = frame
    m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z = (float(c) for c in q)
    return m


def joint_state(t_ns: int, frame: str = BODY, effort=None, position=None) -> JointState:
    m = JointState()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = frame
    m.name = list(ROTORS)
    if effort is not None:
        m.effort = [float(v) for v in effort]
    if position is not None:
        m.position = [float(v) for v in position]
    return m


def reference(t_ns: int, ref) -> MultiDOFJointTrajectory:
    """MultiDOFJointTrajectory with one point: p0 (transform), p0' (velocity), p0'' (acceleration)."""
    m = MultiDOFJointTrajectory()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = WORLD
    m.joint_names = [BODY]
    tr = Transform()
    tr.translation.x, tr.translation.y, tr.translation.z = ref[0]
    tr.rotation.w = 1.0
    tw = Twist()
    tw.linear.x, tw.linear.y, tw.linear.z = ref[1]
    ac = Twist()
    ac.linear.x, ac.linear.y, ac.linear.z = ref[2]
    m.points = [MultiDOFJointTrajectoryPoint(transforms=[tr], velocities=[tw], accelerations=[ac])]
    return m


def from_reference(m: MultiDOFJointTrajectory):
    """(p0, p0', p0'') from the first point; missing velocity/acceleration are zero."""
    if not m.points or not m.points[0].transforms:
        raise ValueError("reference has no point with a transform")
    pt = m.points[0]
    t = pt.transforms[0].translation
    p0 = (t.x, t.y, t.z)
    v = pt.velocities[0].linear if pt.velocities else None
    a = pt.accelerations[0].linear if pt.accelerations else None
    return p0, ((v.x, v.y, v.z) if v else (0.0, 0.0, 0.0)), ((a.x, a.y, a.z) if a else (0.0, 0.0, 0.0))


def status(name: str, level: int, message: str, values) -> DiagnosticStatus:
    """One DiagnosticStatus; ``values`` (key, value) pairs. Also the latched run status (topics.status_values)."""
    return DiagnosticStatus(level=bytes([level]) if isinstance(level, int) else level, name=name, message=message,
                            hardware_id="vtolft_ros", values=[KeyValue(key=str(k), value=str(v)) for k, v in values])


def diagnostics(t_ns: int, name: str, level: int, message: str, values: dict) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = stamp(t_ns)
    arr.status = [status(name, level, message, values.items())]
    return arr
