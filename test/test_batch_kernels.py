# SPDX-License-Identifier: Apache-2.0
"""The batched kernels of core/batch.py equal the scalar core (the reference), kernel by kernel, over the option
matrix: every controller (proposed, observer, nonsingular, pid) and the plant and controller options (motor lag,
``ground: false``, a disturbance torque, drag, ``qr_inertia: false``, ``shortest_path: false``, the estimator flags,
the PID's acceleration feed-forward). Each row of a batch is compared with its own scalar object on the same
inputs: position law, attitude law, mixer, RK4, plant step, then a short closed loop; and the shared tick plan
(core/loop_schedule.py) against its definition."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from vtolft_ros.core import batch as B
from vtolft_ros.core.controllers import make_attitude_controller, make_position_controller
from vtolft_ros.core.loop_schedule import ORDER, LoopSchedule, clock_divisor, is_tick, loop_divisors
from vtolft_ros.core.mixer import Mixer, thrusts_from_wrench
from vtolft_ros.core.params import CONTROLLERS, Params, replace
from vtolft_ros.core.plant import Plant
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.core.simulation import simulate
from vtolft_ros.errors import ConfigError

#: the batch reproduces the scalar arithmetic operation by operation: a few ulp (numpy's vs libm's exp/sin/cos)
TOL = dict(rtol=1e-12, atol=1e-12)
N = 4          # rows per batch
FAST = settings(max_examples=25, deadline=None)

OPTIONS = st.fixed_dictionaries({
    "motor_time_constant": st.sampled_from([0.0, 0.015, 0.05]),
    "ground": st.booleans(),
    "torque_disturbance": st.tuples(*[st.floats(-0.03, 0.03)] * 3),
    "drag_coefficient": st.sampled_from([0.0, 0.05, 0.3]),
    "qr_inertia": st.booleans(),
    "shortest_path": st.booleans(),
    "pos_estimator": st.booleans(),
    "att_estimator": st.booleans(),
    "acc_feedforward": st.booleans(),
})


def _params(opt, base: Params | None = None) -> Params:
    return replace(base or Params(),
                   plant={k: opt[k] for k in ("motor_time_constant", "ground", "torque_disturbance", "drag_coefficient")},
                   attitude={"qr_inertia": opt["qr_inertia"], "shortest_path": opt["shortest_path"],
                             "estimator": opt["att_estimator"]},
                   position={"estimator": opt["pos_estimator"]},
                   pid={"acc_feedforward": opt["acc_feedforward"]})


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=0)


def _col(a, i):
    return tuple(float(x) for x in a[:, i])


# ------------------------------------------------------------------------------------------------
# the control laws, row by row

@FAST
@given(controller=st.sampled_from(CONTROLLERS), opt=OPTIONS, seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([0.3, 1.0, 6.0]))
def test_position_law_rows_equal_the_scalar_law(controller, opt, seed, scale):
    """Five steps on random inputs (the estimator / integrator states evolve): q_c and thrust per row equal the
    scalar controller's (large inputs reach the saturations and the singular set of eq. 17)."""
    prm = _params(opt)
    rng = np.random.default_rng(seed)
    pos, _att = B._make_controllers(controller, prm, N)
    ref = [make_position_controller(controller, prm) for _ in range(N)]
    for _ in range(5):
        p, v, p0, p0d, p0dd = (scale * rng.uniform(-2.0, 2.0, (3, N)) for _ in range(5))
        with np.errstate(all="ignore"):          # as Batch.tick's callers
            qc, thrust = pos.step(tuple(p), tuple(v), tuple(p0), tuple(p0d), tuple(p0dd))
        for i, c in enumerate(ref):
            out = c.step(_col(p, i), _col(v, i), _col(p0, i), _col(p0d, i), _col(p0dd, i))
            np.testing.assert_allclose([q[i] for q in qc], out[0], **TOL)
            np.testing.assert_allclose(thrust[i], out[1], **TOL)


@FAST
@given(controller=st.sampled_from(CONTROLLERS), opt=OPTIONS, seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([0.2, 1.0, 5.0]))
def test_attitude_law_rows_equal_the_scalar_law(controller, opt, seed, scale):
    """Five steps with random attitudes (either hemisphere: the shortest-path and command-filter flips), rates,
    setpoints and thrusts: the rotor commands per row equal the scalar controller's (command filter, eq. 24 or the
    PID, estimator or integrator, mixer and its saturation)."""
    prm = _params(opt)
    rng = np.random.default_rng(seed)
    _pos, att = B._make_controllers(controller, prm, N)
    ref = [make_attitude_controller(controller, prm) for _ in range(N)]
    for _ in range(5):
        q = _unit(rng.normal(size=(4, N)))
        w = scale * rng.uniform(-2.0, 2.0, (3, N))
        qc = _unit(rng.normal(size=(4, N)) * np.array([[1.0], [0.3], [0.3], [0.3]]) * rng.choice([-1.0, 1.0], N))
        thrust = rng.uniform(0.0, 25.0, N)
        with np.errstate(all="ignore"):
            cmd = att.step(tuple(q), tuple(w), qc, thrust)
        for i, c in enumerate(ref):
            out = c.step(_col(q, i), _col(w, i), _col(qc, i), float(thrust[i]))
            np.testing.assert_allclose(cmd[:, i], out[0], **TOL)


