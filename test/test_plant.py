# SPDX-License-Identifier: Apache-2.0
"""The RK4 plant of eqs. (1)-(6): faults, conservation laws, equilibria, ground contact, convergence order, drag."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core import quaternion as Q
from vtolft_ros.core.params import PlantParams, VehicleParams
from vtolft_ros.core.plant import Plant, initial_state

VEH = VehicleParams()
VEH_ASYM = VehicleParams(inertia=(0.0064, 0.0081, 0.0128))
G = VEH.gravity


def plant(state, vehicle=VEH, **kw):
    kw.setdefault("motor_time_constant", 0.0)
    return Plant(vehicle, PlantParams(**kw), state)


def R_of(q):
    return np.asarray(Q.rotation_matrix(q), float)


# ----------------------------------------------------------------------------------------------
# faults (6)

@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-2.0, 8.0)] * 4), st.tuples(*[st.floats(0.0, 0.999)] * 4))
def test_fault_scales_each_rotor_thrust_by_one_minus_v(cmd, fault):
    pl = plant(initial_state(position=(0, 0, 5)), ground=False)
    pl.step(cmd, fault, (0.0, 0.0, 0.0))
    for c, v, f in zip(cmd, fault, pl.thrust_actual):
        sat = min(max(c, 0.0), VEH.rotor_thrust_max)
        assert f == pytest.approx((1.0 - v) * sat, rel=1e-15, abs=0)


def test_fault_changes_the_motion_by_the_lost_thrust():
    """One rotor at 30 % loss: the vertical acceleration drops by 0.3 f / m and a torque appears."""
    f = VEH.mass * G / 4
    a = plant(initial_state(position=(0, 0, 5)), ground=False, drag_coefficient=0.0, rate_hz=6000.0)
    b = plant(initial_state(position=(0, 0, 5)), ground=False, drag_coefficient=0.0, rate_hz=6000.0)
    a.step((f,) * 4, (0.0,) * 4, (0, 0, 0))
    b.step((f,) * 4, (0.3, 0.0, 0.0, 0.0), (0, 0, 0))
    dt = 1 / 6000
    assert (a.state.v[2] - b.state.v[2]) / dt == pytest.approx(0.3 * f / VEH.mass, rel=1e-6)
    # rotor 1 (-x arm) lost thrust: tau_y = l (f1 - f3) < 0, and a yaw reaction -C 0.3 f
    wy = b.state.w[1] / dt * VEH.inertia[1]
    wz = b.state.w[2] / dt * VEH.inertia[2]
    assert wy == pytest.approx(-VEH.arm_length * 0.3 * f, rel=1e-6)
    assert wz == pytest.approx(-VEH.yaw_moment_coeff * 0.3 * f, rel=1e-6)


# ----------------------------------------------------------------------------------------------
# conservation laws of the torque-free rigid body

@pytest.mark.parametrize("w0", [(3.0, -2.0, 5.0), (0.5, 6.0, -1.0), (8.0, 0.2, 0.3)])
def test_torque_free_body_conserves_world_angular_momentum_energy_and_norm(w0):
    pl = plant(initial_state(position=(0, 0, 1000), euler=(0.3, -0.4, 1.0), rates=w0), vehicle=VEH_ASYM,
               ground=False, drag_coefficient=0.0)
    J = np.diag(VEH_ASYM.inertia)

    def invariants(s):
        w = np.asarray(s.w)
        return R_of(s.q) @ J @ w, 0.5 * w @ J @ w

    h0, e0 = invariants(pl.state)
    for _ in range(6000):                      # 10 s at 600 Hz
        s = pl.step((0.0,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
    h, e = invariants(s)
    np.testing.assert_allclose(h, h0, atol=1e-9 * np.linalg.norm(h0))
    assert e == pytest.approx(e0, rel=1e-9)
    assert np.linalg.norm(s.q) == pytest.approx(1.0, abs=1e-11)
    # the body rate itself does change (precession): the test is not vacuous
    assert np.linalg.norm(np.asarray(s.w) - np.asarray(w0)) > 1e-3


def test_quaternion_stays_unit_at_high_rates():
    pl = plant(initial_state(position=(0, 0, 1000), rates=(30.0, 20.0, 10.0)), vehicle=VEH_ASYM, ground=False,
               drag_coefficient=0.0)
    for _ in range(6000):
        s = pl.step((0.0,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
        assert abs(math.sqrt(sum(x * x for x in s.q)) - 1.0) < 1e-12


# ----------------------------------------------------------------------------------------------
# equilibria and free fall

@settings(max_examples=10, deadline=None)
@given(st.floats(-math.pi, math.pi))
def test_hover_is_an_equilibrium(yaw):
    p0 = (0.3, -0.7, 1.0)
    pl = plant(initial_state(position=p0, euler=(0.0, 0.0, yaw)))
    q0 = pl.state.q
    f = VEH.mass * G / 4
    for _ in range(1200):
        s = pl.step((f,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(s.p, p0, atol=1e-9)
    np.testing.assert_allclose(s.v, (0, 0, 0), atol=1e-9)
    np.testing.assert_allclose(s.q, q0, atol=1e-12)
    np.testing.assert_allclose(s.w, (0, 0, 0), atol=1e-12)
    assert pl.crashed is None


def test_free_fall_follows_z0_minus_half_g_t_squared():
    pl = plant(initial_state(position=(1.0, 2.0, 10.0)), drag_coefficient=0.0)
    dt = pl.dt
    for k in range(1, 721):                    # 1.2 s: z = 2.94 m, still above the ground
        s = pl.step((0.0,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
        t = k * dt
        assert s.p[2] == pytest.approx(10.0 - G * t * t / 2, abs=1e-9)
        assert s.v[2] == pytest.approx(-G * t, abs=1e-9)
    assert s.p[:2] == (1.0, 2.0)


def test_free_fall_impact_is_a_crash_and_the_vehicle_stops_at_the_ground():
    pl = plant(initial_state(position=(0.0, 0.0, 5.0)), drag_coefficient=0.0)
    for _ in range(1200):
        s = pl.step((0.0,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
    assert s.p[2] == 0.0
    assert s.v == (0.0, 0.0, 0.0)
    assert pl.crashed is not None and "impact" in pl.crashed


def test_gentle_landing_is_not_a_crash():
    """Descending at 1 m/s (< crash_speed = 2 m/s) with hover thrust: touches down, stops, no crash."""
    pl = plant(initial_state(position=(0.0, 0.0, 0.5), velocity=(0.0, 0.0, -1.0)), drag_coefficient=0.0)
    f = VEH.mass * G / 4
    for _ in range(600):
        s = pl.step((f,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
    assert s.p[2] == 0.0 and s.v == (0.0, 0.0, 0.0)
    assert pl.crashed is None


@pytest.mark.parametrize("thrust_frac", [0.0, 0.5, 0.99])
def test_resting_on_the_ground_below_hover_thrust_does_not_sink_or_slide(thrust_frac):
    pl = plant(initial_state(position=(0.2, 0.1, 0.0)))
    f = thrust_frac * VEH.mass * G / 4
    for _ in range(600):
        s = pl.step((f,) * 4, (0.0,) * 4, (3.0, 0.0, 0.0))      # with a 3 m/s wind blowing
    assert s.p == (0.2, 0.1, 0.0)
    assert s.v == (0.0, 0.0, 0.0)
    assert pl.crashed is None


def test_takeoff_above_hover_thrust_leaves_the_ground():
    pl = plant(initial_state(position=(0.0, 0.0, 0.0)), drag_coefficient=0.0)
    f = 1.2 * VEH.mass * G / 4
    for _ in range(600):
        s = pl.step((f,) * 4, (0.0,) * 4, (0.0, 0.0, 0.0))
    # a = 0.2 g, t = 1 s (the first stage of the first step sees the ground)
    assert s.p[2] == pytest.approx(0.2 * G / 2, rel=1e-2)
    assert pl.crashed is None


# ----------------------------------------------------------------------------------------------
# integrator order

def _rotating_run(rate, T=0.5):
    pl = plant(initial_state(position=(0, 0, 5), euler=(0.3, -0.2, 0.5), velocity=(1, -2, 0.5), rates=(4, -3, 6)),
               vehicle=VEH_ASYM, rate_hz=rate, ground=False, drag_coefficient=0.05,
               torque_disturbance=(0.001, -0.002, 0.0005))
    for _ in range(int(round(T * rate))):
        pl.step((3.0, 2.0, 2.5, 2.8), (0.1, 0.0, 0.2, 0.0), (2.0, -1.0, 0.3))
    return np.asarray(pl.state)


def test_rk4_is_fourth_order():
    ref = _rotating_run(38400.0)
    errs = [np.abs(_rotating_run(r) - ref).max() for r in (600.0, 1200.0, 2400.0)]
    assert errs[0] > 1e-11                      # well above rounding, so the ratios mean something
    for a, b in zip(errs, errs[1:]):
        assert 12.0 < a / b < 20.0              # 2^4 = 16


# ----------------------------------------------------------------------------------------------
# drag and the lumped disturbances of the paper

@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-10, 10)] * 3), st.tuples(*[st.floats(-10, 10)] * 3), st.floats(0.0, 1.0))
def test_drag_is_air_relative_quadratic(v, wind, cd):
    pl = plant(initial_state(position=(0, 0, 5), velocity=v), ground=False, drag_coefficient=cd)
    pl.step((0.0,) * 4, (0.0,) * 4, wind)
    rel = np.asarray(v) - np.asarray(wind)
    d_t = -cd * rel * np.linalg.norm(rel)
    np.testing.assert_allclose(pl.disturbance_force, d_t / VEH.mass, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(0.0, 5.4)] * 4), st.tuples(*[st.floats(0.0, 0.9)] * 4),
       st.tuples(*[st.floats(-0.5, 0.5)] * 3), st.tuples(*[st.floats(-3, 3)] * 3),
       st.tuples(*[st.floats(-3, 3)] * 3))
def test_lumped_disturbances_are_the_papers_terms(f, v, euler, vel, wind):
    """u_u = d_t/m - T_f R e3/m and d_tau - tau_f with T_f, tau_f of Remark 1 (the fault part of the wrench)."""
    dtau = (0.01, -0.02, 0.005)
    pl = plant(initial_state(position=(0, 0, 5), euler=euler, velocity=vel), ground=False, drag_coefficient=0.1,
               torque_disturbance=dtau)
    q = pl.state.q
    pl.step(f, v, wind)
    f, v = np.asarray(f), np.asarray(v)
    l, C, m = VEH.arm_length, VEH.yaw_moment_coeff, VEH.mass
    T_f = np.sum(v * f)
    tau_f = np.array([l * (v[3] * f[3] - v[1] * f[1]), l * (v[0] * f[0] - v[2] * f[2]),
                      C * (v[0] * f[0] - v[1] * f[1] + v[2] * f[2] - v[3] * f[3])])
    rel = np.asarray(vel) - np.asarray(wind)
    d_t = -0.1 * rel * np.linalg.norm(rel)
    np.testing.assert_allclose(pl.disturbance_force, d_t / m - T_f * R_of(q)[:, 2] / m, atol=1e-12)
    np.testing.assert_allclose(pl.disturbance_torque, np.asarray(dtau) - tau_f, atol=1e-12)


@pytest.mark.parametrize("fault", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.35, 0.0), (0.3, 0.15, 0.0, 0.2)])
def test_motion_is_nominal_wrench_plus_lumped_disturbances(fault):
    """v' = -g e3 + T0 R e3/m + u_u and J w' = -w x Jw + tau0 + (d_tau - tau_f), with T0, tau0 fault-free (6)."""
    rate = 60000.0
    dt = 1 / rate
    f = (3.0, 2.0, 2.5, 2.8)
    pl = plant(initial_state(position=(0, 0, 5), euler=(0.2, -0.1, 0.3), velocity=(1.0, -0.5, 0.2),
                             rates=(0.5, -0.3, 0.2)), vehicle=VEH_ASYM, rate_hz=rate, ground=False,
               drag_coefficient=0.1, torque_disturbance=(0.01, 0.0, -0.01))
    s0 = pl.state
    s1 = pl.step(f, fault, (2.0, 0.0, 0.0))
    T0 = sum(f)
    l, C = VEH_ASYM.arm_length, VEH_ASYM.yaw_moment_coeff
    tau0 = np.array([l * (f[3] - f[1]), l * (f[0] - f[2]), C * (f[0] - f[1] + f[2] - f[3])])
    a = -G * np.array([0, 0, 1.0]) + T0 * R_of(s0.q)[:, 2] / VEH_ASYM.mass + np.asarray(pl.disturbance_force)
    np.testing.assert_allclose((np.asarray(s1.v) - s0.v) / dt, a, atol=2e-3)
    J = np.asarray(VEH_ASYM.inertia)
    w = np.asarray(s0.w)
    wd = (-np.cross(w, J * w) + tau0 + np.asarray(pl.disturbance_torque)) / J
    np.testing.assert_allclose((np.asarray(s1.w) - w) / dt, wd, rtol=1e-3, atol=1e-2)


def test_motor_lag_is_an_exact_first_order_filter():
    tau_m = 0.02
    pl = plant(initial_state(position=(0, 0, 5)), ground=False, motor_time_constant=tau_m)
    for k in range(1, 31):
        pl.step((4.0, 4.0, 4.0, 4.0), (0.5, 0.0, 0.0, 0.0), (0, 0, 0))
        expect = 4.0 * (1 - math.exp(-k * pl.dt / tau_m))
        assert pl.thrust_actual[1] == pytest.approx(expect, rel=1e-12)
        assert pl.thrust_actual[0] == pytest.approx(0.5 * expect, rel=1e-12)
