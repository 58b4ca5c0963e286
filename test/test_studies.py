# SPDX-License-Identifier: Apache-2.0
"""vtolft reproduce / vtolft sweep: the loss-of-tracking criterion, bisection, the sweep's batched runs (equal to
simulate()), the outputs, the Dask path, and a quick reproduce run."""

import csv
import dataclasses
import math

import numpy as np
import pytest

from vtolft_ros.core.mixer import thrusts_from_wrench
from vtolft_ros.core.params import VehicleParams
from vtolft_ros.core.simulation import simulate
from vtolft_ros.errors import ConfigError
from vtolft_ros.studies import sweep as S

DT = 1.0 / 120.0


def _trace(fn, t_end=30.0):
    t = np.arange(0.0, t_end, DT)
    return t, np.array([fn(x) for x in t], float)


# ------------------------------------------------------------------------------------------------
# the loss criterion on known cases

def test_steady_small_error_is_tracking():
    t, e = _trace(lambda x: 0.05)
    r = S.assess_trace(t, e, onset=20.0)
    assert not r["lost"] and r["reason"] == "tracking"
    assert r["tail_mean_m"] == pytest.approx(0.05) and r["max_error_m"] == pytest.approx(0.05)


def test_crash_is_lost():
    t, e = _trace(lambda x: 0.05, t_end=23.0)          # the run ended (crashed) 3 s after the onset
    r = S.assess_trace(t, e, onset=20.0, crashed=True)
    assert r["lost"] and r["reason"] == "crashed"


def test_run_that_ends_early_without_crash_is_incomplete_and_lost():
    t, e = _trace(lambda x: 0.05, t_end=25.0)
    r = S.assess_trace(t, e, onset=20.0)
    assert r["lost"] and r["reason"] == "incomplete"


def test_drift_to_one_metre_is_lost_by_excursion():
    t, e = _trace(lambda x: 0.05 if x < 20 else min(1.0, 0.05 + 0.5 * (x - 20)))
    r = S.assess_trace(t, e, onset=20.0)
    assert r["lost"] and r["reason"] == "excursion"
    # above 0.5 m from t = 20.9 s: decided at the first tick more than 2 s later
    assert 22.9 < r["t_decided_s"] < 22.95


def test_short_excursion_that_recovers_is_tracking_but_a_long_one_is_lost():
    spike = lambda width: (lambda x: 0.8 if 21.0 <= x < 21.0 + width else 0.05)  # noqa: E731
    t, e = _trace(spike(1.9))
    assert not S.assess_trace(t, e, 20.0)["lost"]
    t, e = _trace(spike(2.1))
    assert S.assess_trace(t, e, 20.0)["reason"] == "excursion"


def test_not_recovering_below_threshold_is_lost():
    t, e = _trace(lambda x: 0.05 if x < 20 else 0.35)       # never above 0.5, never back below 0.3
    r = S.assess_trace(t, e, 20.0)
    assert r["lost"] and r["reason"] == "not recovered" and r["tail_mean_m"] == pytest.approx(0.35)
    # the same with the threshold raised is tracking: the criterion is a parameter
    assert not S.assess_trace(t, e, 20.0, crit=S.LossCriterion(recover_error=0.4))["lost"]


def test_errors_before_the_onset_and_after_the_window_do_not_count():
    t, e = _trace(lambda x: 5.0 if (x < 20 or x >= 30) else 0.05, t_end=40.0)
    assert not S.assess_trace(t, e, 20.0)["lost"]


def test_nan_error_counts_as_lost():
    t, e = _trace(lambda x: 0.05 if x < 21 else float("nan"))
    assert S.assess_trace(t, e, 20.0)["lost"]


def test_tracker_over_many_rows_equals_one_row_at_a_time():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 40.0, DT)
    traces = [0.05 + 0.02 * rng.standard_normal(len(t)) for _ in range(6)]
    traces[1][(t > 22) & (t < 25)] = 0.9
    traces[2][t > 26] = 0.4
    traces[3][(t > 15) & (t < 16.5)] = 2.0
    onsets = np.array([10.0, 20.0, 20.0, 14.0, 25.0, 5.0])
    tr = S.LossTracker(onsets, S.LossCriterion())
    rows = np.arange(6)
    E = np.array(traces)
    for i, ti in enumerate(t):
        tr.update(rows, np.full(6, ti), E[:, i])
    lost, reason = tr.finish()
    for k in range(6):
        one = S.assess_trace(t, traces[k], onsets[k])
        assert one["lost"] == lost[k] and one["reason"] == S.REASONS[reason[k]]
    assert [S.REASONS[x] for x in reason[:4]] == ["tracking", "excursion", "not recovered", "tracking"]