@FAST
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([0.1, 1.0, 10.0]))
def test_mixer_rows_equal_the_scalar_mixer(seed, scale):
    """Remark 1's inverse and the saturation, per row, unsaturated and saturated."""
    v = Params().vehicle
    rng = np.random.default_rng(seed)
    thrust = rng.uniform(0.0, 25.0, N)
    tau = scale * rng.uniform(-1.0, 1.0, (3, N))
    f, cmd = B._mix(thrust, tau[0], tau[1], tau[2], v.arm_length, v.yaw_moment_coeff, v.rotor_thrust_max)
    mixer = Mixer(v.arm_length, v.yaw_moment_coeff, v.rotor_thrust_max)
    for i in range(N):
        np.testing.assert_allclose(f[:, i], thrusts_from_wrench(thrust[i], _col(tau, i), v.arm_length,
                                                                v.yaw_moment_coeff), **TOL)
        np.testing.assert_allclose(cmd[:, i], mixer.mix(thrust[i], _col(tau, i)), **TOL)


# ------------------------------------------------------------------------------------------------
# the plant

def _batch(prm: Params, n: int = N, controller: str = "proposed"):
    sc = load_scenario("hover")
    return B.Batch.from_rows([B.RowSpec.from_scenario(sc) for _ in range(n)], controller, prm, horizon_s=1.0)


def _states(rng, n):
    """Random states, some on or just above the ground, some falling fast (the ground-contact branches)."""
    X = np.empty((13, n))
    X[0:2] = rng.uniform(-2.0, 2.0, (2, n))
    X[2] = rng.choice([0.0, 0.001, 0.04, 1.0], n)
    X[3:6] = rng.uniform(-3.0, 3.0, (3, n))
    X[5] = rng.choice([-4.0, -0.5, 0.5], n)
    X[6:10] = _unit(rng.normal(size=(4, n)) * np.array([[3.0], [1.0], [1.0], [1.0]]))
    X[10:13] = rng.uniform(-4.0, 4.0, (3, n))
    return X


@FAST
@given(opt=OPTIONS, seed=st.integers(0, 2**32 - 1))
def test_rk4_rows_equal_the_scalar_rk4(opt, seed):
    """One RK4 step of eqs. (1)-(4) (drag, ground rest, gyroscopic term) per row, held inputs."""
    prm = _params(opt)
    rng = np.random.default_rng(seed)
    b = _batch(prm)
    X = _states(rng, N)
    T = rng.uniform(0.0, 25.0, N)
    tau = rng.uniform(-0.5, 0.5, (3, N))
    wind = rng.uniform(-8.0, 8.0, (3, N))
    out = b._rk4(X.copy(), T, (tau[0], tau[1], tau[2]), wind)
    for i in range(N):
        pl = Plant(prm.vehicle, prm.plant, _col(X, i))
        np.testing.assert_allclose(out[:, i], pl._rk4(_col(X, i), float(T[i]), _col(tau, i), _col(wind, i)), **TOL)


@FAST
@given(opt=OPTIONS, seed=st.integers(0, 2**32 - 1))
def test_plant_step_rows_equal_the_scalar_plant(opt, seed):
    """Four plant steps per row (saturation, motor lag, faults, disturbance torque, ground contact and impact
    crash, renormalisation): state, actual thrusts, airborne flags and crash verdict equal the scalar Plant's."""
    prm = _params(opt)
    rng = np.random.default_rng(seed)
    b = _batch(prm)
    X = _states(rng, N)
    b.X = X.copy()
    b.airborne = rng.choice([False, True], N)
    b.ever_airborne = b.airborne | rng.choice([False, True], N)
    plants = []
    for i in range(N):
        pl = Plant(prm.vehicle, prm.plant, _col(X, i))
        pl.airborne, pl.ever_airborne = bool(b.airborne[i]), bool(b.ever_airborne[i])
        plants.append(pl)
    fm = prm.vehicle.rotor_thrust_max
    for _ in range(4):
        cmd = rng.uniform(-1.0, fm + 1.0, (4, N))
        fault = rng.choice([0.0, 0.3, 0.9], (4, N))
        wind = rng.uniform(-6.0, 6.0, (3, N))
        with np.errstate(all="ignore"):
            fa = b._plant_step(cmd, fault, wind)
        for i, pl in enumerate(plants):
            pl.step(_col(cmd, i), _col(fault, i), _col(wind, i))
            np.testing.assert_allclose(b.X[:, i], pl.state, **TOL)
            np.testing.assert_allclose(fa[:, i], pl.thrust_actual, **TOL)
            np.testing.assert_allclose(b.motor[:, i], pl.motor, **TOL)
            assert bool(b.airborne[i]) == pl.airborne and bool(b.ever_airborne[i]) == pl.ever_airborne
            assert (b.crashed[i] != 0) == (pl.crashed is not None), (b.crashed[i], pl.crashed)


