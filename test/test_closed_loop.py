# SPDX-License-Identifier: Apache-2.0
"""Closed loop in-process: the proposed controller tracks the paper's scenarios; the baseline without estimator
does not survive the Table 1 faults; the estimators estimate the true lumped disturbances."""

import numpy as np
import pytest

from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.core.simulation import simulate

pytestmark = pytest.mark.slow


def _series(res, kind):
    """(t, dict) of the position-tick ('pos') or attitude-tick ('att') samples of a run."""
    s = getattr(res, kind)
    return np.asarray(s["t"], float), s


def _errors_after(res, t0):
    t, s = _series(res, "pos")
    e = np.linalg.norm(np.asarray(s["p"]) - np.asarray(s["p0"]), axis=1)
    return t, e[t >= t0]


@pytest.fixture(scope="module")
def paper_sim():
    return load_scenario("paper-sim")


@pytest.fixture(scope="module")
def proposed_run(paper_sim):
    return simulate(paper_sim, controller="proposed")


@pytest.fixture(scope="module")
def nonsingular_run(paper_sim):
    return simulate(paper_sim, controller="nonsingular")


def test_proposed_tracks_the_paper_sim_trajectory_through_the_faults(paper_sim, proposed_run):
    r = proposed_run
    assert not r.crashed, r.crash_reason
    assert r.duration_s == pytest.approx(paper_sim.duration)
    _, e = _errors_after(r, 10.0)
    assert len(e) > 1000
    rmse = float(np.sqrt(np.mean(e ** 2)))
    assert rmse < 0.1
    assert e.max() < 0.5
    # the reported metrics agree with the series
    assert r.metrics["rmse_m"] == pytest.approx(rmse, rel=1e-9)
    assert r.metrics["max_error_m"] == pytest.approx(e.max(), rel=1e-9)
    # the faults were really applied: rotor 3 produced 35 % less than it was commanded after 40 s
    t, att = _series(r, "att")
    m = (t > 41.0) & (t < 99.0)
    cmd = np.clip(np.asarray(att["rotor_cmd"])[m, 2], 0.0, paper_sim.params.vehicle.rotor_thrust_max)
    np.testing.assert_allclose(np.asarray(att["rotor_thrust"])[m, 2], 0.65 * cmd, rtol=1e-12, atol=1e-12)


def test_proposed_beats_nonsingular_under_table1_faults(proposed_run, nonsingular_run):
    a, b = proposed_run, nonsingular_run
    assert not a.crashed
    if not b.crashed:
        assert b.metrics["rmse_m"] > a.metrics["rmse_m"]
    else:
        # the nonsingular controller lost the vehicle, and only after the first fault (40 s)
        assert b.duration_s > 40.0


def test_estimators_estimate_the_true_lumped_disturbances(proposed_run):
    """u_u^ -> d_t/m - T_f R e3/m (position) and tau_u^ -> d_tau - tau_f (attitude), with filter lag alpha."""
    r = proposed_run
    tp, pos = _series(r, "pos")
    ta, att = _series(r, "att")
    df = np.asarray(att["dist_force"])
    df_at_pos = np.column_stack([np.interp(tp, ta, df[:, i]) for i in range(3)])
    m = (tp >= 50.0) & (tp < 100.0)
    err = np.abs(np.asarray(pos["u_hat"])[m] - df_at_pos[m]).mean(axis=0)
    assert np.abs(df_at_pos[m, 2]).mean() > 1.0        # 35 % of one rotor: a large disturbance
    assert np.all(err < 0.05)
    ma = (ta >= 50.0) & (ta < 100.0)
    dt_ = np.asarray(att["dist_torque"])[ma]
    terr = np.abs(np.asarray(att["tau_hat"])[ma] - dt_).mean(axis=0)
    assert np.abs(dt_[:, 1]).mean() > 0.1
    assert np.all(terr < 0.01 * np.abs(dt_).mean() + 1e-3)


def test_case3_example1_proposed_tracks_with_bounded_error():
    s = load_scenario("case3-ex1")
    r = simulate(s, controller="proposed")
    assert not r.crashed, r.crash_reason
    _, e = _errors_after(r, s.steady_state_start)
    assert e.max() < 0.5                                  # inside the 0.5 m circle radius, despite v1 = 35 %


def test_hover_holds_within_5_cm_after_10_s():
    s = load_scenario("hover")
    r = simulate(s, controller="proposed")
    assert not r.crashed
    t, e = _errors_after(r, 10.0)
    assert e.max() < 0.05
    # it did take off: the vehicle is at the 1 m reference, not sitting on the ground
    _, pos = _series(r, "pos")
    assert np.asarray(pos["p"])[-1, 2] == pytest.approx(1.0, abs=0.05)