def test_criterion_rejects_bad_parameters():
    with pytest.raises(ConfigError):
        S.LossCriterion(lost_error=0.0)
    with pytest.raises(ConfigError):
        S.LossCriterion(window=1.0, recover_span=2.0)


# ------------------------------------------------------------------------------------------------
# bisection

@pytest.mark.parametrize("probes", [1, 3])
def test_bisection_finds_known_thresholds(probes):
    rng = np.random.default_rng(7)
    thr = np.concatenate([[0.0, 0.005, 0.525, 0.985], rng.uniform(0.0, 0.98, 40)])
    calls = []

    def evaluate(jobs, v):
        calls.append(len(jobs))
        return v > thr[jobs]          # monotone: lost above the threshold

    ok, bad, lost0, evals = S.bisect_thresholds(evaluate, len(thr), 0.0, 0.99, 0.01, probes)
    assert not lost0.any()
    assert np.all(ok <= thr + 1e-12) and np.all(bad > thr)
    assert np.all(bad - ok <= 0.01 + 1e-12)
    if probes == 1:
        assert np.all(evals == 1 + math.ceil(math.log2(0.99 / 0.01)))
        assert len(calls) == 8


@pytest.mark.parametrize("lookahead", [2, 3])
def test_bisection_lookahead_gives_the_bisection_result_in_fewer_rounds(lookahead):
    """lookahead L evaluates the next L steps' candidate points in one round, then walks them: v_ok, v_lost,
    lost_at_lo and the evaluations counted equal plain bisection's exactly (lost at 0, censored and ordinary jobs),
    in ceil(8 / L) rounds instead of 8."""
    rng = np.random.default_rng(11)
    thr = np.concatenate([[-0.1, 0.0, 0.005, 0.495, 0.525, 0.985, 1.2], rng.uniform(0.0, 0.98, 60)])
    calls = []

    def evaluate(jobs, v):
        calls.append(len(jobs))
        return v > thr[jobs]

    ref = S.bisect_thresholds(lambda j, v: v > thr[j], len(thr), 0.0, 0.99, 0.01)
    out = S.bisect_thresholds(evaluate, len(thr), 0.0, 0.99, 0.01, lookahead=lookahead)
    for a, b in zip(ref, out):
        np.testing.assert_array_equal(a, b)
    assert out[2][0] and not out[2][1:].any()          # only the job with a negative threshold is lost at 0
    assert len(calls) == math.ceil(8 / lookahead)
    with pytest.raises(ConfigError):
        S.bisect_thresholds(evaluate, 3, probes=3, lookahead=2)


def test_bisection_job_lost_at_zero_gets_zero():
    ok, bad, lost0, evals = S.bisect_thresholds(lambda j, v: np.ones(len(j), bool), 3)
    assert lost0.all() and (ok == 0).all() and (bad == 0).all() and (evals == 1).all()


def test_static_limit_and_fault_sets():
    v = VehicleParams()
    assert S.static_limit(v) == pytest.approx(1 - 1.045 * 9.81 / (4 * 5.4))
    assert round(S.static_limit(v), 3) == 0.525
    # the hover wrench has the unique solution m g / 4 per rotor: the limit is the same for 1 and 1+2
    f = thrusts_from_wrench(v.mass * v.gravity, (0.0, 0.0, 0.0), v.arm_length, v.yaw_moment_coeff)
    assert f == pytest.approx((v.mass * v.gravity / 4,) * 4)
    assert S.static_limit(v, 8.0, 0.05) < S.static_limit(v, 4.0, 0.05) < S.static_limit(v)
    assert S.fault_mask("1") == (1, 0, 0, 0) and S.fault_mask("1+2") == (1, 1, 0, 0) and S.fault_mask("4")[3] == 1
    for bad in ("0", "5", "1+x", ""):
        with pytest.raises(ConfigError):
            S.fault_mask(bad)


# ------------------------------------------------------------------------------------------------
# the sweep's batched runs

SHORT = S.LossCriterion(window=4.0, recover_span=1.0)


def test_sweep_windows_equal_simulate_of_the_equivalent_scenario():
    """Snapshot at the onset + batched window == simulate() of the derived scenario, to 1e-9, same verdict."""
    jobs = [("1", 4.0, 5.0, 2), ("1+2", 0.0, 5.0, 3), ("3", 2.0, 3.0, 4)]
    runner = S.ChunkRunner("proposed", jobs, SHORT)
    v = np.array([0.3, 0.2, 0.95])
    out = runner.evaluate(np.arange(3), v, traces=True)
    for (f, w, on, seed), vv, (t, e), lost in zip(jobs, v, out["traces"], out["lost"]):
        sc = S.derived_scenario(runner.base, f, vv, w, on, seed, duration=on + SHORT.window)
        ref = simulate(sc, controller="proposed")
        ts = ref.pos["t"]
        es = np.linalg.norm(ref.pos["p"] - ref.pos["p0"], axis=1)
        m = ts >= on - 1e-9
        n = len(t)
        assert n > 0 and n <= m.sum()
        np.testing.assert_allclose(t, ts[m][:n], atol=1e-12, rtol=0)
        np.testing.assert_allclose(e, es[m][:n], atol=1e-9, rtol=0)
        assert S.assess_trace(ts, es, on, ref.crashed, SHORT)["lost"] == lost
    assert out["reason"][2] == "crashed"           # 95 % on rotor 3


