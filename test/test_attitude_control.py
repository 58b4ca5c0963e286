# SPDX-License-Identifier: Apache-2.0
"""Attitude loop: torque command (24) with Q_r of (23), estimator (25)-(27), command filter for omega_c."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vtolft_ros.core import quaternion as Q
from vtolft_ros.core.attitude_control import ProposedAttitudeController
from vtolft_ros.core.command_filter import QuaternionCommandFilter, discretise_second_order
from vtolft_ros.core.estimator import DynamicsEstimator3
from vtolft_ros.core.mixer import Mixer
from vtolft_ros.core.params import AttitudeGains, VehicleParams

SET = settings(max_examples=200, deadline=None)
VEH = VehicleParams(inertia=(0.0064, 0.0081, 0.0128))


@st.composite
def unit_quats(draw):
    q = draw(st.tuples(*[st.floats(-1.0, 1.0)] * 4))
    n = math.sqrt(sum(x * x for x in q))
    assume(n > 1e-2)
    return tuple(x / n for x in q)


rates = st.tuples(*[st.floats(-10.0, 10.0)] * 3)


def make(k3=0.4, k4=0.4, alpha=0.25, qr_inertia=True, shortest=True, estimator=False, wn=50.0, zeta=1.0,
         vehicle=VEH):
    gains = AttitudeGains(k3=k3, k4=k4, alpha_a=alpha, rate_hz=200.0, cmd_filter_wn=wn, cmd_filter_zeta=zeta,
                          qr_inertia=qr_inertia, shortest_path=shortest, estimator=estimator)
    est = DynamicsEstimator3(alpha, 1.0 / 200) if estimator else None
    return ProposedAttitudeController(vehicle, gains, est)


def hamilton(a, b):
    a0, av = a[0], np.asarray(a[1:], float)
    b0, bv = b[0], np.asarray(b[1:], float)
    return np.concatenate([[a0 * b0 - av @ bv], a0 * bv + b0 * av + np.cross(av, bv)])


def skew(x):
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def R_of(q):
    q0, qr = q[0], np.asarray(q[1:], float)
    return (q0 * q0 - qr @ qr) * np.eye(3) + 2 * np.outer(qr, qr) + 2 * q0 * skew(qr)


def torque_eq24(qc, wc, q, w, J, k3, k4, qr_inertia=True, tau_hat=(0.0, 0.0, 0.0)):
    """Eqs. (20)-(24) written out with numpy (shortest-path error quaternion)."""
    e = hamilton((qc[0], -qc[1], -qc[2], -qc[3]), q)
    if e[0] < 0:
        e = -e
    e0, er = e[0], e[1:]
    Rt = R_of(e)
    wcb = Rt.T @ np.asarray(wc)
    we = np.asarray(w) - wcb
    s = we + k3 * er
    Jm = np.diag(J)
    Jq = Jm if qr_inertia else np.eye(3)
    w = np.asarray(w)
    Qr = -np.cross(w, Jm @ w) + Jm @ np.cross(we, wcb) + k3 * Jq @ (skew(er) + e0 * np.eye(3)) @ we / 2
    return -er - k4 * s - Qr - np.asarray(tau_hat), dict(e=e, we=we, s=s, Qr=Qr)


def rotating_commands(q0, w, n, dt=1.0 / 200):
    """q0 (.) exp(w t / 2): a constant body-rate rotation, sampled."""
    w = np.asarray(w, float)
    wn = np.linalg.norm(w)
    out = []
    for k in range(n):
        ang = wn * k * dt / 2
        ex = np.concatenate([[math.cos(ang)], (math.sin(ang) / wn) * w]) if wn > 0 else np.array([1.0, 0, 0, 0])
        out.append(tuple(hamilton(q0, ex)))
    return out


# ----------------------------------------------------------------------------------------------

@SET
@given(unit_quats(), st.floats(0.0, 20.0), st.booleans())
def test_zero_error_zero_rate_gives_zero_torque(q, thrust, estimator):
    ctl = make(k3=7.0, k4=1.0, alpha=0.2, estimator=estimator)
    out = ctl.step(q, (0.0, 0.0, 0.0), q, thrust)
    np.testing.assert_allclose(out.tau, (0.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(out.tau_hat, (0.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(out.q_c, q, atol=1e-15)
    np.testing.assert_allclose(out.omega_c, (0.0, 0.0, 0.0), atol=1e-15)
    f = min(max(thrust / 4, 0.0), VEH.rotor_thrust_max)
    np.testing.assert_allclose(out.rotor_cmd, (f, f, f, f), atol=1e-12)


@SET
@given(st.sampled_from([0, 1, 2]), st.floats(1e-3, 0.5), st.sampled_from([1.0, -1.0]), st.booleans())
def test_small_attitude_error_gives_restoring_torque(axis, mag, sign, estimator):
    angles = [0.0, 0.0, 0.0]
    angles[axis] = sign * mag
    q = Q.from_euler(*angles)           # roll about x, pitch about y, yaw about z
    ctl = make(k3=7.0, k4=1.0, alpha=0.2, estimator=estimator)
    tau = ctl.step(q, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 10.0).tau
    assert tau[axis] * sign < 0
    for j in range(3):
        if j != axis:
            assert abs(tau[j]) < 1e-12


@SET
@given(st.sampled_from([0, 1, 2]), st.floats(1e-3, 5.0), st.sampled_from([1.0, -1.0]))
def test_body_rate_with_zero_attitude_error_is_damped(axis, mag, sign):
    w = [0.0, 0.0, 0.0]
    w[axis] = sign * mag
    ctl = make(k3=7.0, k4=1.0)
    tau = ctl.step((1.0, 0.0, 0.0, 0.0), tuple(w), (1.0, 0.0, 0.0, 0.0), 10.0).tau
    # single-axis rate: w x Jw = 0, so tau = -(k4 + k3 J/2) w
    assert tau[axis] == pytest.approx(-(1.0 + 7.0 * VEH.inertia[axis] / 2) * w[axis], rel=1e-12)


@SET
@given(unit_quats(), unit_quats(), rates, rates, st.booleans(), st.floats(0.1, 10.0), st.floats(0.1, 5.0))
def test_torque_matches_eqs_20_to_24_with_a_rotating_command(q_start, q, w, wcmd, qr_inertia, k3, k4):
    ctl = make(k3=k3, k4=k4, qr_inertia=qr_inertia)
    cmds = rotating_commands(q_start, wcmd, 40)
    for c in cmds[:-1]:
        ctl.step(q, w, c, 10.0)
    qc, _qcd, wc = ctl.filter.output()          # what the next step will use
    out = ctl.step(q, w, cmds[-1], 10.0)
    np.testing.assert_allclose(out.q_c, qc, atol=0)
    np.testing.assert_allclose(out.omega_c, wc, atol=0)
    tau, _ = torque_eq24(qc, wc, q, w, VEH.inertia, k3, k4, qr_inertia)
    np.testing.assert_allclose(out.tau, tau, atol=1e-10 * (1 + np.abs(tau).max()))
    np.testing.assert_allclose(out.rotor_cmd, Mixer(VEH.arm_length, VEH.yaw_moment_coeff,
                                                    VEH.rotor_thrust_max).mix(10.0, out.tau), atol=0)


@SET
@given(unit_quats(), unit_quats(), rates, st.floats(0.1, 10.0), st.floats(0.1, 5.0))
def test_qr_inertia_flag_changes_torque_by_exactly_the_J_term(qc, q, w, k3, k4):
    """tau(J form) - tau(literal form) = -k3 (J - I) (q~r^x + q~0 I) w~ / 2 (eq. 23, PAPER_NOTES)."""
    a = make(k3=k3, k4=k4, qr_inertia=True).step(q, w, qc, 10.0).tau
    b = make(k3=k3, k4=k4, qr_inertia=False).step(q, w, qc, 10.0).tau
    _, parts = torque_eq24(qc, (0.0, 0.0, 0.0), q, w, VEH.inertia, k3, k4)
    e = parts["e"]
    term = -k3 * (np.diag(VEH.inertia) - np.eye(3)) @ (skew(e[1:]) + e[0] * np.eye(3)) @ parts["we"] / 2
    np.testing.assert_allclose(np.subtract(a, b), term, atol=1e-12 * (1 + np.abs(term).max()))
    if np.linalg.norm(parts["we"]) > 1e-3:
        assert np.abs(np.subtract(a, b)).max() > 0


@SET
@given(unit_quats(), unit_quats(), rates)
def test_estimator_wiring_eqs_25_to_27(qc, q, w):
    """tau0 = (24) with tau^ = (Js - v_s)/alpha + v_tau; then v_s <- Js and v_tau <- -Q_r - tau0."""
    k3, k4, alpha = 7.0, 1.0, 0.2
    ctl = make(k3=k3, k4=k4, alpha=alpha, estimator=True)
    est = ctl.estimator
    est.yx, est.yf = (0.01, -0.02, 0.03), (0.1, 0.2, -0.3)
    yx0, yf0 = np.array(est.yx), np.array(est.yf)
    _, parts = torque_eq24(qc, (0.0, 0.0, 0.0), q, w, VEH.inertia, k3, k4)
    Js = np.asarray(VEH.inertia) * parts["s"]
    th = (Js - yx0) * (1 - math.exp(-(1 / 200) / alpha)) * 200 + yf0     # discrete 1/alpha = beta/dt
    tau, _ = torque_eq24(qc, (0.0, 0.0, 0.0), q, w, VEH.inertia, k3, k4, tau_hat=th)
    out = ctl.step(q, w, qc, 10.0)
    np.testing.assert_allclose(out.tau_hat, th, atol=1e-10)
    np.testing.assert_allclose(out.tau, tau, atol=1e-10)
    beta = 1 - math.exp(-(1 / 200) / alpha)
    np.testing.assert_allclose(est.yx, yx0 + beta * (Js - yx0), atol=1e-12)
    np.testing.assert_allclose(est.yf, yf0 + beta * (-parts["Qr"] - tau - yf0), atol=1e-10)


# ----------------------------------------------------------------------------------------------
# command filter

def test_discretisation_matches_closed_form_for_critical_damping():
    wn, dt = 50.0, 0.005
    (p00, p01), (p10, p11) = discretise_second_order(wn, 1.0, dt)[0]
    g0, g1 = discretise_second_order(wn, 1.0, dt)[1]
    e = math.exp(-wn * dt)
    assert p00 == pytest.approx((1 + wn * dt) * e, rel=1e-12)
    assert p01 == pytest.approx(dt * e, rel=1e-12)
    assert p10 == pytest.approx(-wn * wn * dt * e, rel=1e-12)
    assert p11 == pytest.approx((1 - wn * dt) * e, rel=1e-12)
    assert g0 == pytest.approx(1 - (1 + wn * dt) * e, rel=1e-12)     # unit-step response
    assert g1 == pytest.approx(wn * wn * dt * e, rel=1e-12)


@pytest.mark.parametrize("wn,zeta,dt", [(50.0, 0.7, 0.005), (10.0, 0.3, 0.01), (200.0, 2.0, 0.001)])
def test_discretisation_matches_eigen_decomposition(wn, zeta, dt):
    A = np.array([[0.0, 1.0], [-wn * wn, -2 * zeta * wn]])
    lam, V = np.linalg.eig(A)
    Phi = (V @ np.diag(np.exp(lam * dt)) @ np.linalg.inv(V)).real
    Gam = (np.linalg.solve(A, Phi - np.eye(2)) @ np.array([0.0, wn * wn]))
    phi, gam = discretise_second_order(wn, zeta, dt)
    np.testing.assert_allclose(np.asarray(phi), Phi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(gam), Gam, rtol=1e-9, atol=1e-12)


@SET
@given(unit_quats(), unit_quats())
def test_command_filter_converges_to_a_constant_command(qa, qb):
    f = QuaternionCommandFilter(50.0, 1.0, 1.0 / 200)
    q, qd, wc = f.step(qa)
    np.testing.assert_allclose(q, qa, atol=1e-15)
    assert qd == (0.0, 0.0, 0.0, 0.0)
    for _ in range(300):                 # 1.5 s = 75 time constants of wn = 50
        q, qd, wc = f.step(qb)
    sign = 1.0 if np.dot(q, qb) >= 0 else -1.0
    np.testing.assert_allclose(np.asarray(q) * sign, qb, atol=1e-9)
    np.testing.assert_allclose(wc, (0.0, 0.0, 0.0), atol=1e-8)


@SET
@given(st.lists(unit_quats(), min_size=2, max_size=30), st.floats(5.0, 100.0), st.floats(0.3, 2.0))
def test_command_filter_output_is_unit_and_rate_is_tangent(cmds, wn, zeta):
    f = QuaternionCommandFilter(wn, zeta, 1.0 / 200)
    for c in cmds:
        q, qd, wc = f.step(c)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
        assert abs(np.dot(q, qd)) < 1e-9 * (1 + np.linalg.norm(qd))
        np.testing.assert_allclose(wc, Q.body_rate_from_quat_rate(q, qd), atol=0)


@settings(max_examples=60, deadline=None)
@given(unit_quats(), st.tuples(*[st.floats(-2.0, 2.0)] * 3))
def test_command_filter_rate_of_a_constant_rate_rotation_converges_to_that_rate(q0, w):
    wn, dt = 50.0, 1.0 / 200
    f = QuaternionCommandFilter(wn, 1.0, dt)
    cmds = rotating_commands(q0, w, 300)
    for c in cmds:
        q, qd, wc = f.step(c)
    # sampled at the ZOH jumps, the staircase input's ripple biases x' by O((wn dt)^2 / 8) relative
    np.testing.assert_allclose(wc, w, atol=1.5 * (wn * dt) ** 2 / 8 * np.linalg.norm(w) + 1e-6)
    # and the filtered attitude is the command delayed by about 2 zeta / wn + dt/2 = 0.0425 s (8.5 samples)
    err = Q.error_quaternion(cmds[-1 - 9], q)
    assert np.linalg.norm(err[1:]) < 0.01 * np.linalg.norm(w) + 1e-9
