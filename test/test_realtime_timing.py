# SPDX-License-Identifier: Apache-2.0
"""The realtime loops' timing statistics are bounded and exact over their window (issue 15 defect 6).

Before: ``StepTimer.periods`` kept every period (+12 kB/s at 200 Hz) and ``np.percentile`` ran over the
whole history every second in the control callback.
"""

import gc
import math
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.nodes.realtime import (ERR_BIN_MS, MISSED_FACTOR, DeadlineSleeper, PeriodStats, SlackCollector,
                                       StepTimer)

NOM = 0.005


def _feed(stats, periods):
    for p in periods:
        stats.add(p)


def test_memory_stays_flat_over_a_long_run():
    """10x more periods (2e4 -> 2e5, ~17 min at 200 Hz) allocate nothing that stays."""
    t = StepTimer(NOM, window=512)
    rng = np.random.default_rng(1)
    periods = (NOM + rng.normal(0, 2e-4, 200_000)).tolist()
    clock = [0.0]

    def mark(p):
        clock[0] += p
        t.mark_period(clock[0])
    for p in periods[:20_000]:
        mark(p)
    t.values()
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for p in periods[20_000:]:
        mark(p)
    t.values()
    gc.collect()
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename")
                if "realtime.py" in s.traceback[0].filename)
    assert grown < 4096, f"the statistics grew by {grown} B over 180000 periods"
    assert t.periods.count == 200_000 - 1 and len(t.periods.recent()) == 512


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 0.05, allow_nan=False), min_size=2, max_size=400), st.integers(2, 64))
def test_window_figures_equal_numpy_over_the_latest_periods(periods, window):
    s = PeriodStats(NOM, window)
    _feed(s, periods)
    last = np.asarray(periods[-window:]) * 1e3
    out = s.summary()
    np.testing.assert_allclose(s.recent(), periods[-window:])
    assert out["periods"] == len(last)
    assert out["period_p99_ms"] == pytest.approx(np.percentile(last, 99))
    assert out["period_max_ms"] == pytest.approx(last.max())
    assert out["missed_periods"] == int((last > MISSED_FACTOR * NOM * 1e3).sum())
    # the whole run: exact counts and max, quantiles to one histogram bin
    allp = np.asarray(periods)
    assert out["run_periods"] == len(periods)
    assert out["run_missed_periods"] == int((allp > MISSED_FACTOR * NOM).sum())
    err = np.abs(allp - NOM) * 1e3
    assert out["run_error_max_ms"] == pytest.approx(err.max())
    for q, key in ((0.5, "run_error_p50_ms"), (0.99, "run_error_p99_ms")):
        exact = np.quantile(err, q, method="inverted_cdf")
        assert exact - 1e-9 <= out[key] + 1e-12 and out[key] <= exact + ERR_BIN_MS + 1e-9


def test_step_timer_reports_the_window_and_the_run():
    t = StepTimer(NOM, window=4)
    assert t.mark_period(0.0) is None
    for k, p in enumerate([NOM, NOM, 0.02, NOM, NOM, NOM, NOM]):
        t.mark_period(sum([NOM, NOM, 0.02, NOM, NOM, NOM, NOM][:k + 1]))
    v = t.values()
    assert v["periods"] == 4 and v["missed_periods"] == 0      # the 20 ms one left the window
    assert v["run_periods"] == 7 and v["run_missed_periods"] == 1
    assert float(v["run_period_max_ms"]) == pytest.approx(20.0)
    assert t.last_period == pytest.approx(NOM)


def test_slack_collector_collects_only_in_the_slack():
    c = SlackCollector(young_threshold=10, min_slack_s=0.002)
    try:
        c.start()
        assert not gc.isenabled()
        junk = [[i] for i in range(100)]
        del junk
        assert not c.in_slack(0.001)          # not enough slack: no pause
        assert c.in_slack(0.004) and c.collections == 1
        assert c.stats()["gc_auto_pauses"] == 0
    finally:
        c.stop()
        gc.unfreeze()
        gc.enable()


def test_deadline_sleeper_wakes_at_the_absolute_deadline_not_before():
    s = DeadlineSleeper()
    d = time.monotonic() + 0.01
    s.until(d)
    assert time.monotonic() >= d
    s.until(time.monotonic() - 1.0)           # a deadline in the past returns at once


# ------------------------------------------------------------------------------------------------
# the laws take the measured period (realtime): the discretisations stay exact for any dt

from vtolft_ros.core import params as P  # noqa: E402
from vtolft_ros.core.command_filter import QuaternionCommandFilter  # noqa: E402
from vtolft_ros.core.controllers import make_attitude_controller, make_position_controller  # noqa: E402
from vtolft_ros.core.estimator import DynamicsEstimator3  # noqa: E402
from vtolft_ros.core.observer import DisturbanceObserver3  # noqa: E402

DT = st.floats(1e-4, 0.05)
VEC = st.tuples(*[st.floats(-5, 5)] * 3)


