# SPDX-License-Identifier: Apache-2.0
"""Rotor mixer of Remark 1: forward map, exact inverse, per-rotor saturation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core.mixer import Mixer, saturate, thrusts_from_wrench, wrench_from_thrusts
from vtolft_ros.core.params import VehicleParams

SET = settings(max_examples=200, deadline=None)
L, C, FMAX = 0.225, 0.083, 5.4

thr = st.floats(-10.0, 10.0)
four = st.tuples(thr, thr, thr, thr)
geom = st.tuples(st.floats(0.05, 2.0), st.floats(0.005, 0.5))


def remark1(f, l, c):
    """Remark 1 with f_i = k_w w_i^2: T0 = sum f, tau0 = [l (f4 - f2), l (f1 - f3), C sum (-1)^(i+1) f_i]."""
    f1, f2, f3, f4 = f
    return f1 + f2 + f3 + f4, np.array([l * (f4 - f2), l * (f1 - f3), c * sum((-1) ** i * fi for i, fi in enumerate(f))])


@SET
@given(four, geom)
def test_forward_map_is_remark1(f, g):
    l, c = g
    T, tau = wrench_from_thrusts(f, l, c)
    T_ref, tau_ref = remark1(f, l, c)
    assert T == pytest.approx(T_ref, abs=1e-12)
    np.testing.assert_allclose(tau, tau_ref, atol=1e-12)


@SET
@given(four)
def test_forward_map_is_the_rigid_body_moment_of_the_documented_rotor_layout(f):
    """Rotors 1..4 on the body -x, -y, +x, +y arms, thrust along body +z; 1 and 3 give +C f yaw reaction."""
    pos = np.array([[-L, 0, 0], [0, -L, 0], [L, 0, 0], [0, L, 0]])
    spin = np.array([1.0, -1.0, 1.0, -1.0])
    tau = sum(np.cross(pos[i], [0.0, 0.0, f[i]]) for i in range(4)) + np.array([0, 0, C * spin @ np.asarray(f)])
    np.testing.assert_allclose(wrench_from_thrusts(f, L, C)[1], tau, atol=1e-12)


@SET
@given(four, geom)
def test_inverse_round_trip_thrusts(f, g):
    l, c = g
    T, tau = wrench_from_thrusts(f, l, c)
    np.testing.assert_allclose(thrusts_from_wrench(T, tau, l, c), f, atol=1e-9)


@SET
@given(st.floats(-50, 50), st.tuples(*[st.floats(-5, 5)] * 3), geom)
def test_inverse_round_trip_wrench_and_matches_linear_solve(T, tau, g):
    l, c = g
    f = thrusts_from_wrench(T, tau, l, c)
    T2, tau2 = wrench_from_thrusts(f, l, c)
    assert T2 == pytest.approx(T, abs=1e-9)
    np.testing.assert_allclose(tau2, tau, atol=1e-9)
    A = np.array([[1, 1, 1, 1], [0, -l, 0, l], [l, 0, -l, 0], [c, -c, c, -c]], float)
    np.testing.assert_allclose(f, np.linalg.solve(A, [T, *tau]), atol=1e-8)


@SET
@given(four, st.floats(0.1, 20.0))
def test_saturation_clips_to_0_fmax_and_is_idempotent(f, fmax):
    s = saturate(f, fmax)
    for fi, si in zip(f, s):
        assert 0.0 <= si <= fmax
        assert si == min(max(fi, 0.0), fmax)
    assert saturate(s, fmax) == s


@SET
@given(st.floats(0.0, 4 * FMAX), st.tuples(*[st.floats(-1, 1)] * 3))
def test_mixer_is_the_exact_inverse_then_saturation(T, tau):
    m = Mixer(L, C, FMAX)
    out = m.mix(T, tau)
    raw = thrusts_from_wrench(T, tau, L, C)
    assert out == saturate(raw, FMAX)
    if all(0.0 <= r <= FMAX for r in raw):
        T2, tau2 = wrench_from_thrusts(out, L, C)
        assert T2 == pytest.approx(T, abs=1e-12)
        np.testing.assert_allclose(tau2, tau, atol=1e-12)


@pytest.mark.parametrize("mass", [0.5, 1.045, 2.0])
def test_hover_wrench_gives_equal_thrusts_mg_over_4(mass):
    v = VehicleParams(mass=mass)
    f = Mixer(v.arm_length, v.yaw_moment_coeff, v.rotor_thrust_max).mix(mass * v.gravity, (0.0, 0.0, 0.0))
    assert f == pytest.approx((mass * v.gravity / 4,) * 4, abs=1e-15)


def test_pure_torques_use_the_expected_rotor_pairs():
    m = Mixer(L, C, FMAX)
    base = 10.0
    f = m.mix(base, (0.1, 0.0, 0.0))     # +roll: rotor 4 up, rotor 2 down
    assert f[3] > base / 4 > f[1] and f[0] == f[2] == base / 4
    f = m.mix(base, (0.0, 0.1, 0.0))     # +pitch: rotor 1 up, rotor 3 down
    assert f[0] > base / 4 > f[2] and f[1] == f[3] == base / 4
    f = m.mix(base, (0.0, 0.0, 0.05))    # +yaw: rotors 1 and 3 up
    assert f[0] == f[2] > base / 4 > f[1] == f[3]