# ------------------------------------------------------------------------------------------------
# a short closed loop

@settings(max_examples=12, deadline=None)
@given(controller=st.sampled_from(CONTROLLERS), opt=OPTIONS,
       rates=st.sampled_from([(600.0, 120.0, 200.0), (1200.0, 100.0, 300.0)]))
@example(controller="proposed", opt={"motor_time_constant": 0.0, "ground": False, "torque_disturbance": (0.0, 0.0, 0.015625),
                                     "drag_coefficient": 0.0, "qr_inertia": False, "shortest_path": False,
                                     "pos_estimator": False, "att_estimator": False, "acc_feedforward": False},
         rates=(600.0, 120.0, 200.0))
def test_short_closed_loop_rows_equal_simulate(controller, opt, rates):
    """Two vehicles (a step fault in wind and turbulence; a hover with its own fault) for 1.5 s on the option's
    parameters and loop rates: p at every position tick, the crash verdict and its end time, and EC equal
    simulate()'s.

    To 1e-7 m (EC to 1e-6), not to rounding: the kernels agree to ~1e-16 per step (the tests above), but a loop without its
    estimators that falls with two faulty rotors (the @example, found by hypothesis) amplifies that rounding
    from 1e-15 to 1e-9 m in p and 3e-8 in EC (relative) by the end of the 1.5 s."""
    from vtolft_ros.studies.sweep import derived_scenario
    base = load_scenario("case2")
    prm = replace(_params(opt, base.params), plant={"rate_hz": rates[0]}, position={"rate_hz": rates[1]},
                  attitude={"rate_hz": rates[2]})
    scs = [derived_scenario(base, "1+2", 0.3, 4.0, 0.5, 5, duration=1.5),
           derived_scenario(load_scenario("hover"), "3", 0.25, 2.0, 0.25, 1, duration=1.5)]
    rows = B.simulate_batch(scs, controller, params=prm, duration=1.5)
    for sc, row in zip(scs, rows):
        ref = simulate(sc, controller=controller, params=prm)
        assert row["p"].shape == ref.pos["p"].shape
        np.testing.assert_allclose(row["p"], ref.pos["p"], atol=1e-7, rtol=0)
        assert row["crashed"] == ref.crashed
        assert row["end_time"] == pytest.approx(ref.duration_s, abs=1e-9)
        assert row["ec_n"] == pytest.approx(ref.metrics["ec_n"], rel=1e-6)


# ------------------------------------------------------------------------------------------------
# the tick plan

RATES = st.sampled_from([(600.0, 120.0, 200.0), (600.0, 600.0, 600.0), (1200.0, 100.0, 300.0), (1800.0, 120.0, 200.0),
                         (600.0, 60.0, 150.0)])


@settings(max_examples=20, deadline=None)
@given(rates=RATES, sense_div=st.sampled_from([None, 1, 2, 3, 4]), clock_mult=st.sampled_from([None, 1, 3]),
       ks=st.lists(st.integers(0, 10**7), min_size=1, max_size=30))
def test_tick_plan_is_its_definition(rates, sense_div, clock_mult, ks):
    """due(k) is what the schedule defines (every pos_div / att_div / sense_div / clock_div / plant-rate ticks;
    /clock only on loop ticks), whatever k, the loops' pattern repeats every `period` ticks, and the stamp of tick
    k is a position / attitude tick for the controller nodes (is_tick) exactly when due(k) says so."""
    prm = replace(Params(), plant={"rate_hz": rates[0]}, position={"rate_hz": rates[1]}, attitude={"rate_hz": rates[2]})
    pd, ad = loop_divisors(prm)
    cd = None if clock_mult is None else clock_divisor(rates[0] / (pd * clock_mult), rates[0], pd)
    s = LoopSchedule(prm, sense_div=sense_div, clock_div=cd)
    assert (s.pos_div, s.att_div) == (round(rates[0] / rates[1]), round(rates[0] / rates[2]))
    for k in ks:
        d = s.due(k)
        assert d.position == (k % pd == 0) and d.attitude == (k % ad == 0)
        assert d.control == (d.position or d.attitude)
        assert d.sense == (sense_div is not None and k % sense_div == 0)
        assert d.clock == (d.control and (cd is None or k % cd == 0))
        assert d.status == (k % round(rates[0]) == 0)
        assert s.due(k + s.period)[:3] == d[:3] and s.phase(k + s.period) == s.phase(k)
        # the controller nodes tell their ticks from the plant's stamp of tick k: the same ticks
        t_ns = int(round(k * 1e9 * s.dt))
        assert is_tick(t_ns, rates[1]) == d.position and is_tick(t_ns, rates[2]) == d.attitude