def test_sweep_runs_on_known_cases():
    """Default criterion (10 s window) after an onset at 10 s: no fault in 4 m/s wind and 20 % on rotor 1 are
    tracked, 95 % on rotor 3 crashes."""
    jobs = [("1", 4.0, 10.0, 2), ("1", 0.0, 10.0, 2), ("3", 0.0, 10.0, 2)]
    runner = S.ChunkRunner("proposed", jobs, S.LossCriterion())
    out = runner.evaluate(np.arange(3), np.array([0.0, 0.2, 0.95]))
    assert list(out["lost"]) == [False, False, True]
    assert out["reason"] == ["tracking", "tracking", "crashed"]
    assert out["max_error_m"][1] < 0.5


def test_sweep_chunk_with_lookahead_equals_plain_bisection():
    """A chunk (two fault sets sharing their v = 0 run, 4 s windows) bisected with lookahead 2 gives the same rows
    as lookahead 1 (v_max, v_lost, reason and error at v_lost, evaluations) in fewer batches; its runs on the path
    are the vehicle-seconds lookahead 1 simulates, up to rows kept until the batch compacts."""
    spec = {"controller": "proposed", "jobs": [("1", 0.0, 5.0, 2), ("1+2", 4.0, 5.0, 2)],
            "criterion": dataclasses.asdict(SHORT), "tol": 0.05}
    one = S.run_chunk(dict(spec, lookahead=1))
    two = S.run_chunk(dict(spec, lookahead=2))
    assert repr(two["rows"]) == repr(one["rows"])          # repr: NaN (no lost run) equals NaN
    assert two["batches"] < one["batches"]
    assert two["vehicle_seconds"] > two["vehicle_seconds_on_path"]
    assert two["vehicle_seconds_on_path"] == pytest.approx(one["vehicle_seconds"], rel=0.2)


def test_sweep_end_to_end_writes_csv_heatmaps_and_summary(tmp_path):
    from vtolft_ros.cli import main
    out = tmp_path / "sw"
    rc = main(["sweep", "--out", str(out), "--controller", "proposed", "pid", "--faults", "1", "--wind", "0",
               "--onset", "5", "--window", "4", "--recover-span", "1", "--tol", "0.1", "--jobs", "1", "--quiet"])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "envelope.csv")))
    assert {r["controller"] for r in rows} == {"proposed", "pid"} and len(rows) == 2
    for r in rows:
        v = float(r["v_max"])
        assert 0.1 < v < float(r["static_limit"]) + 0.01      # tolerates something, not beyond the static limit
        assert float(r["v_lost"]) - v <= 0.1 + 1e-9 and r["nominal_lost"] == "False"
    for c in ("proposed", "pid"):
        assert (out / f"envelope_{c}.png").stat().st_size > 1000
    text = (out / "SUMMARY.md").read_text()
    assert "static hover limit" in text.lower() and "0.525" in text and "## Rotor 1" in text
    assert "vehicle-s per wall-s" in text


def test_sweep_rejects_bad_arguments(tmp_path):
    with pytest.raises(ConfigError):
        S.sweep(tmp_path, controllers=("nope",))
    with pytest.raises(ConfigError):
        S.sweep(tmp_path, controllers=("pid",), fault_sets=("7",))
    with pytest.raises(ConfigError, match="--probes 1"):
        S.sweep(tmp_path, controllers=("pid",), probes=3, lookahead=2)
    with pytest.raises(ConfigError):
        S.ChunkRunner("pid", [("1", 0.0, 5.01, 1)], SHORT)       # not on the loops' common period


