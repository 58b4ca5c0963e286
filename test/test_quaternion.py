# SPDX-License-Identifier: Apache-2.0
"""Quaternion and rotation math (eqs. 3, 5, 20): algebraic properties checked against independent numpy forms."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vtolft_ros.core import quaternion as Q

SET = settings(max_examples=200, deadline=None)

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
quat4 = st.tuples(finite, finite, finite, finite)


@st.composite
def unit_quats(draw):
    q = draw(st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4))
    n = math.sqrt(sum(x * x for x in q))
    assume(n > 1e-3)
    return tuple(x / n for x in q)


def npq(q):
    return np.asarray(q, float)


def hamilton(a, b):
    """Independent Hamilton product: [a0 b0 - a.b, a0 b + b0 a + a x b]."""
    a0, av = a[0], np.asarray(a[1:], float)
    b0, bv = b[0], np.asarray(b[1:], float)
    return np.concatenate([[a0 * b0 - av @ bv], a0 * bv + b0 * av + np.cross(av, bv)])


def skew_np(x):
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def R_eq5(q):
    """Eq. (5) written out with numpy: (q0^2 - qr.qr) I + 2 qr qr^T + 2 q0 qr^x."""
    q0, qr = q[0], np.asarray(q[1:], float)
    return (q0 * q0 - qr @ qr) * np.eye(3) + 2 * np.outer(qr, qr) + 2 * q0 * skew_np(qr)


def P_eq3(q):
    """P(q) of eq. (3): 1/2 [-qr^T; qr^x + q0 I]."""
    q0, qr = q[0], np.asarray(q[1:], float)
    return 0.5 * np.vstack([-qr[None, :], skew_np(qr) + q0 * np.eye(3)])


def M(rows):
    return np.asarray(rows, float)


# ----------------------------------------------------------------------------------------------
# products and inverses

@SET
@given(quat4, quat4, quat4)
def test_quat_mul_is_associative(a, b, c):
    left = npq(Q.quat_mul(Q.quat_mul(a, b), c))
    right = npq(Q.quat_mul(a, Q.quat_mul(b, c)))
    scale = 1.0 + np.linalg.norm(a) * np.linalg.norm(b) * np.linalg.norm(c)
    np.testing.assert_allclose(left, right, atol=1e-12 * scale)


@SET
@given(quat4, quat4)
def test_quat_mul_matches_hamilton_definition(a, b):
    scale = 1.0 + np.linalg.norm(a) * np.linalg.norm(b)
    np.testing.assert_allclose(npq(Q.quat_mul(a, b)), hamilton(a, b), atol=1e-12 * scale)


@SET
@given(quat4, quat4)
def test_quat_mul_norm_is_multiplicative(a, b):
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    assert np.linalg.norm(Q.quat_mul(a, b)) == pytest.approx(na * nb, rel=1e-12, abs=1e-12)


@SET
@given(unit_quats())
def test_conj_is_inverse_for_unit_quaternions(q):
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(Q.quat_mul(q, Q.quat_conj(q)), ident, atol=1e-14)
    np.testing.assert_allclose(Q.quat_mul(Q.quat_conj(q), q), ident, atol=1e-14)


@SET
@given(quat4)
def test_normalize_gives_unit_norm_and_same_direction(q):
    n = np.linalg.norm(q)
    assume(n > 1e-6)
    u = npq(Q.quat_normalize(q))
    assert np.linalg.norm(u) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(u * n, q, atol=1e-12 * (1 + n))


# ----------------------------------------------------------------------------------------------
# rotation matrix (5)

@SET
@given(unit_quats())
def test_rotation_matrix_is_orthonormal_with_det_plus_one(q):
    R = M(Q.rotation_matrix(q))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


@SET
@given(unit_quats())
def test_rotation_matrix_matches_eq5_and_the_sandwich_product(q):
    R = M(Q.rotation_matrix(q))
    np.testing.assert_allclose(R, R_eq5(q), atol=1e-14)
    # column j of R is q (0, e_j) q*: R rotates body vectors into the world frame
    for j in range(3):
        e = np.zeros(4)
        e[1 + j] = 1.0
        col = hamilton(hamilton(q, e), Q.quat_conj(q))
        assert col[0] == pytest.approx(0.0, abs=1e-14)
        np.testing.assert_allclose(R[:, j], col[1:], atol=1e-14)


@SET
@given(unit_quats(), unit_quats())
def test_rotation_of_product_is_product_of_rotations(q1, q2):
    lhs = M(Q.rotation_matrix(Q.quat_mul(q1, q2)))
    rhs = M(Q.rotation_matrix(q1)) @ M(Q.rotation_matrix(q2))
    np.testing.assert_allclose(lhs, rhs, atol=1e-13)


@SET
@given(unit_quats())
def test_q_and_minus_q_give_the_same_rotation(q):
    mq = tuple(-x for x in q)
    np.testing.assert_allclose(M(Q.rotation_matrix(q)), M(Q.rotation_matrix(mq)), atol=0)


@SET
@given(unit_quats(), vec3)
def test_rotate_equals_R_times_v(q, v):
    R = M(Q.rotation_matrix(q))
    tol = 1e-13 * (1 + np.linalg.norm(v))
    np.testing.assert_allclose(Q.rotate(q, v), R @ np.asarray(v), atol=tol)
    np.testing.assert_allclose(Q.rotate_inv(q, v), R.T @ np.asarray(v), atol=tol)


@SET
@given(unit_quats(), vec3)
def test_rotate_inv_inverts_rotate(q, v):
    tol = 1e-13 * (1 + np.linalg.norm(v))
    np.testing.assert_allclose(Q.rotate_inv(q, Q.rotate(q, v)), v, atol=tol)
    np.testing.assert_allclose(Q.rotate(q, Q.rotate_inv(q, v)), v, atol=tol)
    assert np.linalg.norm(Q.rotate(q, v)) == pytest.approx(np.linalg.norm(v), abs=tol)


@SET
@given(unit_quats())
def test_body_z_is_R_e3(q):
    np.testing.assert_allclose(Q.body_z(q), M(Q.rotation_matrix(q))[:, 2], atol=1e-14)


@SET
@given(unit_quats())
def test_tilt_angle_is_angle_between_body_z_and_world_z(q):
    bz = M(Q.rotation_matrix(q))[:, 2]
    expect = math.acos(max(-1.0, min(1.0, bz[2])))
    assert Q.tilt_angle(q) == pytest.approx(expect, abs=1e-7)


# ----------------------------------------------------------------------------------------------
# kinematics (3)

@SET
@given(unit_quats())
def test_p_matrix_matches_eq3_and_is_a_scaled_isometry(q):
    P = M(Q.p_matrix(q))
    np.testing.assert_allclose(P, P_eq3(q), atol=1e-15)
    np.testing.assert_allclose(P.T @ P, np.eye(3) / 4, atol=1e-14)
    np.testing.assert_allclose(P.T @ npq(q), np.zeros(3), atol=1e-14)


@SET
@given(unit_quats(), vec3)
def test_quat_derivative_is_P_omega_and_half_q_times_omega(q, w):
    qd = npq(Q.quat_derivative(q, w))
    tol = 1e-13 * (1 + np.linalg.norm(w))
    np.testing.assert_allclose(qd, P_eq3(q) @ np.asarray(w), atol=tol)
    np.testing.assert_allclose(qd, 0.5 * hamilton(q, (0.0, *w)), atol=tol)
    # the derivative is tangent to the unit sphere
    assert abs(qd @ npq(q)) < tol


@SET
@given(unit_quats(), vec3)
def test_body_rate_from_quat_rate_inverts_quat_derivative(q, w):
    w_back = Q.body_rate_from_quat_rate(q, Q.quat_derivative(q, w))
    np.testing.assert_allclose(w_back, w, atol=1e-13 * (1 + np.linalg.norm(w)))
    np.testing.assert_allclose(w_back, 4 * P_eq3(q).T @ npq(Q.quat_derivative(q, w)),
                               atol=1e-13 * (1 + np.linalg.norm(w)))


@SET
@given(unit_quats(), st.tuples(*[st.floats(-3.0, 3.0)] * 3))
def test_quat_derivative_matches_finite_difference_of_constant_body_rate_rotation(q, w):
    """For constant body rate w, q(t) = q (.) exp(w t / 2); its derivative at 0 is P(q) w."""
    wn = np.linalg.norm(w)
    h = 1e-6

    def q_at(t):
        if wn == 0:
            return npq(q)
        ang = wn * t / 2
        e = np.concatenate([[math.cos(ang)], math.sin(ang) * np.asarray(w) / wn])
        return hamilton(q, e)

    fd = (q_at(h) - q_at(-h)) / (2 * h)
    np.testing.assert_allclose(Q.quat_derivative(q, w), fd, atol=1e-8 * (1 + wn ** 3))


# ----------------------------------------------------------------------------------------------
# error quaternion (20)

@SET
@given(unit_quats(), unit_quats())
def test_error_quaternion_matches_eq20_written_out(qc, q):
    qc0, qcr = qc[0], np.asarray(qc[1:])
    q0, qr = q[0], np.asarray(q[1:])
    expect = np.concatenate([[qc0 * q0 + qcr @ qr], qc0 * qr - q0 * qcr - skew_np(qcr) @ qr])
    np.testing.assert_allclose(Q.error_quaternion(qc, q, shortest_path=False), expect, atol=1e-14)


@SET
@given(unit_quats(), unit_quats())
def test_shortest_path_error_has_nonnegative_scalar_and_same_rotation(qc, q):
    raw = npq(Q.error_quaternion(qc, q, shortest_path=False))
    sp = npq(Q.error_quaternion(qc, q, shortest_path=True))
    assert sp[0] >= 0.0
    # the same rotation: equal up to sign, equal rotation matrices
    assert np.allclose(sp, raw, atol=0) or np.allclose(sp, -raw, atol=0)
    np.testing.assert_allclose(M(Q.rotation_matrix(sp)), M(Q.rotation_matrix(raw)), atol=1e-14)
    # R~ = Rc^T R
    np.testing.assert_allclose(M(Q.rotation_matrix(sp)), M(Q.rotation_matrix(qc)).T @ M(Q.rotation_matrix(q)),
                               atol=1e-13)


@SET
@given(unit_quats())
def test_error_quaternion_of_equal_attitudes_is_identity_even_with_sign_flip(q):
    np.testing.assert_allclose(Q.error_quaternion(q, q), (1.0, 0.0, 0.0, 0.0), atol=1e-14)
    mq = tuple(-x for x in q)
    np.testing.assert_allclose(Q.error_quaternion(q, mq, shortest_path=True), (1.0, 0.0, 0.0, 0.0), atol=1e-14)
    np.testing.assert_allclose(Q.error_quaternion(q, mq, shortest_path=False), (-1.0, 0.0, 0.0, 0.0), atol=1e-14)


# ----------------------------------------------------------------------------------------------
# Euler angles, cross products

angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
pitch_ok = st.floats(-1.45, 1.45)   # away from gimbal lock at +-pi/2


@SET
@given(angle, pitch_ok, angle)
def test_euler_round_trip(roll, pitch, yaw):
    r, p, y = Q.to_euler(Q.from_euler(roll, pitch, yaw))
    assert r == pytest.approx(roll, abs=1e-9)
    assert p == pytest.approx(pitch, abs=1e-9)
    assert y == pytest.approx(yaw, abs=1e-9)


@SET
@given(angle, pitch_ok, angle)
def test_from_euler_is_zyx_composition(roll, pitch, yaw):
    """R(from_euler(r, p, y)) = Rz(y) Ry(p) Rx(r), written independently."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), \
        math.sin(yaw)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    q = Q.from_euler(roll, pitch, yaw)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(M(Q.rotation_matrix(q)), Rz @ Ry @ Rx, atol=1e-14)


@SET
@given(vec3, vec3)
def test_skew_times_y_is_cross_product(x, y):
    S = M(Q.skew(x))
    np.testing.assert_allclose(S, -S.T, atol=0)
    tol = 1e-12 * (1 + np.linalg.norm(x) * np.linalg.norm(y))
    np.testing.assert_allclose(S @ np.asarray(y), np.cross(x, y), atol=tol)
    np.testing.assert_allclose(Q.cross(x, y), np.cross(x, y), atol=tol)
    assert Q.dot(x, y) == pytest.approx(float(np.dot(x, y)), abs=tol)
    assert Q.norm(x) == pytest.approx(float(np.linalg.norm(x)), abs=1e-12 * (1 + np.linalg.norm(x)))