def test_tick_plan_order_and_refusals():
    assert ORDER == ("events", "sense", "control", "position", "attitude", "plant")
    s = LoopSchedule(Params())
    assert (s.pos_div, s.att_div, s.period) == (5, 3, 15)
    assert [k for k in range(31) if s.due(k).control] == [0, 3, 5, 6, 9, 10, 12, 15, 18, 20, 21, 24, 25, 27, 30]
    with pytest.raises(ConfigError, match="attitude.rate_hz = 250.0 Hz must divide plant.rate_hz"):
        LoopSchedule(replace(Params(), attitude={"rate_hz": 250.0}))
    with pytest.raises(ConfigError, match="clock_rate = 50.0 Hz"):
        clock_divisor(50.0, 600.0, 5)


def test_the_loops_share_the_tick_plan():
    """The in-process loop and the batch take their due loops from their schedule object (the plant node too; its
    lockstep equality with simulate() is test_ros_loop's): swapped for another rate's schedule, they run their
    controllers at that schedule's ticks."""
    sc = dataclasses.replace(load_scenario("hover"), duration=0.2)
    from vtolft_ros.core.simulation import ClosedLoop
    loop = ClosedLoop(sc)
    other = LoopSchedule(replace(sc.params, position={"rate_hz": 60.0}, attitude={"rate_hz": 100.0}))
    loop.schedule = other
    for _ in range(60):
        loop.tick()
    assert loop.n_pos == sum(other.due(k).position for k in range(60)) == 6
    assert loop.n_att == sum(other.due(k).attitude for k in range(60)) == 10
    b = _batch(Params(), 2)
    b.schedule = other
    with np.errstate(all="ignore"):
        pos_ticks = sum(bool(b.tick()) for _ in range(60))
    assert pos_ticks == 6
    assert math.isclose(b.time()[0], 60 / 600.0)


def _spy(log, name, fn):
    def wrapped(*a, **kw):
        log.append(name)
        return fn(*a, **kw)
    return wrapped


def test_the_in_process_loop_and_the_batch_act_in_the_plans_order():
    """Per tick, the phases that act are exactly those due, in ORDER: events (when one is due), sensor sample,
    controllers' input, position law, attitude law, plant step (the in-process loop with sensors and a fault
    event; the batch without sensors)."""
    from vtolft_ros.core.sensors import SensorParams
    from vtolft_ros.core.simulation import ClosedLoop
    from vtolft_ros.studies.sweep import derived_scenario
    sc = derived_scenario(load_scenario("case2"), "1", 0.3, 2.0, 0.05, 1, duration=0.2)
    loop = ClosedLoop(sc.with_sensors(SensorParams(rate_hz=300.0, latency_steps=2)))
    log: list = []
    loop.apply_events = _spy(log, "events", loop.apply_events)
    loop.sensors.record = _spy(log, "sense", loop.sensors.record)
    loop.sensors.measured = _spy(log, "control", loop.sensors.measured)
    loop.pos.step = _spy(log, "position", loop.pos.step)
    loop.att.step = _spy(log, "attitude", loop.att.step)
    loop.plant.step = _spy(log, "plant", loop.plant.step)
    ev_ticks = {round(t / loop.dt) for t, _v in sc.fault_events() + sc.wind_events()}
    assert 30 in ev_ticks
    for k in range(60):
        log.clear()
        loop.tick()
        d = loop.schedule.due(k)
        want = [p for p, on in zip(ORDER, ((k in ev_ticks), d.sense, d.control, d.position, d.attitude, True)) if on]
        assert log == want, (k, log, want)
    b = _batch(Params(), 2)
    b.pos.step = _spy(log, "position", b.pos.step)
    b.att.step = _spy(log, "attitude", b.att.step)
    b._plant_step = _spy(log, "plant", b._plant_step)
    for k in range(30):
        log.clear()
        with np.errstate(all="ignore"):
            b.tick()
        d = b.schedule.due(k)
        assert log == [p for p, on in zip(ORDER[3:], (d.position, d.attitude, True)) if on], (k, log)