def test_dask_local_cluster_runs_the_same_chunks():
    distributed = pytest.importorskip("distributed")
    specs = S.make_specs(["pid"], ["1", "2"], [0.0], [3.0], 1, 2, S.LossCriterion(window=2.0, recover_span=1.0),
                         tol=0.2)
    assert len(specs) == 2 and all(len(s["jobs"]) == 1 for s in specs)
    local = S.run_specs(specs, jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = S.run_specs(specs, dask_address=cluster.scheduler_address)
    key = lambda r: (r["faults"], r["v_max"], r["v_lost"], r["nominal_lost"])  # noqa: E731
    assert sorted(key(r) for res in remote for r in res["rows"]) == sorted(key(r) for res in local for r in res["rows"])
    assert len({res["pid"] for res in remote} - {res["pid"] for res in local}) >= 1   # ran elsewhere


# ------------------------------------------------------------------------------------------------
# reproduce

def test_reproduce_quick_writes_every_section(tmp_path):
    from vtolft_ros.studies.reproduce import reproduce
    res = reproduce(tmp_path / "r", jobs=2, quick=True, bags=False)
    text = res["report"].read_text()
    for head in ("## Verdicts", "## Preset study", "## Table 2", "## Table 4", "## Table 6", "## Case I",
                 "## Over turbulence seeds", "## Fault level", "## Loss-of-tracking check", "## Runs", "## Assumptions"):
        assert head in text, head
    for paper_value in ("1.3193e-04", "0.0255", "2.1616e-04", "10.9094", "7.0984e-04", "0.1375", "2.1712e-04",
                        "10.9161", "0.006", "0.1004", "7.2922", "0.0194", "0.3222", "7.0009", "0.0073", "0.1202",
                        "7.2353", "0.0141", "0.2361", "7.549"):
        assert paper_value in text, paper_value
    assert "--quick" in text and "ERROR" not in text
    verdicts = {v["claim"]: v["verdict"] for v in res["verdicts"]}
    assert set(verdicts.values()) <= {"holds", "marginal", "does not hold", "cannot be checked"}
    assert any("45 %" in c for c in verdicts) and any("CT" in c for c in verdicts)
    # every verdict row says k/N (quick: turbulence off + seed 1, so N = 2 where there is turbulence)
    assert all("holds in" in v["evidence"] for v in res["verdicts"] if not v["claim"].startswith("Section 5"))
    assert any(v["n"] == 2 for v in res["verdicts"] if "n" in v)
    for fig in ("fig_table2.png", "fig_case1.png", "fig_case2.png", "fig_case3-ex1.png", "fig_case3-ex2.png",
                "fig_case3-v45.png"):
        assert (tmp_path / "r" / fig).stat().st_size > 1000
    assert (tmp_path / "r" / "reproduction.json").exists()


def test_reproduce_writes_a_bag_per_run_and_the_v45_variant(tmp_path):
    from vtolft_ros.bag.reader import BagReader
    from vtolft_ros.studies.reproduce import reproduce, v45_scenario
    sc = v45_scenario()
    assert [e[1][0] for e in sc.fault_events()] == [0.0, 0.0, 0.45]          # only v1 at 20 s changed
    res = reproduce(tmp_path / "r", jobs=1, quick=True, bags=True, only=["case1"])
    bags = sorted((tmp_path / "r" / "bags").iterdir())
    assert [b.name for b in bags] == ["case1__nonsingular", "case1__proposed"]
    topics = BagReader(bags[1]).topics
    assert any(t.endswith("/odometry") for t in topics)
    assert "Table 2" in res["report"].read_text()
    with pytest.raises(ConfigError):
        reproduce(tmp_path / "r", jobs=1, quick=True, bags=True, only=["case1"])   # never overwrites bags


def test_verdict_of_counts_and_margins():
    from vtolft_ros.studies.reproduce import verdict_of
    assert verdict_of([0.1, 0.2, 0.05]) == ("holds", 3, 3, 0.05)
    assert verdict_of([0.1, -0.2, 0.05])[0] == "marginal"
    assert verdict_of([-0.1, -0.2, 0.05])[0] == "does not hold"
    assert verdict_of([0.1, None])[1:3] == (1, 1)
    assert verdict_of([])[0] == "cannot be checked"


def test_verdicts_and_the_preset_rule_use_the_same_16_seeds():
    """The preset rule and the verdicts are decided on one seed set, large enough (16 + off) that a preset at the
    edge of the rule shows (over seeds 1-8 the rule picked alpha_p = 0.16 s, which failed CT on seed 13)."""
    from vtolft_ros.studies import presets, reproduce
    assert reproduce.SEEDS == presets.SEEDS
    assert len(set(presets.SEEDS)) >= 16
    assert f"seeds {presets.SEEDS[0]}-{presets.SEEDS[-1]}" in presets.RULE


def test_ct_rows_report_the_runs_whose_ct_is_zero():
    """A CT of 0 (below the threshold for the hold from the start) is counted in the CT rows' evidence."""
    from vtolft_ros.studies.reproduce import _ct_zero_note
    runs = [{"summary": {"ct_s": x}} for x in (0.0, 0.0, 4.2, None)] + [{"error": "x"}]
    assert _ct_zero_note(runs).startswith("CT = 0 in 2/4 runs")
    assert _ct_zero_note([{"summary": {"ct_s": 3.0}}]) == ""