@settings(max_examples=60, deadline=None)
@given(DT, st.floats(0.05, 2.0), VEC, VEC)
def test_estimator_two_half_steps_equal_one_step(dt, alpha, x, f):
    """The first-order filters are exact: two steps of dt/2 with held inputs = one step of dt."""
    one, two = DynamicsEstimator3(alpha, 0.005), DynamicsEstimator3(alpha, 0.005)
    one.set_dt(dt)
    one.update(x, f)
    two.set_dt(dt / 2)
    two.update(x, f)
    two.update(x, f)
    np.testing.assert_allclose(one.yx + one.yf, two.yx + two.yf, rtol=1e-9, atol=1e-12)
    fresh = DynamicsEstimator3(alpha, dt)
    assert (one.beta, one.gain) == pytest.approx((fresh.beta, fresh.gain), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(DT, st.floats(0.1, 5.0), VEC, VEC)
def test_observer_two_half_steps_equal_one_step(dt, gain, x, f):
    one, two = DisturbanceObserver3(gain, 0.005), DisturbanceObserver3(gain, 0.005)
    one.xi = two.xi = (0.3, -0.2, 0.1)
    one.set_dt(dt)
    two.set_dt(dt / 2)
    # hold the observer's input (f_neg - L x) constant over the two half steps: x enters through the
    # dt-dependent discrete gain, so compare the ZOH of xi' = -L xi + u with u held
    u = tuple(f[i] - gain * x[i] for i in range(3))
    one.update((0.0, 0.0, 0.0), u)
    two.update((0.0, 0.0, 0.0), u)
    two.update((0.0, 0.0, 0.0), u)
    np.testing.assert_allclose(one.xi, two.xi, rtol=1e-9, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(5000, 100_000), st.floats(-0.3, 0.3))
def test_command_filter_two_half_steps_equal_one_step(k, ang):
    """Exact ZOH of the second-order filter: two steps of dt/2 with the command held = one of dt
    (any dt: the discretisation is in closed form)."""
    dt = k * 2e-7
    one, two = QuaternionCommandFilter(30.0, 0.9, 0.005), QuaternionCommandFilter(30.0, 0.9, 0.005)
    q0 = (1.0, 0.0, 0.0, 0.0)
    u = (math.cos(ang / 2), math.sin(ang / 2), 0.0, 0.0)
    for f in (one, two):
        f.x, f.xd = q0, (0.0, 0.1, 0.0, 0.0)
    one.set_dt(dt)
    one.step(u)
    two.set_dt(dt / 2)
    two.step(u)
    two.step(u)
    np.testing.assert_allclose(one.x + one.xd, two.x + two.xd, rtol=1e-8, atol=1e-11)


@pytest.mark.parametrize("name", P.CONTROLLERS)
def test_set_dt_to_the_nominal_period_changes_nothing(name):
    """Lockstep never calls set_dt; realtime at the nominal period gives the same outputs bit for bit."""
    params = P.Params()
    a_pos, b_pos = make_position_controller(name, params), make_position_controller(name, params)
    a_att, b_att = make_attitude_controller(name, params), make_attitude_controller(name, params)
    rng = np.random.default_rng(3)
    for _ in range(50):
        p, v = tuple(rng.normal(0, 1, 3)), tuple(rng.normal(0, 1, 3))
        b_pos.set_dt(1.0 / params.position.rate_hz)
        oa = a_pos.step(p, v, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        ob = b_pos.step(p, v, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        assert oa[0] == ob[0] and oa[1] == ob[1]
        q = tuple(np.asarray((1.0, *rng.normal(0, 0.05, 3))) / np.linalg.norm((1.0, *rng.normal(0, 0.05, 3))))
        w = tuple(rng.normal(0, 0.2, 3))
        b_att.set_dt(1.0 / params.attitude.rate_hz)
        assert a_att.step(q, w, oa[0], oa[1])[0] == b_att.step(q, w, oa[0], oa[1])[0]


@settings(max_examples=200, deadline=None)
@given(st.floats(0.5, 200.0), st.one_of(st.just(1.0), st.floats(0.05, 3.0), st.floats(1 - 1e-6, 1 + 1e-6)), DT)
def test_command_filter_discretisation_is_the_matrix_exponential(wn, zeta, dt):
    """The closed-form ZOH (construction and set_dt, no cache) is e^{A dt}: a semigroup, Phi(2 dt) =
    Phi(dt)^2, whose generator (Phi(h) - I) / h for h -> 0 is A, for under-, over- and critically
    damped filters (the series branch near zeta = 1)."""
    from vtolft_ros.core.command_filter import discretise_second_order as d
    phi = np.array(d(wn, zeta, dt)[0])
    np.testing.assert_allclose(np.array(d(wn, zeta, 2 * dt)[0]), phi @ phi, rtol=1e-8, atol=1e-12)
    h = 1e-7 / wn
    np.testing.assert_allclose((np.array(d(wn, zeta, h)[0]) - np.eye(2)) / h,
                               [[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]], rtol=1e-5, atol=1e-5 * wn)


def test_command_filter_set_dt_keeps_nothing_per_period():
    """Issue 15: realtime gives the filter the measured period every tick; 20 000 distinct periods must
    not leave memory behind (a cache keyed by the period grew ~10 entries/s, the attitude controller's
    RSS growth in a 10-minute run)."""
    import tracemalloc
    f = QuaternionCommandFilter(30.0, 0.9, 0.005)
    f.set_dt(0.0051)          # any first-call allocations
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for k in range(20000):
            f.set_dt(0.004 + k * 1e-7)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 4096, f"{grown} bytes kept by 20000 set_dt calls"
