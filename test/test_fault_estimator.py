# SPDX-License-Identifier: Apache-2.0
"""The core fault estimator (vtolft_ros.core.fault_estimator): exact recovery, bounds, symmetry, detector.

Synthetic residuals are made the way the dynamics estimators make them: the true lumped residual
[d_T; d_tau] = -A diag(f) v of Remark 1, passed through the discrete first-order filters of
core/estimator.py (alpha_a for tau_u^, alpha_p for u_u^, one tick of delay, zero initial state).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core.fault_estimator import FaultEstimator
from vtolft_ros.core.mixer import wrench_from_thrusts
from vtolft_ros.core.params import DiagnosisParams, VehicleParams
from vtolft_ros.core.scenario import load_preset

VEH = VehicleParams()
ALPHA_A, ALPHA_P, DT = 0.2, 0.25, 1.0 / 200.0
CFG = DiagnosisParams()


def make(cfg=CFG):
    return FaultEstimator(VEH, ALPHA_A, ALPHA_P, DT, cfg)


def tilt_q(roll, pitch):
    """Attitude with the given roll/pitch (rad), zero yaw (scalar first)."""
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return (cr * cp, sr * cp, cr * sp, -sr * sp)


class SyntheticEstimates:
    """tau_u^ and u_u^ of a vehicle whose only disturbance is the fault v (noise-free)."""

    def __init__(self):
        self.ba = 1.0 - math.exp(-DT / ALPHA_A)
        self.bp = 1.0 - math.exp(-DT / ALPHA_P)
        self.tau = np.zeros(3)
        self.dT = 0.0

    def estimates(self, q):
        """(tau_hat, u_hat) at this tick (the residual up to the previous tick)."""
        b3z = q[0] ** 2 - q[1] ** 2 - q[2] ** 2 + q[3] ** 2
        return tuple(self.tau), (0.3, -0.2, self.dT * b3z / VEH.mass)   # horizontal part: drag, ignored

    def advance(self, f, v):
        fv = tuple(fi * vi for fi, vi in zip(f, v))
        T_f, tau_f = wrench_from_thrusts(fv, VEH.arm_length, VEH.yaw_moment_coeff)
        self.tau += self.ba * (-np.asarray(tau_f) - self.tau)
        self.dT += self.bp * (-T_f - self.dT)


fault = st.lists(st.floats(0.0, 0.9), min_size=4, max_size=4)
command = st.lists(st.floats(0.5, 5.3), min_size=4, max_size=4)   # unsaturated (see the saturation tests)


@settings(max_examples=40, deadline=None)
@given(v=fault, cmds=st.lists(command, min_size=1, max_size=6), tilt=st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)),
       ticks=st.integers(20, 200))
def test_exact_recovery_of_v_from_noise_free_residuals(v, cmds, tilt, ticks):
    """For a constant fault and any command sequence (piecewise constant, switching every ``ticks``),
    the estimate equals v at every tick once the regressor is observable (the cross-filtered
    relation is exact, not only in steady state)."""
    fe, syn = make(), SyntheticEstimates()
    q = tilt_q(*tilt)
    n = 0
    for f in cmds:
        for _ in range(ticks):
            tau_hat, u_hat = syn.estimates(q)
            out = fe.step(n * DT, tuple(f), tau_hat, u_hat, q)
            if n > 0 and min(fe.F) >= CFG.min_command:
                assert out.v == pytest.approx(tuple(v), abs=1e-9)
                assert out.residual == pytest.approx(0.0, abs=1e-9)
            syn.advance(f, v)
            n += 1


finite = st.floats(-1e6, 1e6)


@settings(max_examples=60, deadline=None)
@given(cmds=st.lists(st.lists(st.sampled_from([0.0, 5.4, 1e-9, 2.0]), min_size=4, max_size=4), min_size=1, max_size=30),
       tau=st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=30),
       u=st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=30),
       q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda x: sum(a * a for a in x) > 1e-3))
def test_output_is_bounded_for_saturated_or_zero_commands(cmds, tau, u, q):
    n = math.sqrt(sum(a * a for a in q))
    q = tuple(a / n for a in q)
    fe = make()
    for k, f in enumerate(cmds):
        out = fe.step(k * DT, tuple(f), tau[k % len(tau)], u[k % len(u)], q)
        assert all(0.0 <= x <= CFG.v_max for x in out.v)
        assert all(0.0 <= c <= 1.0 for c in out.confidence)
        assert math.isfinite(out.residual) and out.residual >= 0.0
        assert 0.0 <= out.saturation <= 1.0


def test_zero_commands_leave_the_estimate_unobservable_not_undefined():
    fe = make()
    for k in range(400):
        out = fe.step(k * DT, (0.0, 0.0, 0.0, 0.0), (0.1, -0.1, 0.05), (0.0, 0.0, -3.0), (1.0, 0.0, 0.0, 0.0))
    assert out.v == (0.0, 0.0, 0.0, 0.0) and out.confidence == (0.0, 0.0, 0.0, 0.0) and out.events == ()


def test_saturation_holds_the_estimate_and_lowers_the_confidence():
    """While a rotor saturates, the estimates absorb a command mismatch the diagnosis cannot see
    (here a torque offset): the estimate is held instead of following it."""
    cfg = dataclasses.replace(CFG, sat_hold=0.05)          # the hold is optional (default: off)
    fe, syn = make(cfg), SyntheticEstimates()
    q, v = (1.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0)
    f_ok, f_sat = (3.7, 2.6, 2.6, 2.6), (5.4, 2.6, 2.0, 2.6)
    held = None
    for k in range(1000):
        f = f_ok if k < 600 else f_sat
        tau_hat, u_hat = syn.estimates(q)
        if k >= 600:
            tau_hat = (tau_hat[0], tau_hat[1] + 0.02 * (k - 600) / 400, tau_hat[2])
        out = fe.step(k * DT, f, tau_hat, u_hat, q)
        syn.advance(f, v)
        if k == 599:
            assert out.v == pytest.approx(v, abs=1e-6)
        if held is None and out.saturation > cfg.sat_hold:
            held = out.v
        elif held is not None:
            assert out.v == held
            assert max(out.confidence) < 1.0 - cfg.sat_hold
    assert held == pytest.approx(v, abs=0.01)


def _square_symmetries():
    """Rotor permutations p (new rotor p[i] takes old rotor i) that the mixer maps onto a signed
    permutation of the wrench: A P = S A. Returns [(p, S)] (the dihedral group of the square)."""
    l, c = VEH.arm_length, VEH.yaw_moment_coeff
    A = np.array([wrench_col(e, l, c) for e in np.eye(4)]).T
    out = []
    for p in itertools.permutations(range(4)):
        P = np.zeros((4, 4))
        for i, j in enumerate(p):
            P[j, i] = 1.0
        S = A @ P @ np.linalg.inv(A)
        if np.allclose(np.abs(S), np.round(np.abs(S))) and np.allclose(np.abs(S).sum(1), 1.0) and S[0, 0] == \
                pytest.approx(1.0):
            out.append((p, np.round(S)))
    return out


def wrench_col(f, l, c):
    T, tau = wrench_from_thrusts(tuple(f), l, c)
    return (T, *tau)


def test_the_mixer_has_the_symmetry_of_the_square():
    assert len(_square_symmetries()) == 8


@settings(max_examples=15, deadline=None)
@given(v=fault, f=command)
def test_estimate_is_equivariant_under_the_mixers_symmetry(v, f):
    """Relabelling the rotors by a symmetry of Remark 1's mixer (and transforming the torque
    residual accordingly) relabels the estimate the same way."""
    syms = _square_symmetries()
    q = (1.0, 0.0, 0.0, 0.0)

    def run(perm, S):
        fe, syn = make(), SyntheticEstimates()
        fp = [0.0] * 4
        vp = [0.0] * 4
        for i, j in enumerate(perm):
            fp[j], vp[j] = f[i], v[i]
        for k in range(300):
            tau_hat, u_hat = syn.estimates(q)
            out = fe.step(k * DT, tuple(fp), tau_hat, u_hat, q)
            syn.advance(fp, vp)
        return out.v
    base = run((0, 1, 2, 3), np.eye(4))
    for perm, S in syms:
        got = run(perm, S)
        assert all(got[j] == pytest.approx(base[i], abs=1e-9) for i, j in enumerate(perm))


def test_detector_confirms_an_onset_after_the_hold_and_clears_it():
    cfg = DiagnosisParams()
    fe, syn = make(cfg), SyntheticEstimates()
    q, f = (1.0, 0.0, 0.0, 0.0), (2.6, 2.6, 2.6, 2.6)
    t_on, t_off = 5.0, 10.0
    events = []
    for k in range(int(15.0 / DT)):
        t = k * DT
        v = (0.0, 0.0, 0.2, 0.0) if t_on <= t < t_off else (0.0, 0.0, 0.0, 0.0)
        tau_hat, u_hat = syn.estimates(q)
        events += fe.step(t, f, tau_hat, u_hat, q).events
        syn.advance(f, v)
    assert [(e[0], e[1]) for e in events] == [("onset", 2), ("cleared", 2)]
    onset, cleared = events
    assert t_on < onset[3] < t_on + 0.5                     # the run above threshold starts soon after the step
    assert onset[2] - onset[3] == pytest.approx(cfg.hold_s, abs=DT)
    assert onset[4] >= cfg.threshold
    assert t_off < cleared[2] < t_off + 2.0


def test_a_fault_below_the_threshold_and_the_start_up_transient_raise_nothing():
    fe, syn = make(), SyntheticEstimates()
    q, f = (1.0, 0.0, 0.0, 0.0), (2.6, 2.6, 2.6, 2.6)
    events = []
    for k in range(2000):
        tau_hat, u_hat = syn.estimates(q)
        if k < 100:   # start-up transient of the estimators (zero initial filter states): a large spike
            u_hat = (0.0, 0.0, -2.0)
        events += fe.step(k * DT, f, tau_hat, u_hat, q).events
        syn.advance(f, (0.0, 0.5 * CFG.threshold, 0.0, 0.0))
    assert events == []


def test_body_z_projection_sees_the_drag_along_body_z_and_world_z_does_not():
    """With a horizontal drag force and a tilt, the body-z form reads part of the drag as thrust loss."""
    q = tilt_q(0.0, -0.08)                  # pitched into a +x wind
    drag = (0.8 / VEH.mass, 0.0, 0.0)       # 0.8 N along +x: 4 m/s with c_d = 0.05
    res = {}
    for horiz in (True, False):
        fe = make(dataclasses.replace(CFG, drag_horizontal=horiz))
        for k in range(3000):
            fe.step(k * DT, (2.6, 2.6, 2.6, 2.6), (0.0, 0.0, 0.0), drag, q)
        res[horiz] = fe.raw
    assert res[True] == pytest.approx((0.0,) * 4, abs=1e-12)
    b3x = 2.0 * (q[1] * q[3] + q[0] * q[2])
    expected = -VEH.mass * drag[0] * b3x / 4 / 2.6      # the drag's share along b3, a quarter per rotor
    assert res[False] == pytest.approx((expected,) * 4, rel=1e-6) and expected > 0


def test_presets_build_an_estimator():
    for preset in ("paper-sim", "paper-experiment"):
        p = load_preset(preset)
        FaultEstimator(p.vehicle, p.attitude.alpha_a, p.position.alpha_p, 1 / p.attitude.rate_hz, p.diagnosis)


def test_isolation_rule_of_the_diagnosis_envelope():
    from types import SimpleNamespace
    from vtolft_ros.studies.diagnosis_sweep import isolated
    ev = lambda i, t: ("onset", i, t, t - 0.2, 0.05)  # noqa: E731
    assert isolated(SimpleNamespace(diagnosis_events=[ev(0, 10.5)]), {0}, 10.0, 3.0) == (True, pytest.approx(0.5))
    assert isolated(SimpleNamespace(diagnosis_events=[ev(0, 10.5), ev(2, 11.0)]), {0}, 10.0, 3.0)[0] is False
    assert isolated(SimpleNamespace(diagnosis_events=[ev(0, 5.0), ev(0, 10.5)]), {0}, 10.0, 3.0)[0] is False
    assert isolated(SimpleNamespace(diagnosis_events=[ev(0, 13.5)]), {0}, 10.0, 3.0)[0] is False
    assert isolated(SimpleNamespace(diagnosis_events=[ev(0, 10.5)]), {0, 1}, 10.0, 3.0)[0] is False


def test_smallest_isolated_fault_is_just_above_the_threshold_in_still_air():
    from vtolft_ros.core.scenario import load_scenario as load
    from vtolft_ros.studies.diagnosis_sweep import one
    base = load("case2")
    r = one(base, "1", 0.0, 1, 6.0, 3.0, 0.01, 0.3)
    th = base.params.diagnosis.threshold
    assert r["v_min"] is not None and th - 0.01 < r["v_min"] < 2 * th
    assert r["v_fail"] < r["v_min"] and r["delay_at_v_min_s"] <= 3.0
