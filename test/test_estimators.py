# SPDX-License-Identifier: Apache-2.0
"""Dynamics estimator (eqs. 12-14, 25-27) and the disturbance-observer baseline.

Convention (eqs. 13-14): for x' = f + d with f known, the estimator filters x and -f (the position
loop passes g e3 + p0'' - u0, the attitude loop -Q_r - tau0), and d^ = (x - y_x)/alpha + y_(-f).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core.estimator import DynamicsEstimator3
from vtolft_ros.core.observer import DisturbanceObserver3
from vtolft_ros.core.params import replace
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.core.simulation import simulate

ALPHAS = [0.05, 0.25, 1.0]
DTS = [1.0 / 120, 1.0 / 200, 1.0 / 1000]


def run_open_loop(alpha, dt, n, d_of_t, f_of_t=lambda t: 0.0, x0=0.0):
    """x' = f(t) + d(t), f and d held over each step (zero-order hold, integrated exactly).

    Returns the list of (t_k, d_k, d^_k) with d^_k formed before the filters take step k's inputs.
    """
    est = DynamicsEstimator3(alpha, dt)
    x = x0
    out = []
    for k in range(n + 1):
        t = k * dt
        f, d = f_of_t(t), d_of_t(t)
        dh = est.estimate((x, 2 * x, -x))
        assert dh[1] == pytest.approx(2 * dh[0], rel=1e-12, abs=1e-12)   # axes independent, linear
        out.append((t, d, dh[0]))
        est.update((x, 2 * x, -x), (-f, -2 * f, f))
        x += dt * (f + d)
    return out


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("dt", DTS)
def test_constant_disturbance_converges_with_time_constant_alpha(alpha, dt):
    d = 1.7
    n = int(round(alpha / dt))
    hist = run_open_loop(alpha, dt, 10 * n, lambda t: d)
    e0 = hist[0][2] - d
    assert e0 == pytest.approx(-d)
    # after t = alpha the error is e^-(n dt / alpha) ~ e^-1 of the initial error, up to O(dt/alpha)
    t_n, _, dh_n = hist[n]
    ratio = (dh_n - d) / e0
    assert ratio == pytest.approx(math.exp(-t_n / alpha), abs=dt / alpha)
    # it keeps decaying: after 10 alpha the estimate is within e^-10 + O(dt/alpha) of d
    assert abs(hist[-1][2] - d) <= (math.exp(-10 * n * dt / alpha) + dt / alpha) * abs(d)
    # and the estimate rises monotonically (first-order response, no oscillation)
    ests = [dh for _, _, dh in hist]
    assert all(b >= a - 1e-12 for a, b in zip(ests, ests[1:]))


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("dt", DTS)
def test_compensated_constant_disturbance_decays_exactly_as_exp_minus_t_over_alpha(alpha, dt):
    """With f = -d (the disturbance cancelled, x stays put) the error is exactly (1 - beta)^k e0 = e^{-t/alpha} e0."""
    d = -0.6
    n = int(round(alpha / dt))
    hist = run_open_loop(alpha, dt, 3 * n, lambda t: d, f_of_t=lambda t: -d)
    e0 = hist[0][2] - d
    for k in (n, 2 * n, 3 * n):
        t, _, dh = hist[k]
        assert (dh - d) / e0 == pytest.approx(math.exp(-t / alpha), rel=1e-9)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("dt", [1.0 / 120, 1.0 / 1000])
def test_ramp_disturbance_is_tracked_with_lag_alpha_in_closed_loop(alpha, dt):
    """x' = f + d, d = c t, with the estimate used to cancel d (f = -d^ - k x, as in the control laws).

    A first-order filter of a ramp lags it by alpha: d^ -> c (t - alpha).
    """
    c, kx = 0.8, 2.0
    est = DynamicsEstimator3(alpha, dt)
    x = 0.0
    n = int(round(12 * alpha / dt))
    for k in range(n + 1):
        t = k * dt
        dh = est.estimate((x, 0.0, 0.0))[0]
        f = -dh - kx * x
        est.update((x, 0.0, 0.0), (-f, 0.0, 0.0))
        x += dt * (f + c * t) + c * dt * dt / 2      # exact integral of the ramp over the step
    assert dh - c * t == pytest.approx(-c * alpha, abs=c * (2 * dt + alpha * math.exp(-12)))


@pytest.mark.parametrize("alpha,dt", [(0.25, 1.0 / 120), (1.0, 1.0 / 120)])
def test_open_loop_ramp_disturbance_is_tracked_with_lag_alpha(alpha, dt):
    c = 1.0
    n = int(round(20 * alpha / dt))
    t, d, dh = run_open_loop(alpha, dt, n, lambda t: c * t)[-1]
    # a first-order filter of the sampled ramp: lag alpha, plus at most a couple of samples
    assert dh - c * t == pytest.approx(-c * alpha, abs=3 * c * dt)


@pytest.mark.parametrize("alpha,dt,seed", [(0.25, 1.0 / 120, 0), (0.2, 1.0 / 200, 1), (1.0, 1.0 / 1000, 2)])
def test_estimator_is_the_exact_discrete_first_order_filter_of_d(alpha, dt, seed):
    """x' = f + d with random f, d held over each step: d^ should follow d^+ = (1 - beta) d^ + beta d exactly."""
    rng = np.random.default_rng(seed)
    beta = 1.0 - math.exp(-dt / alpha)
    est = DynamicsEstimator3(alpha, dt)
    x, ref = 0.0, 0.0
    for f, d in rng.uniform(-5, 5, size=(200, 2)):
        dh = est.estimate((x, 0.0, 0.0))[0]
        assert dh == pytest.approx(ref, abs=1e-9)
        est.update((x, 0.0, 0.0), (-f, 0.0, 0.0))
        x += dt * (f + d)
        ref += beta * (d - ref)


