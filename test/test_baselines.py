# SPDX-License-Identifier: Apache-2.0
"""The baselines the paper compares against: nonsingular (no estimator), observer, PID (PX4-style cascade).

Each stabilises hover and tracks the fault-free experiment circle; the observer with L = 1/alpha is the
dynamics estimator (closed loop); the PID's unit conversion and its limits; the batched simulator equals
the scalar core.
"""

import dataclasses
import math

import numpy as np
import pytest

from vtolft_ros.core.batch import simulate_batch
from vtolft_ros.core.controllers import make_attitude_controller, make_position_controller
from vtolft_ros.core.mixer import wrench_from_thrusts
from vtolft_ros.core.params import Params, PidGains, VehicleParams, replace
from vtolft_ros.core.pid import PidAttitudeController, PidPositionController, conversion, si_gains
from vtolft_ros.core.quaternion import from_euler, tilt_angle
from vtolft_ros.core.scenario import load_preset, load_scenario
from vtolft_ros.core.schedule import Schedule, validate_fault
from vtolft_ros.core.simulation import simulate

BASELINES = ("nonsingular", "observer", "pid")


def _err(res):
    return res.pos["t"], np.linalg.norm(res.pos["p"] - res.pos["p0"], axis=1)


def _no_faults(sc):
    return dataclasses.replace(sc, fault_schedule=Schedule([], (0, 0, 0, 0), validate_fault, "no faults"))


# ------------------------------------------------------------------------------------------------
# closed loop

@pytest.mark.parametrize("controller", BASELINES + ("proposed",))
def test_baseline_stabilises_hover(controller):
    """Take off to 1 m and hold: |e| < 3 cm over the last 10 s of 40 s (the working experiment preset's
    vertical loop is lightly damped, zeta = 0.19, so the estimator-free baselines settle slowly)."""
    res = simulate(load_scenario("hover"), controller=controller, duration=40.0)
    assert not res.crashed, res.crash_reason
    t, e = _err(res)
    assert e[t >= 30.0].max() < 0.03
    assert abs(res.pos["p"][-1][2] - 1.0) < 0.03
    if controller in ("pid", "proposed"):
        assert e[t >= 10.0].max() < 0.03


@pytest.mark.parametrize("controller", BASELINES + ("proposed",))
def test_baseline_tracks_the_fault_free_experiment_circle(controller):
    """case1 without its faults: the experiment circle (r = 0.5 m, 0.5 rad/s) is tracked to < 10 cm."""
    res = simulate(_no_faults(load_scenario("case1")), controller=controller, duration=40.0)
    assert not res.crashed, res.crash_reason
    t, e = _err(res)
    late = e[t >= 25.0]
    assert late.max() < 0.1
    assert np.sqrt(np.mean(late ** 2)) < 0.05
    # it really flew the circle: x and y span the diameter
    p = res.pos["p"][t >= 25.0]
    assert np.ptp(p[:, 0]) > 0.9 and np.ptp(p[:, 1]) > 0.9


def test_pid_loses_more_than_proposed_after_the_rotor1_fault():
    """Case III ex. 1 (v1 = 35 % at 20 s, 4 m/s wind): the PID's transient is larger than the proposed one's."""
    sc = load_scenario("case3-ex1")
    out = {}
    for c in ("pid", "proposed"):
        res = simulate(sc, controller=c, duration=26.0)
        t, e = _err(res)
        out[c] = e[(t >= 20.0) & (t < 26.0)].max()
    assert out["pid"] > 0.5 > out["proposed"]


