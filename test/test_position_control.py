# SPDX-License-Identifier: Apache-2.0
"""Position loop: force command (11), estimator wiring (12)-(14), thrust (15), extraction (17), Proposition 1, (19)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vtolft_ros.core import quaternion as Q
from vtolft_ros.core.estimator import DynamicsEstimator3
from vtolft_ros.core.params import PositionGains, VehicleParams
from vtolft_ros.core.position_control import ProposedPositionController, extract_attitude

SET = settings(max_examples=200, deadline=None)
G = 9.81

big = st.floats(-100.0, 100.0)
vec = st.tuples(big, big, big)


def F_np(x, a, b):
    """The smooth saturation written independently (vectorised)."""
    x = np.asarray(x, float)
    up = a + b * (1 - np.exp(-(np.maximum(x, a) - a) / b))
    dn = -a - b * (1 - np.exp((np.minimum(x, -a) + a) / b))
    return np.where(x > a, up, np.where(x < -a, dn, x))


@st.composite
def admissible(draw):
    """Gains satisfying Proposition 1 for some a0_bar, a reference with |p0''| <= a0_bar, any state."""
    u_bar = draw(st.floats(0.1, 6.0))
    du = draw(st.floats(0.01, 1.0))
    a0_bar = draw(st.floats(0.0, 1.0)) * (G - u_bar - du - 0.05)
    bound = (G - a0_bar - u_bar - du) / 2
    k2z = draw(st.floats(0.01, 0.99)) * bound
    k2 = (draw(st.floats(0.01, 5.0)), draw(st.floats(0.01, 5.0)), k2z)
    k1 = tuple(draw(st.floats(0.05, 10.0)) for _ in range(3))
    direction = np.array(draw(st.tuples(*[st.floats(-1, 1)] * 3)))
    n = np.linalg.norm(direction)
    p0dd = tuple(direction / n * a0_bar * draw(st.floats(0, 1))) if n > 1e-6 else (0.0, 0.0, 0.0)
    alpha = draw(st.floats(0.05, 5.0))
    yx = draw(st.tuples(*[st.floats(-1e3, 1e3)] * 3))
    yf = draw(st.tuples(*[st.floats(-1e3, 1e3)] * 3))
    return dict(u_bar=u_bar, du=du, a0_bar=a0_bar, k1=k1, k2=k2, p0dd=p0dd, alpha=alpha, yx=yx, yf=yf,
                p=draw(vec), v=draw(vec), p0=draw(vec), p0d=draw(vec), mass=draw(st.floats(0.1, 10.0)))


def controller(case, estimator=True):
    veh = VehicleParams(mass=case["mass"], gravity=G)
    gains = PositionGains(k1=case["k1"], k2=case["k2"], alpha_p=case["alpha"], u_bar=case["u_bar"],
                          delta_u_bar=case["du"], rate_hz=120.0)
    est = DynamicsEstimator3(case["alpha"], 1.0 / 120) if estimator else None
    if est is not None:
        est.yx, est.yf = tuple(case["yx"]), tuple(case["yf"])
    return ProposedPositionController(veh, gains, est), est


# ----------------------------------------------------------------------------------------------
# extraction (17)

@st.composite
def forces(draw):
    u = draw(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20)))
    n = math.sqrt(sum(x * x for x in u))
    assume(n > 1e-3)
    assume(1 + u[2] / n > 1e-6)   # not (anti)parallel to -e3: outside the singular set Z of (17)
    return u


@SET
@given(forces())
def test_extraction_aligns_body_z_with_force_and_has_no_twist(u0):
    qc, singular = extract_attitude(u0)
    assert not singular
    n = np.linalg.norm(u0)
    # (17) loses precision as u0 approaches -e3 (cancellation in 1 + u0z/|u0|); Proposition 1 keeps u0z > 0
    c = (1 + u0[2] / n) / 2
    tol = 1e-14 / c + 1e-14
    assert np.linalg.norm(qc) == pytest.approx(1.0, abs=tol)
    np.testing.assert_allclose(Q.body_z(qc), np.asarray(u0) / n, atol=10 * tol)
    np.testing.assert_allclose(np.asarray(Q.rotation_matrix(qc))[:, 2], np.asarray(u0) / n, atol=10 * tol)
    if u0[2] > 0:
        assert np.linalg.norm(qc) == pytest.approx(1.0, abs=1e-14)
    assert qc[3] == 0.0            # no rotation component about e3
    assert qc[0] > 0.0


@SET
@given(forces())
def test_extraction_is_the_minimal_rotation_from_e3_to_the_force_direction(u0):
    """q_c = rotation about e3 x n by angle acos(n_z) (axis-angle, written independently)."""
    n = np.asarray(u0) / np.linalg.norm(u0)
    axis = np.cross([0.0, 0.0, 1.0], n)
    s = np.linalg.norm(axis)
    ang = math.atan2(s, n[2])
    expect = np.array([1.0, 0, 0, 0]) if s < 1e-15 else \
        np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * axis / s])
    np.testing.assert_allclose(extract_attitude(u0)[0], expect, atol=1e-7)


@SET
@given(st.floats(-20, 20), st.floats(0.01, 20), st.booleans())
def test_extraction_in_a_coordinate_plane_has_zero_yaw_angle(h, uz, in_xz):
    """Tilt < 90 deg in the x-z or y-z plane: the Z-Y-X yaw of q_c is exactly 0.

    (For a tilt about a diagonal axis, the zero-twist q_c of (17) has a small non-zero Z-Y-X yaw,
    second order in the tilt; "zero yaw" in (17) means q_c3 = 0, see the test above.)
    """
    u0 = (h, 0.0, uz) if in_xz else (0.0, h, uz)
    qc, _ = extract_attitude(u0)
    roll, pitch, yaw = Q.to_euler(qc)
    assert yaw == pytest.approx(0.0, abs=1e-12)
    assert Q.tilt_angle(qc) == pytest.approx(math.atan2(abs(h), uz), abs=1e-7)


def test_extraction_singular_set_Z():
    for u0 in [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, -1e-9)]:
        qc, singular = extract_attitude(u0)
        assert singular
        assert qc == (1.0, 0.0, 0.0, 0.0)
    assert not extract_attitude((0.0, 0.0, 1e-9))[1]
    assert not extract_attitude((1e-3, 0.0, -1.0))[1]   # just outside Z: still well defined (tilt ~ 180 deg)
    qc, _ = extract_attitude((1e-3, 0.0, -1.0))
    np.testing.assert_allclose(Q.body_z(qc), np.array([1e-3, 0, -1]) / math.hypot(1e-3, 1), atol=1e-6)


# ----------------------------------------------------------------------------------------------
# force command (11), estimator (12)-(14), thrust (15)

@SET
@given(admissible())
def test_force_command_matches_eq11(case):
    ctl, est = controller(case)
    p, v, p0, p0d, p0dd = (np.asarray(case[k], float) for k in ("p", "v", "p0", "p0d", "p0dd"))
    pe, ve = p - p0, v - p0d
    K1, K2 = np.diag(case["k1"]), np.diag(case["k2"])
    z = ve + K1 @ pe
    # (12) with the discrete 1/alpha = (1 - exp(-dt/alpha))/dt of the exact discretisation
    c = (1 - math.exp(-(1 / 120) / case["alpha"])) * 120
    uh = (ve - np.asarray(case["yx"])) * c + np.asarray(case["yf"])
    e3 = np.array([0.0, 0.0, 1.0])
    u0 = G * e3 + p0dd - K2 @ z / math.sqrt(1 + z @ z) - K2 @ ve / math.sqrt(1 + ve @ ve) \
        - F_np(uh, case["u_bar"], case["du"])                                          # (11)
    out = ctl.step(*(case[k] for k in ("p", "v", "p0", "p0d", "p0dd")))
    np.testing.assert_allclose(out.u0, u0, atol=1e-9)
    np.testing.assert_allclose(out.u_hat, uh, rtol=1e-12, atol=1e-9)
    assert out.thrust == pytest.approx(case["mass"] * np.linalg.norm(u0), rel=1e-12)   # (15)
    np.testing.assert_allclose(out.q_c, extract_attitude(out.u0)[0], atol=0)
    # the filters (13), (14) then take in v~ and g e3 + p0'' - u0
    beta = 1 - math.exp(-(1 / 120) / case["alpha"])
    np.testing.assert_allclose(est.yx, np.asarray(case["yx"]) + beta * (ve - np.asarray(case["yx"])),
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(est.yf, np.asarray(case["yf"]) + beta * (G * e3 + p0dd - u0 - np.asarray(case["yf"])),
                               rtol=1e-12, atol=1e-8)


@SET
@given(admissible())
def test_proposition1_u0z_positive_and_thrust_bounded_by_eq19(case):
    ctl, _ = controller(case)
    out = ctl.step(*(case[k] for k in ("p", "v", "p0", "p0d", "p0dd")))
    u0z = out.u0[2]
    lower = G - case["a0_bar"] - case["u_bar"] - case["du"] - 2 * case["k2"][2]          # (18)
    assert lower > 0
    assert u0z >= lower - 1e-12
    assert u0z > 0
    assert not out.singular
    # (19), with a_bar read as a0_bar (PAPER_NOTES)
    T_bar = case["mass"] * (G + math.sqrt(3) * (case["a0_bar"] + case["u_bar"] + case["du"] + 2 * max(case["k2"])))
    assert out.thrust <= T_bar * (1 + 1e-12)
    # each component of u0 - g e3 - p0'' is bounded by 2 kappa_2i + u_bar + du (the bounded terms of (11))
    dev = np.asarray(out.u0) - np.array([0, 0, G]) - np.asarray(case["p0dd"])
    assert np.all(np.abs(dev) <= 2 * np.asarray(case["k2"]) + case["u_bar"] + case["du"] + 1e-9)


def test_proposition1_bound_is_tight_without_it():
    """Violating Proposition 1 can make u0z <= 0: huge error in z, saturated estimate, max downward p0''."""
    case = dict(u_bar=4.0, du=0.1, a0_bar=0.2, k1=(1.0, 1.0, 1.0), k2=(0.8, 0.8, 3.0), p0dd=(0.0, 0.0, -0.2),
                alpha=0.25, yx=(0.0, 0.0, -1e3), yf=(0.0, 0.0, 1e3), p=(0.0, 0.0, 1e3), v=(0.0, 0.0, 1e3),
                p0=(0.0, 0.0, 0.0), p0d=(0.0, 0.0, 0.0), mass=1.0)
    assert case["k2"][2] > (G - 0.2 - 4.0 - 0.1) / 2
    ctl, _ = controller(case)
    out = ctl.step(*(case[k] for k in ("p", "v", "p0", "p0d", "p0dd")))
    assert out.u0[2] < 0


@SET
@given(vec, vec, st.floats(0.1, 10.0), st.booleans())
def test_hover_equilibrium(p0, p0d, mass, with_est):
    """p = p0, v = p0', p0'' = 0, zero estimator: u0 = g e3, T0 = m g, level q_c; and it stays there."""
    case = dict(u_bar=4.0, du=0.1, k1=(0.8, 0.8, 0.8), k2=(0.8, 0.8, 0.8), alpha=0.25, yx=(0, 0, 0),
                yf=(0, 0, 0), mass=mass)
    ctl, _ = controller(case, estimator=with_est)
    for _ in range(5):
        out = ctl.step(p0, p0d, p0, p0d, (0.0, 0.0, 0.0))
        assert out.u0 == (0.0, 0.0, G)
        assert out.thrust == pytest.approx(mass * G, rel=1e-15)
        assert out.q_c == (1.0, 0.0, 0.0, 0.0)
        assert out.u_hat == (0.0, 0.0, 0.0)