def test_estimator_reset_and_initial_state_are_zero():
    est = DynamicsEstimator3(0.25, 0.01)
    assert est.estimate((0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    # with v_v(0) = v_u(0) = 0 the first estimate is x/alpha (eq. 12 with zero filter states), with the
    # discrete 1/alpha = (1 - exp(-dt/alpha))/dt
    beta = 1.0 - math.exp(-0.01 / 0.25)
    np.testing.assert_allclose(est.estimate((1.0, -2.0, 0.5)), np.array([1.0, -2.0, 0.5]) * beta / 0.01)
    est.update((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    assert est.estimate((0.0, 0.0, 0.0)) != (0.0, 0.0, 0.0)
    est.reset()
    assert est.estimate((0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("alpha,dt", [(0.25, 0.01), (1.0, 0.1)])
def test_filter_update_is_exact_zoh_of_first_order_filter(alpha, dt):
    """alpha y' + y = u with u held: y(t + dt) = u + (y - u) e^{-dt/alpha} (eqs. 13-14 discretised exactly)."""
    est = DynamicsEstimator3(alpha, dt)
    est.update((2.0, -1.0, 0.0), (3.0, 0.0, -4.0))
    a = math.exp(-dt / alpha)
    np.testing.assert_allclose(est.yx, [2.0 * (1 - a), -1.0 * (1 - a), 0.0], rtol=1e-13)
    np.testing.assert_allclose(est.yf, [3.0 * (1 - a), 0.0, -4.0 * (1 - a)], rtol=1e-13)


vec = st.tuples(*[st.floats(-50.0, 50.0)] * 3)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.02, 5.0), st.sampled_from(DTS), st.lists(st.tuples(vec, vec), min_size=1, max_size=40))
def test_disturbance_observer_with_gain_one_over_alpha_equals_dynamics_estimator(alpha, dt, inputs):
    """PAPER_NOTES: d^ = xi + L x, xi' = -L xi - L (L x + f) with L = 1/alpha is the dynamics estimator."""
    est = DynamicsEstimator3(alpha, dt)
    obs = DisturbanceObserver3(1.0 / alpha, dt)
    for x, fneg in inputs:
        a, b = est.estimate(x), obs.estimate(x)
        scale = 1.0 + max(abs(v) for v in (*x, *fneg)) / alpha
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale)
        est.update(x, fneg)
        obs.update(x, fneg)


def test_disturbance_observer_with_other_gain_differs():
    """The equivalence is specific to L = 1/alpha (so the test above can fail)."""
    est = DynamicsEstimator3(0.25, 0.01)
    obs = DisturbanceObserver3(0.6, 0.01)
    x, fneg = (1.0, 0.0, 0.0), (0.5, 0.0, 0.0)
    est.update(x, fneg)
    obs.update(x, fneg)
    assert abs(est.estimate(x)[0] - obs.estimate(x)[0]) > 0.1


def _positions(res):
    """Position time series of a simulate() result (position-tick samples)."""
    for name in ("pos", "series"):
        s = getattr(res, name, None)
        if isinstance(s, dict) and "p" in s:
            return np.asarray(s["p"], float)
    raise AssertionError("simulate() result has no position series")


@pytest.fixture(scope="module")
def paper_sim():
    return load_scenario("paper-sim")


@pytest.mark.slow
def test_observer_controller_with_L_equal_one_over_alpha_flies_the_proposed_trajectory(paper_sim):
    """Closed loop: 'observer' with l_p = 1/alpha_p, l_a = 1/alpha_a == 'proposed' (through the 40 s fault)."""
    p = paper_sim.params
    prm = replace(p, observer={"l_p": 1.0 / p.position.alpha_p, "l_a": 1.0 / p.attitude.alpha_a})
    dur = 42.0
    a = simulate(paper_sim, controller="proposed", params=prm, duration=dur)
    b = simulate(paper_sim, controller="observer", params=prm, duration=dur)
    pa, pb = _positions(a), _positions(b)
    assert not a.crashed and not b.crashed
    assert pa.shape == pb.shape and len(pa) > 100
    assert np.abs(pa - pb).max() < 1e-9
    # with the paper's observer gains (L_p = 0.6, L_a = 2) the trajectory is a different one
    c = simulate(paper_sim, controller="observer", duration=dur)
    pc = _positions(c)
    n = min(len(pa), len(pc))
    assert np.abs(pa[:n] - pc[:n]).max() > 1e-3
