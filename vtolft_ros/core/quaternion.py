# SPDX-License-Identifier: Apache-2.0
"""Quaternion and rotation math of the paper (eqs. 3, 5, 20), scalar-first, Hamilton convention.

``q = (q0, q1, q2, q3)`` is a unit quaternion rotating body vectors into the world frame:
``v_world = R(q) v_body`` with R from eq. (5). Angular velocity ``omega`` is in the body frame and
``q' = P(q) omega`` (eq. 3).
"""

from math import asin, atan2, cos, sin, sqrt


def skew(x):
    """Cross-product matrix x^x (the paper's superscript x / *), as a row tuple of tuples."""
    return ((0.0, -x[2], x[1]), (x[2], 0.0, -x[0]), (-x[1], x[0], 0.0))


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm(a):
    return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def quat_mul(a, b):
    """Quaternion product a (.) b (Hamilton)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


def quat_conj(q):
    """Inverse of a unit quaternion, q^-1 = [q0, -qr]."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q):
    n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotation_matrix(q):
    """R(q) of eq. (5): (q0^2 - qr.qr) I + 2 qr qr^T + 2 q0 qr^x. Rows as tuples."""
    q0, q1, q2, q3 = q
    s = q0 * q0 - (q1 * q1 + q2 * q2 + q3 * q3)
    return ((s + 2 * q1 * q1, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
            (2 * (q1 * q2 + q0 * q3), s + 2 * q2 * q2, 2 * (q2 * q3 - q0 * q1)),
            (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), s + 2 * q3 * q3))


def rotate(q, v):
    """R(q) v: body vector to world."""
    q0, q1, q2, q3 = q
    # v + 2 q0 (qr x v) + 2 qr x (qr x v)
    tx = 2.0 * (q2 * v[2] - q3 * v[1])
    ty = 2.0 * (q3 * v[0] - q1 * v[2])
    tz = 2.0 * (q1 * v[1] - q2 * v[0])
    return (v[0] + q0 * tx + (q2 * tz - q3 * ty),
            v[1] + q0 * ty + (q3 * tx - q1 * tz),
            v[2] + q0 * tz + (q1 * ty - q2 * tx))


def rotate_inv(q, v):
    """R(q)^T v: world vector to body."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def body_z(q):
    """R(q) e3: the thrust direction in the world frame."""
    q0, q1, q2, q3 = q
    return (2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)


def quat_derivative(q, w):
    """q' = P(q) omega, eq. (3), with P(q) = 1/2 [-qr^T; qr^x + q0 I]."""
    q0, q1, q2, q3 = q
    wx, wy, wz = w
    return (0.5 * (-q1 * wx - q2 * wy - q3 * wz),
            0.5 * (q0 * wx - q3 * wy + q2 * wz),
            0.5 * (q3 * wx + q0 * wy - q1 * wz),
            0.5 * (-q2 * wx + q1 * wy + q0 * wz))


def p_matrix(q):
    """P(q) of eq. (3) as a 4x3 row tuple."""
    q0, q1, q2, q3 = q
    return ((-0.5 * q1, -0.5 * q2, -0.5 * q3),
            (0.5 * q0, -0.5 * q3, 0.5 * q2),
            (0.5 * q3, 0.5 * q0, -0.5 * q1),
            (-0.5 * q2, 0.5 * q1, 0.5 * q0))


def body_rate_from_quat_rate(q, qd):
    """omega = 4 P(q)^T q' (the paper's omega_c = 4 P(q_c)^T q_c'); exact for unit q and q.q' = 0."""
    q0, q1, q2, q3 = q
    d0, d1, d2, d3 = qd
    return (2.0 * (-q1 * d0 + q0 * d1 + q3 * d2 - q2 * d3),
            2.0 * (-q2 * d0 - q3 * d1 + q0 * d2 + q1 * d3),
            2.0 * (-q3 * d0 + q2 * d1 - q1 * d2 + q0 * d3))


def error_quaternion(qc, q, shortest_path=True):
    """q~ = q_c^-1 (.) q, eq. (20). With ``shortest_path`` the sign is flipped when q~0 < 0.

    Written out as in eq. (20): [qc0 q0 + qcr.qr, qc0 qr - q0 qcr - qcr^x qr].
    """
    e = quat_mul(quat_conj(qc), q)
    return (-e[0], -e[1], -e[2], -e[3]) if shortest_path and e[0] < 0.0 else e


def from_euler(roll, pitch, yaw):
    """Quaternion from Z-Y-X (yaw, pitch, roll) Euler angles in radians."""
    cr, sr = cos(roll / 2), sin(roll / 2)
    cp, sp = cos(pitch / 2), sin(pitch / 2)
    cy, sy = cos(yaw / 2), sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def to_euler(q):
    """(roll, pitch, yaw) in radians, Z-Y-X convention."""
    q0, q1, q2, q3 = q
    roll = atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    sp = max(-1.0, min(1.0, 2 * (q0 * q2 - q3 * q1)))
    pitch = asin(sp)
    yaw = atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


def tilt_angle(q):
    """Angle between body z and world z, radians."""
    from math import acos
    c = max(-1.0, min(1.0, body_z(q)[2]))
    return acos(c)