@SET
@given(admissible())
def test_nonsingular_baseline_is_eq11_without_the_estimate(case):
    ctl, _ = controller(case, estimator=False)
    out = ctl.step(*(case[k] for k in ("p", "v", "p0", "p0d", "p0dd")))
    p, v, p0, p0d, p0dd = (np.asarray(case[k], float) for k in ("p", "v", "p0", "p0d", "p0dd"))
    pe, ve = p - p0, v - p0d
    z = ve + np.asarray(case["k1"]) * pe
    K2 = np.asarray(case["k2"])
    u0 = np.array([0, 0, G]) + p0dd - K2 * z / math.sqrt(1 + z @ z) - K2 * ve / math.sqrt(1 + ve @ ve)
    np.testing.assert_allclose(out.u0, u0, atol=1e-9)
    assert out.u_hat == (0.0, 0.0, 0.0)


@SET
@given(st.tuples(*[st.floats(-5, 5)] * 3), st.floats(0.1, 2.0))
def test_feedback_points_against_the_error(pe, k):
    """At rest, a position error p - p0 produces a force command component opposing it (K1, K2 > 0)."""
    assume(max(abs(x) for x in pe) > 1e-3)
    case = dict(u_bar=4.0, du=0.1, k1=(k, k, k), k2=(k, k, k), alpha=0.25, yx=(0, 0, 0), yf=(0, 0, 0), mass=1.0)
    ctl, _ = controller(case, estimator=False)
    out = ctl.step(pe, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    dev = np.asarray(out.u0) - np.array([0, 0, G])
    for i in range(3):
        if abs(pe[i]) > 1e-9:
            assert dev[i] * pe[i] < 0
