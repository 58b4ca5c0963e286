# SPDX-License-Identifier: Apache-2.0
"""Metrics on synthetic signals with known answers (MD/SD pooled over axes, RMSE, max, CT, EC)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core.metrics import convergence_time, energy_consumption, tracking_metrics


def grid(t_end, n):
    return np.arange(n) * (t_end / n)          # endpoint excluded: whole periods sum exactly


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 2.0), st.integers(1, 5), st.floats(-1.0, 1.0), st.floats(0.0, 1.0))
def test_sinusoidal_error_known_statistics(A, periods, offset, phase):
    """e_x = offset + A sin(w t + phase) over whole periods, e_y = e_z = 0."""
    n = 400 * periods
    T = 10.0 * periods
    t = 10.0 + grid(T, n)
    ex = offset + A * np.sin(2 * math.pi * (t - 10.0) / 10.0 + phase)
    p0 = np.column_stack([np.cos(t), np.sin(t), t])          # any reference: only p - p0 matters
    p = p0 + np.column_stack([ex, np.zeros(n), np.zeros(n)])
    # samples before the steady-state window must be ignored
    t_all = np.concatenate([np.linspace(0, 9.9, 50), t])
    p_all = np.vstack([np.full((50, 3), 1e3), p])
    p0_all = np.vstack([np.zeros((50, 3)), p0])
    m = tracking_metrics(t_all, p_all, p0_all, 10.0)
    assert m["per_axis"]["x"]["mean_m"] == pytest.approx(offset, abs=1e-12)
    assert m["per_axis"]["x"]["std_m"] == pytest.approx(A / math.sqrt(2), rel=1e-9)
    assert m["per_axis"]["y"]["std_m"] == 0.0 and m["per_axis"]["z"]["max_abs_m"] == 0.0
    assert m["per_axis"]["x"]["max_abs_m"] <= abs(offset) + A + 1e-12
    # pooled over the three axes: 3n samples, n of them carry ex
    assert m["md_m"] == pytest.approx(offset / 3, abs=1e-12)
    pooled_var = (offset ** 2 + A ** 2 / 2) / 3 - (offset / 3) ** 2
    assert m["sd_m"] == pytest.approx(math.sqrt(pooled_var), rel=1e-9)
    assert m["rmse_m"] == pytest.approx(math.sqrt(offset ** 2 + A ** 2 / 2), rel=1e-9)
    assert m["max_error_m"] == pytest.approx(np.abs(ex).max(), rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-2.0, 2.0)] * 3))
def test_constant_error(c):
    t = np.linspace(0, 20, 201)
    p0 = np.zeros((201, 3))
    p = p0 + np.asarray(c)
    m = tracking_metrics(t, p, p0, 10.0)
    n = float(np.linalg.norm(c))
    assert m["rmse_m"] == pytest.approx(n, rel=1e-12, abs=1e-15)
    assert m["max_error_m"] == pytest.approx(n, rel=1e-12, abs=1e-15)
    assert m["md_m"] == pytest.approx(sum(c) / 3, abs=1e-12)
    assert m["sd_m"] == pytest.approx(float(np.std(c)), abs=1e-12)
    for i, ax in enumerate("xyz"):
        assert m["per_axis"][ax]["mean_m"] == pytest.approx(c[i], rel=1e-12, abs=1e-15)
        assert m["per_axis"][ax]["std_m"] == pytest.approx(0.0, abs=1e-12)


def test_md_sd_pool_signed_components():
    """Opposite constant errors on two axes cancel in MD but not in SD (population std, ddof = 0)."""
    t = np.arange(10.0)
    e = np.tile([0.1, -0.1, 0.0], (10, 1))
    m = tracking_metrics(t, e, np.zeros_like(e), 0.0)
    assert m["md_m"] == pytest.approx(0.0, abs=1e-15)
    assert m["sd_m"] == pytest.approx(math.sqrt(2 * 0.01 / 3), rel=1e-12)
    assert m["rmse_m"] == pytest.approx(math.sqrt(0.02), rel=1e-12)


def test_empty_window_gives_none():
    t = np.linspace(0, 5, 11)
    m = tracking_metrics(t, np.ones((11, 3)), np.zeros((11, 3)), 10.0)
    assert m["md_m"] is None and m["rmse_m"] is None


@settings(max_examples=100, deadline=None)
@given(st.floats(0.2, 3.0), st.floats(0.01, 0.5), st.floats(0.0, 2.0))
def test_convergence_time_of_exponential_decay(tau, thr, hold):
    """|e| = e^{-t/tau}: it crosses thr at t* = tau ln(1/thr) and stays below; CT is the first sample after t*."""
    dt = 1e-3
    t = np.arange(0, 30.0, dt)
    e = np.exp(-t / tau)
    t_star = tau * math.log(1 / thr)
    ct = convergence_time(t, e, thr, hold)
    assert t_star <= ct + 1e-12 <= t_star + dt + 1e-9


def test_convergence_time_ignores_a_brief_dip_and_never_converging_gives_none():
    dt = 0.01
    t = np.arange(0, 20.0, dt)
    e = np.full_like(t, 0.5)
    e[(t >= 2.0) & (t < 2.5)] = 0.05        # dips for 0.5 s < hold = 1 s
    e[t >= 7.0] = 0.01                      # converges at 7 s
    assert convergence_time(t, e, 0.1, 1.0) == pytest.approx(7.0)
    assert convergence_time(t, e, 0.1, 0.4) == pytest.approx(2.0)   # the dip counts if hold is shorter
    assert convergence_time(t, np.full_like(t, 0.5), 0.1, 1.0) is None
    # a dip at the very end counts (it stays below to the end of the run)
    e2 = np.full_like(t, 0.5)
    e2[t >= 19.5] = 0.0
    assert convergence_time(t, e2, 0.1, 1.0) == pytest.approx(19.5)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(0.0, 5.4)] * 4), st.integers(2, 500), st.floats(0.001, 0.1))
def test_energy_of_constant_thrusts_is_their_sum(f, n, dt):
    t = np.arange(n) * dt
    thrusts = np.tile(f, (n, 1))
    assert energy_consumption(t, thrusts) == pytest.approx(sum(f), rel=1e-12, abs=1e-12)


def test_energy_is_the_time_average_of_total_thrust():
    """Equal time at 2.5 N and 5 N per rotor: EC = mean of 10 N and 20 N = 15 N."""
    n = 200
    t = np.arange(n) * 0.005
    thrusts = np.vstack([np.full((n // 2, 4), 2.5), np.full((n // 2, 4), 5.0)])
    assert energy_consumption(t, thrusts) == pytest.approx(15.0, rel=1e-12)
    # non-uniform sampling is weighted by the holding time of each sample
    t2 = np.array([0.0, 1.0, 4.0])
    th2 = np.array([[1.0] * 4, [2.0] * 4, [3.0] * 4])
    ec = energy_consumption(t2, th2)
    # 4 N for 1 s, 8 N for 3 s, then the last sample (12 N) held for some non-negative time
    lo, hi = (4 * 1 + 8 * 3) / 4.0, 12.0
    assert lo - 1e-12 <= ec <= hi