def test_observer_with_L_one_over_alpha_equals_the_dynamics_estimator_closed_loop():
    """Closed loop in wind and turbulence through the 10 s fault (experiment preset): observer with
    l_p = 1/alpha_p, l_a = 1/alpha_a gives the proposed controller's trajectory to 1e-9."""
    sc = load_scenario("case2")
    p = sc.params
    prm = replace(p, observer={"l_p": 1.0 / p.position.alpha_p, "l_a": 1.0 / p.attitude.alpha_a})
    a = simulate(sc, controller="proposed", duration=14.0)
    b = simulate(sc, controller="observer", params=prm, duration=14.0)
    assert a.pos["p"].shape == b.pos["p"].shape
    np.testing.assert_allclose(b.pos["p"], a.pos["p"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(b.att["q"], a.att["q"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(b.pos["u_hat"], a.pos["u_hat"], atol=1e-7, rtol=0)
    # and the paper's gains (L_p = 0.6, L_a = 2) fly a visibly different trajectory
    # (here they touch the ground at 13.5 s: compare the common part)
    c = simulate(sc, controller="observer", duration=14.0)
    n = min(len(c.pos["p"]), len(a.pos["p"]))
    assert np.abs(c.pos["p"][:n] - a.pos["p"][:n]).max() > 1e-3


# ------------------------------------------------------------------------------------------------
# PID: conversion, equilibrium, limits

def test_pid_unit_conversion_is_the_vehicle_derived_one():
    v = VehicleParams()
    acc, tq, t_full = conversion(v, PidGains())
    assert t_full == pytest.approx(4 * 5.4)
    assert acc == pytest.approx(4 * 5.4 / 1.045)                      # 20.67 m/s^2 per unit thrust
    assert acc == pytest.approx(v.gravity / (v.mass * v.gravity / t_full))   # = g / hover thrust
    assert tq == pytest.approx((0.225 * 5.4, 0.225 * 5.4, 2 * 0.083 * 5.4))
    si = si_gains(v, PidGains())
    assert si["vel_p"] == pytest.approx((0.09 * acc, 0.09 * acc, 0.2 * acc))
    assert si["rate_p"][0] == pytest.approx(0.15 * 1.215)
    assert si["hover_thrust_normalised"] == pytest.approx(1.045 * 9.81 / 21.6)
    # an explicit scale overrides the derived one
    acc2, tq2, _ = conversion(v, dataclasses.replace(PidGains(), acc_scale=10.0, torque_scale=(1.0, 2.0, 0.0)))
    assert acc2 == 10.0 and tq2 == pytest.approx((1.0, 2.0, 2 * 0.083 * 5.4))


def test_pid_presets_carry_the_papers_gains():
    for name in ("paper-experiment", "paper-sim", "paper-experiment-printed"):
        g = load_preset(name).pid
        assert g.pos_p == (0.95, 0.95, 1.0) and g.vel_p == (0.09, 0.09, 0.2)
        assert g.vel_i == (0.02, 0.02, 0.05) and g.vel_d == (0.01, 0.01, 0.0)
        assert g.att_p == (7.0, 7.0, 7.0) and g.rate_p == (0.15,) * 3
        assert g.rate_i == (0.05,) * 3 and g.rate_d == (0.003,) * 3


def test_pid_hover_equilibrium_is_mg_over_four_per_rotor():
    prm = Params()
    pos = make_position_controller("pid", prm)
    att = make_attitude_controller("pid", prm)
    assert isinstance(pos, PidPositionController) and isinstance(att, PidAttitudeController)
    p0 = (0.0, 0.0, 1.0)
    out = pos.step(p0, (0.0, 0.0, 0.0), p0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    q_c, thrust, u0, u_hat, singular = out
    m, g = prm.vehicle.mass, prm.vehicle.gravity
    assert thrust == pytest.approx(m * g, rel=1e-12)
    assert q_c == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert u0 == pytest.approx((0.0, 0.0, g)) and u_hat == (0.0, 0.0, 0.0) and not singular
    cmd, tau, tau_hat, qcf, wsp = att.step((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q_c, thrust)
    assert cmd == pytest.approx((m * g / 4,) * 4, rel=1e-12)
    assert tau == pytest.approx((0.0, 0.0, 0.0)) and wsp == pytest.approx((0.0, 0.0, 0.0))


def test_pid_tilt_and_thrust_limits():
    prm = Params()
    pos = PidPositionController(prm.vehicle, prm.pid, 1.0 / 120)
    acc, _tq, t_full = conversion(prm.vehicle, prm.pid)
    # 20 m to the side: velocity setpoint limited, acceleration huge -> tilt at the limit, thrust <= T_full
    for _ in range(50):
        q_c, thrust, u0, u_hat, _ = pos.step((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (20.0, -5.0, 1.0), (0, 0, 0), (0, 0, 0))
        assert math.degrees(tilt_angle(q_c)) <= prm.pid.tilt_max_deg + 1e-9
        assert thrust <= t_full * prm.pid.thr_max + 1e-9
        assert all(abs(x) <= prm.vehicle.gravity + 1e-12 for x in u_hat)        # integrator bounded
    assert math.degrees(tilt_angle(q_c)) == pytest.approx(prm.pid.tilt_max_deg, abs=1e-6)
    # commanded far below: thrust floor thr_min
    pos.reset()
    _q, thrust, *_ = pos.step((0.0, 0.0, 50.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0))
    assert thrust == pytest.approx(prm.pid.thr_min * t_full / from_euler(0, 0, 0)[0], rel=1e-9)


def test_pid_rate_integrator_is_clamped_and_stops_in_saturation():
    prm = Params()
    att = PidAttitudeController(prm.vehicle, prm.pid, 1.0 / 200)
    q_tilted = from_euler(math.radians(30), 0.0, 0.0)
    for _ in range(4000):       # 20 s of a 30 deg roll error the vehicle never corrects
        att.step(q_tilted, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 10.0)
    assert max(abs(x) for x in att.rint) <= prm.pid.rate_i_limit + 1e-12
    # at hover thrust the roll command saturates rotors 2/4: the integrator must not have run away
    att.reset()
    for _ in range(4000):
        cmd, *_ = att.step(q_tilted, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 2.0)
    assert min(cmd) == 0.0 or max(cmd) == prm.vehicle.rotor_thrust_max
    assert abs(att.rint[0]) < prm.pid.rate_i_limit


def test_pid_torque_map_closes_through_the_mixer():
    """Small rate error: the commanded wrench is exactly reproduced by the mixer (no saturation)."""
    prm = Params()
    att = PidAttitudeController(prm.vehicle, prm.pid, 1.0 / 200)
    cmd, tau, *_ = att.step((1.0, 0.0, 0.0, 0.0), (0.1, -0.2, 0.05), (1.0, 0.0, 0.0, 0.0), 10.0)
    T, tau2 = wrench_from_thrusts(cmd, prm.vehicle.arm_length, prm.vehicle.yaw_moment_coeff)
    assert T == pytest.approx(10.0) and tau2 == pytest.approx(tau, abs=1e-12)
    assert tau[0] < 0 and tau[1] > 0 and tau[2] < 0          # opposes the rates


# ------------------------------------------------------------------------------------------------
# the batched simulator equals the scalar core

@pytest.mark.parametrize("controller", ("proposed", "nonsingular", "observer", "pid"))
def test_batch_equals_scalar_simulate(controller):
    """Three different vehicles in one batch (a step fault in wind and turbulence, hover, the figure-eight with
    its own fault) reproduce simulate() to 1e-9 (p at every position tick, EC)."""
    from vtolft_ros.studies.sweep import derived_scenario
    scs = [derived_scenario(load_scenario("case2"), "1+2", 0.3, 4.0, 3.0, 5, duration=6.0),
           dataclasses.replace(load_scenario("hover"), duration=6.0),
           derived_scenario(load_scenario("figure-eight"), "3", 0.25, 2.0, 2.0, 1, duration=6.0)]
    rows = simulate_batch(scs, controller, duration=6.0)
    for sc, row in zip(scs, rows):
        ref = simulate(sc, controller=controller)
        assert row["p"].shape == ref.pos["p"].shape
        np.testing.assert_allclose(row["p"], ref.pos["p"], atol=1e-9, rtol=0)
        np.testing.assert_allclose(row["p0"], ref.pos["p0"], atol=1e-12, rtol=0)
        assert row["crashed"] == ref.crashed
        assert row["ec_n"] == pytest.approx(ref.metrics["ec_n"], rel=1e-9)


def test_batch_row_gains_equal_separate_runs():
    """Per-row alpha_p and kappa4 (the preset study's batch) reproduce simulate() with each row's own preset."""
    from vtolft_ros.core.params import replace
    sc = dataclasses.replace(load_scenario("case2"), duration=4.0)
    gains = [(0.25, 1.0), (0.04, 2.0), (1.0, 0.5)]
    rows = simulate_batch([sc] * 3, "proposed", duration=4.0,
                          row_gains={"alpha_p": [g[0] for g in gains], "k4": [g[1] for g in gains]})
    finals = []
    for (ap, k4), row in zip(gains, rows):
        ref = simulate(sc, params=replace(sc.params, position={"alpha_p": ap}, attitude={"k4": k4}))
        np.testing.assert_allclose(row["p"], ref.pos["p"], atol=1e-9, rtol=0)
        assert row["ec_n"] == pytest.approx(ref.metrics["ec_n"], rel=1e-9)
        finals.append(row["p"][-1])
    assert np.abs(finals[0] - finals[1]).max() > 1e-4      # the gains do act
