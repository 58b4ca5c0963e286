# SPDX-License-Identifier: Apache-2.0
"""``vtolft reproduce``: every scenario of the paper's Sections 5 and 6 with the controllers it compares,
one bag per run, and DIR/REPRODUCTION.md with our numbers beside the paper's Tables 2, 4 and 6, figures,
and a verdict per claim.

The runs: :data:`RUNS` (comparison, scenario, controllers; the table in docs/studies.md), in parallel
processes. The report is built from sections, each a function that runs its part and returns its markdown
(add a section by adding a function and a line in :func:`reproduce`):

1. the preset study (vtolft_ros.studies.presets): the rule that picks the working alpha_p / kappa4, and
   every candidate's CT, SD, RMSE, max over seeds;
2. the nominal runs above (one bag each, the scenarios' own turbulence seeds): the paper's tables and figures;
3. the same comparisons over turbulence off + seeds 1-16 (:data:`SEEDS`; scalar core, parallel processes):
   every verdict is decided on all N runs, "holds in k/N" with the worst margin to its threshold
   (:func:`verdict_of`: holds = all N, does not hold = most fail, marginal otherwise);
4. fault-level claims from the envelope (vtolft_ros.studies.fault_level): tolerated v1 by bisection with the
   sweep's loss criterion per seed, and a figure of peak error and recovery time vs v1.

Verdicts use the tracking metrics (vtolft_ros.core.metrics) and, for "loses tracking", the sweep's
loss criterion (vtolft_ros.studies.sweep.LossCriterion) on the 10 s after each fault onset.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
import traceback
from contextlib import suppress
from pathlib import Path

import numpy as np

from ..analysis.diagnosis import reproduction_entry, reproduction_section
from ..bag.sim_bag import write_sim_bag
from ..core.params import check_conditions
from ..core.scenario import load_preset, load_scenario
from ..core.schedule import Schedule, validate_fault
from ..core.simulation import simulate
from ..errors import ConfigError
from . import fault_level as FL, presets, run_all
from .presets import seed_variants
from .sweep import LossCriterion, assess_trace

# the paper's numbers, exactly as printed
PAPER = {
    "table2": {"proposed": {"md": 1.3193e-4, "sd": 0.0255, "mt": 2.1616e-4, "ec": 10.9094},
               "observer": {"md": 7.0984e-4, "sd": 0.1375, "mt": 2.1712e-4, "ec": 10.9161}},
    "table4": {"proposed": {"md": 0.0060, "sd": 0.1004, "ct": 3, "ec": 7.2922},
               "pid": {"md": 0.0194, "sd": 0.3222, "ct": 8, "ec": 7.0009}},
    "table6": {"case3-ex1": {"md": 0.0073, "sd": 0.1202, "ct": 3, "ec": 7.2353},
               "case3-ex2": {"md": 0.0141, "sd": 0.2361, "ct": 3, "ec": 7.5490}},
}

RUNS = (
    ("table2", "paper-sim", ("proposed", "observer")),
    ("case1", "case1", ("proposed", "nonsingular")),
    ("case2", "case2", ("proposed", "pid")),
    ("case3-ex1", "case3-ex1", ("proposed", "pid")),
    ("case3-ex2", "case3-ex2", ("proposed", "pid")),
    ("case3-v45", "case3-v45", ("proposed", "pid")),
)
TITLES = {"table2": "Section 5 simulation (Table 2): proposed vs observer",
          "case1": "Case I (Table 3 faults, no wind): proposed vs nonsingular",
          "case2": "Case II (Table 3 faults, 4 m/s wind; Table 4): proposed vs PID",
          "case3-ex1": "Case III example 1 (v1 = 35 % from 20 s, wind; Table 6)",
          "case3-ex2": "Case III example 2 (v1 = 30 %, v2 = 15 % from 20 s, wind; Table 6)",
          "case3-v45": "Case III with v1 = 45 % from 20 s (the paper: the proposed controller fails)"}
QUICK_DURATION = {"paper-sim": 12.0}      # s; every other scenario: 24 s in --quick
QUICK_DEFAULT = 24.0
ENERGY_TOL = 0.05                           # "similar energy": EC within 5 %


def v45_scenario():
    """case3-ex1 with rotor 1's 35 % loss from 20 s raised to 45 % (derived programmatically)."""
    base = load_scenario("case3-ex1")
    hit = [abs(val[0] - 0.35) < 1e-12 for _t, val, _r in base.fault_schedule.entries]
    entries = [{"t": t, "value": [0.45, *val[1:]] if h else list(val), "ramp": ramp}
               for (t, val, ramp), h in zip(base.fault_schedule.entries, hit)]
    if sum(hit) != 1:
        raise RuntimeError("case3-ex1 no longer has exactly one v1 = 0.35 entry; update v45_scenario()")
    return dataclasses.replace(base, name="case3-v45",
                               description="case3-ex1 with v1 = 45 % from 20 s (derived by vtolft reproduce)",
                               fault_schedule=Schedule(entries, (0, 0, 0, 0), validate_fault, "case3-v45.faults"))


def load(name):
    return v45_scenario() if name == "case3-v45" else load_scenario(name)


def _assess(res, onset: float) -> dict:
    """The sweep's loss criterion on the |e| of an in-process run ``res`` after ``onset``."""
    return assess_trace(res.pos["t"], np.linalg.norm(res.pos["p"] - res.pos["p0"], axis=1), onset, res.crashed)


def _run_one(item: dict) -> dict:
    """Worker: simulate one (scenario, controller), write its bag, return summary + compact series."""
    t0 = time.perf_counter()
    out = {"key": item["key"], "scenario": item["scenario"], "controller": item["controller"]}
    try:
        sc = load(item["scenario"])
        dur = min(sc.duration, QUICK_DURATION.get(sc.name, QUICK_DEFAULT)) if item.get("quick") else sc.duration
        rep = check_conditions(sc.params, sc.a0_bar(), item["controller"])
        out["condition_violations"] = list(rep.violations)
        res = simulate(sc, controller=item["controller"], duration=dur)
        out["summary"] = res.summary()
        out["diagnosis"] = reproduction_entry(res, sc, item["out"], item["key"], item["controller"])
        out["faults"] = [(float(t), tuple(v)) for t, v in res.faults]
        out["fault_events"] = [(float(t), tuple(v)) for t, v in sc.fault_events() if t > 0]
        out["t"], out["e"] = res.pos["t"], res.pos["p"] - res.pos["p0"]
        out["loss"] = [dict(onset_s=float(on), fault=list(v), **_assess(res, on)) for on, v in out["fault_events"]]
        out["duration_s"] = res.duration_s
        out["scenario_duration_s"] = dur
        out["steady_state_start"] = sc.steady_state_start
        out["ct"] = {"threshold_m": sc.ct_threshold, "hold_s": sc.ct_hold}
        if item.get("bags"):
            try:
                bag = Path(item["out"]) / "bags" / f"{item['key']}__{item['controller']}"
                out["bag"] = str(write_sim_bag(res, sc, bag))
            except Exception as exc:      # noqa: BLE001 - reported in the report, the numbers stand
                out["bag_error"] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:              # noqa: BLE001
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc()
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------------
# section 3: the comparisons over turbulence seeds

SEEDS = presets.SEEDS                       # 1-16, plus turbulence off: the preset rule's seeds
QUICK_SEEDS = (1,)


def _seed_run(item: dict) -> dict:
    """Worker: one (scenario variant, controller) in the scalar core; summary and loss assessments only."""
    out = {"key": item["key"], "controller": item["controller"], "seed": item["seed"]}
    try:
        sc = dict(seed_variants(load(item["scenario"]), item["seeds"]))[item["seed"]]
        dur = min(sc.duration, QUICK_DURATION.get(sc.name, QUICK_DEFAULT)) if item.get("quick") else sc.duration
        res = simulate(sc, controller=item["controller"], duration=dur)
        sm = res.summary()
        out["summary"] = {k: sm[k] for k in ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s", "crashed",
                                              "crash_reason")}
        out["loss"] = [dict(onset_s=float(on), **_assess(res, on)) for on, _v in sc.fault_events() if on > 0]
    except Exception as exc:              # noqa: BLE001 - reported in the report
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def run_seeds(runs, jobs: int, seeds, quick: bool = False, progress=None) -> dict:
    """{(key, controller): [per-variant results]} for every comparison of ``runs`` over turbulence off + ``seeds``
    (scenarios without turbulence: their one run)."""
    items = []
    for key, scn, ctrls in runs:
        labels = [lab for lab, _v in seed_variants(load(scn), seeds)]
        items += [{"key": key, "scenario": scn, "controller": c, "seed": lab, "seeds": tuple(seeds), "quick": quick}
                  for c in ctrls for lab in labels]        # the longest (paper-sim) first, as in RUNS
    out: dict = {}
    for r in run_all(_seed_run, items, jobs, progress):
        out.setdefault((r["key"], r["controller"]), []).append(r)
    return out


def verdict_of(margins) -> tuple:
    """(verdict, k, N, worst margin) from per-run margins (> 0: the claim holds in that run; None: not checkable).
    holds = all N hold; does not hold = most (more than half) fail; marginal otherwise."""
    ms = [m for m in margins if m is not None and not (isinstance(m, float) and math.isnan(m))]
    n = len(ms)
    if n == 0:
        return "cannot be checked", 0, 0, None
    k = sum(1 for m in ms if m > 0)
    return ("holds" if k == n else "does not hold" if n - k > n / 2 else "marginal"), k, n, min(ms)


def _by_seed(runs):
    return {r["seed"]: r for r in (runs or []) if "summary" in r}


def _pair_margins(S, ka, kb, fn):
    """Margins of fn(summary_a, summary_b) for every seed both comparisons ran."""
    a, b = _by_seed(S.get(ka)), _by_seed(S.get(kb))
    return [fn(a[s]["summary"], b[s]["summary"]) for s in a if s in b]


def _better_margin(a, b):
    """Margin of 'a tracks better than b' in one run: the smallest of b - a over SD, RMSE and max (m);
    a crashed a: -inf; b crashed (a not): +inf."""
    if a["crashed"]:
        return -math.inf
    if b["crashed"]:
        return math.inf
    vals = [(b[k] - a[k]) for k in ("sd_m", "rmse_m", "max_error_m") if a[k] is not None and b[k] is not None]
    return min(vals) if vals else None


def _energy_margin(a, b):
    if a["crashed"] or b["crashed"] or not a["ec_n"] or not b["ec_n"]:
        return None
    return ENERGY_TOL - abs(a["ec_n"] / b["ec_n"] - 1.0)


def _loss_margin(run, onset, expect_lost):
    """Margin of 'keeps tracking' (expect_lost False) or 'loses tracking' (True) after ``onset``: for a run
    that tracks, recover_error - (mean |e| over the window's last 2 s); lost: minus the distance past the
    criterion (-inf for a crash). Sign flipped for 'loses'."""
    crit = LossCriterion()
    L = next((x for x in run.get("loss", []) if abs(x["onset_s"] - onset) < 1e-6), None)
    if L is None or L["reason"] == "incomplete":
        return None
    if L["reason"] == "crashed":
        m = -math.inf
    elif L["reason"] == "excursion":
        m = -(L["max_error_m"] - crit.lost_error)
    else:
        m = crit.recover_error - L["tail_mean_m"]
    return -m if expect_lost else m


def _ct_margin(run, lo, hi):
    ct = run["summary"]["ct_s"]
    return -math.inf if run["summary"]["crashed"] or ct is None else min(ct - lo, hi - ct)


def _ct_zero_note(runs) -> str:
    """The runs whose CT is 0: abs(e) stayed below the threshold for the hold from the start (the runs start on the
    reference), which the CT definition counts as converged even if abs(e) exceeds the threshold later."""
    rr = [r["summary"] for r in runs if "summary" in r]
    zero = sum(1 for x in rr if x["ct_s"] == 0.0)
    if not zero:
        return ""
    return (f"CT = 0 in {zero}/{len(rr)} runs (abs(e) below 0.1 m for the first 1 s from the start on the reference; "
            "CT as defined, abs(e) may exceed 0.1 m later)")


def _fmt_margin(m, unit):
    if m is None:
        return "n/a"
    if math.isinf(m):
        return "+inf (the other run crashed)" if m > 0 else "-inf (crashed)"
    return f"{m:+.3f} {unit}"


def seed_verdicts(S: dict, F: dict | None) -> list:
    """Every claim over the seed runs ``S`` (and the fault-level results ``F``): rows with k/N and margins."""
    V = []

    def add(claim, margins, unit, threshold, note=""):
        v, k, n, worst = verdict_of(margins)
        V.append({"claim": claim, "verdict": v, "k": k, "n": n, "worst_margin": worst,
                  "evidence": f"holds in {k}/{n}; worst margin {_fmt_margin(worst, unit)} ({threshold})"
                              + (f"; {note}" if note else "")})

    better = "margin = min over SD, RMSE, max of (other - proposed)"
    add("Table 2: the proposed controller tracks better than the observer baseline",
        _pair_margins(S, ("table2", "proposed"), ("table2", "observer"), _better_margin), "m", better)
    add("Table 2: with similar energy (EC within 5 %)",
        _pair_margins(S, ("table2", "proposed"), ("table2", "observer"), _energy_margin), "", "margin = 0.05 - |EC ratio - 1|")
    add("Case I: the proposed controller tracks better than the nonsingular (no-estimator) one",
        _pair_margins(S, ("case1", "proposed"), ("case1", "nonsingular"), _better_margin), "m", better,
        "Case I has no wind: one deterministic run")
    ns = list(_by_seed(S.get(("case1", "nonsingular"))).values())
    add("Case I: the nonsingular controller loses tracking after the faults",
        [max((m for m in (_loss_margin(r, 10.0, True), _loss_margin(r, 20.0, True)) if m is not None), default=None)
         for r in ns], "m", "after either fault; margin = distance past the loss criterion", "one deterministic run")
    pr = list(_by_seed(S.get(("case1", "proposed"))).values())
    add("Case I: the proposed controller keeps tracking through the Table 3 faults",
        [min((m for m in (_loss_margin(r, 10.0, False), _loss_margin(r, 20.0, False)) if m is not None), default=None)
         for r in pr], "m", "both faults; margin = 0.3 m - mean |e| of the window's last 2 s", "one deterministic run")
    for key, txt in (("case2", "Case II (Table 4)"), ("case3-ex1", "Case III example 1 (v1 = 35 %)"),
                     ("case3-ex2", "Case III example 2 (v1 = 30 %, v2 = 15 %)")):
        add(f"{txt}: the proposed controller tracks better than PID (SD, RMSE and max)",
            _pair_margins(S, (key, "proposed"), (key, "pid"), _better_margin), "m", better)
        prop = list(_by_seed(S.get((key, "proposed"))).values())
        pid = list(_by_seed(S.get((key, "pid"))).values())
        add(f"{txt}: the proposed controller keeps tracking after the 20 s fault",
            [_loss_margin(r, 20.0, False) for r in prop], "m", "margin = 0.3 m - mean |e| of the window's last 2 s")
        if key == "case2":
            add("Case II: PID completes the run without losing tracking (implied by Table 4)",
                [_loss_margin(r, 20.0, False) for r in pid], "m", "margin = 0.3 m - mean |e| of the window's last 2 s")
            add("Case II: with similar energy (the paper: +4.16 %; EC within 5 %)",
                _pair_margins(S, (key, "proposed"), (key, "pid"), _energy_margin), "", "margin = 0.05 - |EC ratio - 1|")
        else:
            add(f"{txt}: PID loses tracking after the 20 s fault",
                [_loss_margin(r, 20.0, True) for r in pid], "m", "margin = distance past the loss criterion")
        add(f"{txt}: the proposed controller converges within 2x of the paper's CT (3 s)",
            [_ct_margin(r, -math.inf, 2 * 3.0) for r in prop], "s", "CT <= 6 s; margin = 6 s - CT", _ct_zero_note(prop))
        if key == "case2":
            add("Case II: PID converges within 2x of the paper's CT (8 s)",
                [_ct_margin(r, 8.0 / 2, 2 * 8.0) for r in pid], "s", "4 s <= CT <= 16 s; margin to the nearer end")
            add("Case II: the proposed controller converges faster than PID (paper: 3 s vs 8 s)",
                _pair_margins(S, (key, "proposed"), (key, "pid"),
                              lambda a, b: (b["ct_s"] if b["ct_s"] is not None else math.inf)
                              - (a["ct_s"] if a["ct_s"] is not None else math.inf)
                              if a["ct_s"] is not None or b["ct_s"] is not None else None),
                "s", "margin = CT_PID - CT_proposed", _ct_zero_note(prop))
    for c, kind, lim, txt in (
            ("proposed", "tolerates", 0.35, "the proposed controller tolerates v1 = 35 % (Case III ex. 1)"),
            ("proposed", "loses", 0.45, "the proposed controller fails when v1 reaches 45 % (Section 6.2.3)"),
            ("pid", "tolerates", 0.30, "PID tolerates v1 = 30 % (Case II, implied by Table 4)"),
            ("pid", "loses", 0.35, "PID loses tracking at v1 = 35 % (Section 6.2.3)")):
        th = (F or {}).get(c, {}).get("thresholds", [])
        if kind == "tolerates":
            ms, thr = [t["v_max"] - lim for t in th], f"margin = tolerated v1 - {lim:g}"
        else:
            ms, thr = [lim - t["v_lost"] for t in th], f"margin = {lim:g} - smallest lost v1"
        add(f"Fault level: {txt}", ms, "", f"bisection to 0.01; {thr}",
            "tolerated v1 over seeds: " + (f"{min(t['v_max'] for t in th):.3f}-{max(t['v_max'] for t in th):.3f}"
                                           if th else "n/a (not run)"))
    return V


def seeds_table(S: dict) -> list:
    L = ["| comparison | controller | N | SD (m) min-max | RMSE (m) | max abs(e) (m) | CT (s) | crashed |",
         "|---|---|---|---|---|---|---|---|"]
    for (key, c), runs in S.items():
        rr = [r["summary"] for r in runs if "summary" in r]
        if not rr:
            continue

        def span(k, spec=".4f"):
            v = [x[k] for x in rr if x[k] is not None]
            return f"{min(v):{spec}}-{max(v):{spec}}" if v else "n/a"
        never = sum(1 for x in rr if x["ct_s"] is None)
        L.append(f"| {key} | {c} | {len(rr)} | {span('sd_m')} | {span('rmse_m')} | {span('max_error_m')} | "
                 f"{span('ct_s', '.2f')}{f' ({never} never)' if never else ''} | {sum(x['crashed'] for x in rr)} |")
    return L


# ------------------------------------------------------------------------------------------------

def _fmt(x, spec=".4g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _cell(text) -> str:
    """Text safe inside a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _m(run, k):
    return None if run is None or "summary" not in run else run["summary"].get(k)


def _mt_verdict(R) -> list:
    """The Section 5 claim (control computation negligible against the loop periods) from the single runs ``R``."""
    mts = [(_m(r, "mt_position_us") or 0.0) + (_m(r, "mt_attitude_us") or 0.0)
           for (k, c), r in R.items() if c == "proposed" and r and "summary" in r]
    if not mts:
        return []
    worst = max(mts)
    return [{"claim": "Section 5: the control computation is negligible against the 200 Hz / 120 Hz loop periods",
             "verdict": "holds" if worst < 0.1 * 5000.0 else "does not hold",
             "evidence": f"mean position + attitude step at most {worst:.1f} us here (Python, this machine) vs the "
                         "5000 us attitude period; the paper's MT (216 us, MATLAB?) is not comparable across hardware"}]


# ------------------------------------------------------------------------------------------------
# figures

def _figure(path, runs, title):
    """Error per axis and |e| vs time for the runs of one comparison (the paper's Figs. 3, 9, 14, 17, 18)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 8), dpi=100, layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    onsets = set()
    for r in runs:
        if "t" not in r:
            continue
        t, e = np.asarray(r["t"]), np.asarray(r["e"])
        lab = r["controller"] + (" (crashed)" if r["summary"]["crashed"] else "")
        for i in range(3):
            axes[i].plot(t, e[:, i], lw=0.9, label=lab)
        axes[3].plot(t, np.linalg.norm(e, axis=1), lw=0.9, label=lab)
        onsets.update(on for on, _v in r.get("fault_events", []))
    for ax, lab in zip(axes, ("$e_x$ (m)", "$e_y$ (m)", "$e_z$ (m)", "$|e|$ (m)")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        for on in sorted(onsets):
            ax.axvline(on, color="tab:red", ls="--", lw=0.8, alpha=0.7)
    axes[3].axhline(LossCriterion().lost_error, color="0.4", ls=":", lw=0.8, label="0.5 m (loss criterion)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].legend(loc="upper right", fontsize=8)
    axes[3].set_xlabel("time (s); dashed red: fault onsets")
    axes[0].set_title(title)
    fig.savefig(path)


# ------------------------------------------------------------------------------------------------
# report

def _table2(R):
    L = ["| strategy | MD (m) ours | MD paper | SD (m) ours | SD paper | MT (s) ours: pos + att step | MT paper | "
         "EC (N) ours | EC paper | RMSE (m) ours | max abs(e) (m) ours |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in ("proposed", "observer"):
        r, P = R.get(("table2", c)), PAPER["table2"][c]
        mt = ((_m(r, "mt_position_us") or 0) + (_m(r, "mt_attitude_us") or 0)) * 1e-6 if r and "summary" in r else None
        L.append(f"| {c} | {_fmt(_m(r, 'md_m'))} | {P['md']:.4e} | {_fmt(_m(r, 'sd_m'))} | {P['sd']} | {_fmt(mt)} | "
                 f"{P['mt']:.4e} | {_fmt(_m(r, 'ec_n'), '.4f')} | {P['ec']} | {_fmt(_m(r, 'rmse_m'))} | "
                 f"{_fmt(_m(r, 'max_error_m'))} |")
    return L


def _table46(R, rows):
    L = ["| run | MD (m) ours | MD paper | SD (m) ours | SD paper | CT (s) ours | CT paper | EC (N) ours | EC paper | "
         "RMSE (m) ours | max abs(e) (m) ours |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, key, c, P in rows:
        r = R.get((key, c))
        Ps = P or {}
        L.append(f"| {label} | {_fmt(_m(r, 'md_m'))} | {Ps.get('md', '-')} | {_fmt(_m(r, 'sd_m'))} | {Ps.get('sd', '-')} | "
                 f"{_fmt(_m(r, 'ct_s'), '.2f')} | {Ps.get('ct', '-')} | {_fmt(_m(r, 'ec_n'), '.4f')} | {Ps.get('ec', '-')} | "
                 f"{_fmt(_m(r, 'rmse_m'))} | {_fmt(_m(r, 'max_error_m'))} |")
    return L


def _assumptions(quick: bool):
    shipped = load_preset("paper-experiment")
    A = [
        "Wind: the paper's wind model (its ref. [34]) is not available. Wind acts through air-relative quadratic "
        "drag d_t = -c_d (v - w)|v - w| with c_d = 0.05 N s^2/m^2 (preset `plant.drag_coefficient`); no disturbance "
        "torque. Section 5: 2 m/s mean wind along +x plus first-order Dryden turbulence (sigma 0.3/0.3/0.15 m/s, "
        "seed 1). Cases II-III: the 'fan' is a 4 m/s mean wind along +x from t = 0 with light turbulence (sigma "
        "0.3/0.3/0.15 m/s, L 50/50/20 m, seed 2), everywhere (the real fan's wind field is local and unknown).",
        "Presets: `paper-sim` is the paper's Section 5 gains; u_bar = 4 m/s^2 and delta_u_bar = 0.1 m/s^2 are our "
        "choice (not printed). Section 6 runs use the WORKING preset `paper-experiment`, which differs from the "
        "printed gains (`paper-experiment-printed`) in two values chosen by the preset study above: attitude.k4 "
        f"5 -> {shipped.attitude.k4:g} (k4 Ts/J = 3.9 makes the 200 Hz attitude loop unstable) and position.alpha_p "
        f"4 -> {shipped.position.alpha_p:g} s (a 4 s filter crashes in every wind run). Observer baseline: L_p = 0.6, "
        "L_a = 2 as printed.",
        "PID baseline: PX4-style cascade (vtolft_ros.core.pid) with the paper's gains read as PX4 normalised "
        "gains, converted to SI with acc_scale = 4 f_max / m = 20.67 m/s^2 per unit thrust (= g / hover thrust) "
        "and torque units (l f_max, l f_max, 2 C f_max) = (1.215, 1.215, 0.896) N m; tilt limit 35 deg, rate "
        "integrator limit 0.3, PX4 anti-windup. The paper's PID implementation details are not given.",
        "Initial state of the experiments: on the ground below p0(0), p(0) = [0.5, 0, 0] m, level (the paper "
        "does not give the experiments' initial state). Section 5: p(0) = [0, -2, 0] m, roll 20 deg, as printed; "
        "the plant has ground contact, so the run starts on the ground.",
        "Metrics (the paper defines none): MD/SD = mean/std of the pooled signed error components over t >= 10 s; "
        "CT = first time |e| < 0.1 m for at least 1 s; EC = mean total actual rotor thrust (N); MT = mean wall "
        "time of one position + one attitude step of our Python implementation. The paper's experimental EC "
        "values (7.0-7.5 N) are below m g = 10.25 N, which no hovering vehicle can do: our EC cannot match them.",
        "Loss of tracking ('loses tracking', 'fails'): the sweep's criterion on the 10 s after a fault onset: "
        + LossCriterion().describe() + ".",
        "v1 = 45 %: case3-ex1 with its 20 s rotor-1 entry raised from 0.35 to 0.45 (derived in code, "
        "`vtolft_ros.studies.reproduce.v45_scenario`); everything else as case3-ex1.",
        "No sensor noise, estimation or delays (full state, as the paper's Section 2.2 assumes); ideal motors "
        "(no lag); the plant integrates with RK4 at 600 Hz, the loops run at 120 / 200 Hz.",
    ]
    if quick:
        A.insert(0, f"**--quick**: durations cut to {QUICK_DURATION['paper-sim']:g} s (paper-sim) and "
                    f"{QUICK_DEFAULT:g} s (Section 6): the numbers are NOT comparable with the paper's and most "
                    "verdicts cannot be checked.")
    return A


def write_report(out: Path, R: dict, verdicts, quick: bool, wall: float, jobs: int, figures: dict,
                 sections: dict | None = None, times: dict | None = None, seeds=SEEDS) -> Path:
    """REPRODUCTION.md. ``sections``: markdown blocks by name ("preset_study", "seeds", "fault_level", and any
    other a later section adds: unknown names are appended before the runs table)."""
    sections = dict(sections or {})
    L = ["# Reproduction of the paper's Sections 5 and 6", "",
         f"Generated by `vtolft reproduce{' --quick' if quick else ''}` in {wall:.1f} s wall on {jobs} process(es)"
         + (" (" + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()) + ")" if times else "") + ". "
         "Every nominal run is an in-process closed loop (vtolft_ros.core.simulation) and is saved as a bag under "
         "`bags/` (`vtolft analyze bags/<run>` re-derives its metrics); the verdicts are decided over turbulence "
         "seeds (section 'Over turbulence seeds').", ""]
    L += ["## Verdicts", "",
          "Each claim is decided on every run of its comparison: turbulence off and seeds "
          f"{', '.join(map(str, seeds))} (N = 1 for the windless Case I). **holds**: in all N "
          "runs, with the worst margin to the claim's threshold shown; **marginal**: in at least half but not all; **does not "
          "hold**: fails in more than half.", "",
          "| claim | verdict | holds in k/N, worst margin (threshold) |", "|---|---|---|"]
    L += [f"| {_cell(v['claim'])} | **{v['verdict']}** | {_cell(v['evidence'])} |" for v in verdicts]
    if "preset_study" in sections:
        L += [""] + sections.pop("preset_study")
    L += ["", "## Table 2 (Section 5 simulation): ours beside the paper's", "",
          "Nominal runs (the scenarios' own turbulence seed); the spread over seeds is in 'Over turbulence seeds'.",
          ""] + _table2(R)
    L += ["", "Figure: " + (f"![table2]({figures['table2']})" if "table2" in figures else "(not drawn)"), ""]
    L += ["## Table 4 (Case II): ours beside the paper's", ""]
    L += _table46(R, [("proposed", "case2", "proposed", PAPER["table4"]["proposed"]),
                      ("PID", "case2", "pid", PAPER["table4"]["pid"])])
    L += ["", "Figure: " + (f"![case2]({figures['case2']})" if "case2" in figures else "(not drawn)"), ""]
    L += ["## Table 6 (Case III, proposed): ours beside the paper's", ""]
    L += _table46(R, [("ex.1 proposed", "case3-ex1", "proposed", PAPER["table6"]["case3-ex1"]),
                      ("ex.1 PID (not in the paper's table)", "case3-ex1", "pid", None),
                      ("ex.2 proposed", "case3-ex2", "proposed", PAPER["table6"]["case3-ex2"]),
                      ("ex.2 PID (not in the paper's table)", "case3-ex2", "pid", None)])
    L += ["", *(f"![{k}]({figures[k]})" for k in ("case3-ex1", "case3-ex2") if k in figures)]
    L += ["", "## Case I (no table in the paper) and v1 = 45 %", ""]
    L += _table46(R, [("Case I proposed", "case1", "proposed", None), ("Case I nonsingular", "case1", "nonsingular", None),
                      ("v1 = 45 % proposed", "case3-v45", "proposed", None), ("v1 = 45 % PID", "case3-v45", "pid", None)])
    L += ["", *(f"![{k}]({figures[k]})" for k in ("case1", "case3-v45") if k in figures)]
    for name in ("seeds", "fault_level"):
        if name in sections:
            L += [""] + sections.pop(name)
    for _name, block in sections.items():      # sections added later (robustness, fault diagnosis, ...)
        L += [""] + block
    L += ["", "## Loss-of-tracking check after each fault onset (nominal runs)", "",
          "| run | controller | onset (s) | new fault v | outcome | max abs(e) in window (m) | mean abs(e), last 2 s (m) |",
          "|---|---|---|---|---|---|---|"]
    L += [f"| {k} | {c} | {Lo['onset_s']:g} | {Lo['fault']} | {Lo['reason']} | {_fmt(Lo['max_error_m'], '.3f')} | "
          f"{_fmt(Lo['tail_mean_m'], '.3f')} |" for (k, c), r in R.items() for Lo in (r or {}).get("loss", [])]
    L += ["", *reproduction_section(R)]
    L += ["", "## Runs", "", "| run | controller | duration (s) | end | bag | wall (s) |", "|---|---|---|---|---|---|"]
    for (k, c), r in R.items():      # every run has a result (an error is one)
        if "error" in r:
            L.append(f"| {k} | {c} | - | ERROR: {r['error']} | - | {r['wall_s']:.1f} |")
            continue
        bag = Path(r["bag"]).relative_to(out) if r.get("bag") else ("not written: " + r.get("bag_error", "--no-bags"))
        L.append(f"| {k} | {c} | {r['duration_s']:.1f} | {r['summary']['end_reason']} | {bag} | {r['wall_s']:.1f} |")
        L += [f"|  | | | condition violated: {viol} | | |" for viol in r.get("condition_violations", [])]
    L += ["", "## Assumptions that differ from (or are missing in) the paper", ""]
    L += [f"- {a}" for a in _assumptions(quick)] + [""]
    path = out / "REPRODUCTION.md"
    path.write_text("\n".join(L))
    return path


def section_preset_study(out: Path, jobs: int, quick: bool, progress=None, seeds=SEEDS):
    """Section 1: the preset study (skipped in --quick)."""
    if quick:
        return None, ["## Preset study", "", "Skipped in --quick (run `vtolft reproduce` without --quick)."]
    st = presets.preset_study(jobs=jobs, seeds=seeds, progress=progress)
    lines = presets.markdown(st)
    ch = st["chosen"]
    shipped = load_preset("paper-experiment")
    if ch is not None and (ch["alpha_p"], ch["k4"]) == (shipped.position.alpha_p, shipped.attitude.k4):
        lines.append(f"The shipped working preset `paper-experiment` has these values (alpha_p = "
                     f"{shipped.position.alpha_p:g} s, kappa4 = {shipped.attitude.k4:g}).")
    else:
        lines.append(f"**WARNING: the shipped preset `paper-experiment` (alpha_p = {shipped.position.alpha_p:g} s, "
                     f"kappa4 = {shipped.attitude.k4:g}) is NOT the rule's choice.**")
    return st, lines


def section_fault_level(out: Path, jobs: int, quick: bool, seeds=SEEDS):
    """Section 4: tolerated v1 per seed for proposed and PID, and the figure (skipped in --quick)."""
    if quick:
        return None, ["## Fault level (envelope)", "", "Skipped in --quick."]
    ctrls = ("proposed", "pid")
    F = {r["controller"]: r for r in run_all(functools.partial(FL.run, seeds=seeds), ctrls, jobs)}
    L = ["## Fault level (envelope): tolerated rotor-1 loss in Case III", "",
         "Case III (4 m/s wind, v3 = 10 %, v4 = 15 % from 10 s); at 20 s the faults become (v1, 0, 0, 0) as in the "
         "scenarios; tolerated v1 by bisection "
         "(tolerance 0.01) with the sweep's loss criterion (" + LossCriterion().describe() + "), for turbulence off "
         f"and seeds {', '.join(map(str, seeds))} (vtolft_ros.studies.fault_level).", "",
         "| controller | tolerated v1 (min-median-max over seeds) | lost at (min-max) | paper |", "|---|---|---|---|"]
    paper = {"proposed": "tolerates 35 % (ex. 1), fails at 45 %", "pid": "completes Case II (30 %), loses tracking at 35 %"}
    for c in ctrls:
        th = F[c]["thresholds"]
        vm = sorted(t["v_max"] for t in th)
        vl = [t["v_lost"] for t in th]
        L.append(f"| {c} | {vm[0]:.3f} - {float(np.median(vm)):.3f} - {vm[-1]:.3f} | {min(vl):.3f} - {max(vl):.3f} | "
                 f"{paper[c]} |")
    L += ["", "| v1 | " + " | ".join(f"{c} peak abs(e) (m) / recovery (s) / lost k/N" for c in ctrls) + " |",
          "|---|" + "---|" * len(ctrls)]
    vs = sorted({g["v"] for g in F[ctrls[0]]["grid"]})
    for v in vs:
        cells = []
        for c in ctrls:
            g = [x for x in F[c]["grid"] if x["v"] == v]
            pk = [x["peak_m"] for x in g]
            rc = [x["recovery_s"] for x in g if not math.isnan(x["recovery_s"])]
            rec = f"{min(rc):.1f}-{max(rc):.1f}" if rc else "never"
            if rc and len(rc) < len(g):
                rec += f" ({len(g) - len(rc)} never)"
            cells.append(f"{min(pk):.3f}-{max(pk):.3f} / {rec} / {sum(x['lost'] for x in g)}/{len(g)}")
        L.append(f"| {v:.2f} | " + " | ".join(cells) + " |")
    try:
        FL.figure(out / "fig_fault_level.png", F)
        L += ["", "![fault level](fig_fault_level.png)"]
    except Exception as exc:   # noqa: BLE001 - a figure must not lose the report
        L += ["", f"(figure not drawn: {exc})"]
    return F, L


def reproduce(out: Path, jobs: int | None = None, quick: bool = False, bags: bool = True, progress=None,
              only=None, seeds=None, preset_study: bool = True) -> dict:
    """Run the sections (``only``: a subset of the RUNS keys, for tests: then no preset study and no fault
    level; ``seeds``: the turbulence seeds of sections 1, 3, 4, default :data:`SEEDS`; ``preset_study`` False
    skips section 1) and write the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if bags and (out / "bags").exists() and any((out / "bags").iterdir()):
        raise ConfigError(f"{out / 'bags'} already holds bags; choose a new --out (bags are never overwritten)")
    if only is not None:
        unknown = set(only) - {k for k, _s, _c in RUNS}
        if unknown:
            raise ConfigError(f"unknown comparison(s) {sorted(unknown)}; known: {[k for k, _s, _c in RUNS]}")
    runs = [r for r in RUNS if only is None or r[0] in only]
    n = jobs or os.cpu_count() or 1
    wall0 = time.perf_counter()
    times = {}
    sections = {}

    def prog(label):
        return (lambda d, t: progress(d, t, label)) if progress else None

    # 1. the preset study
    t0 = time.perf_counter()
    study = None
    seeds = tuple(seeds) if seeds else (QUICK_SEEDS if quick else SEEDS)
    if only is None and preset_study:
        study, sections["preset_study"] = section_preset_study(out, n, quick, prog("preset study"), seeds)
        times["preset study"] = time.perf_counter() - t0

    # 2. the nominal runs (bags, figures, the paper's tables)
    t0 = time.perf_counter()
    items = [{"key": key, "scenario": sc, "controller": c, "quick": quick, "bags": bags, "out": str(out)}
             for key, sc, ctrls in runs for c in ctrls]      # the longest (paper-sim) first, as in RUNS
    R = {(it["key"], it["controller"]): r for it, r in zip(items, run_all(_run_one, items, n, prog("nominal runs")))}
    figures = {}
    for key, _sc, ctrls in runs:
        rr = [R[(key, c)] for c in ctrls if "summary" in R[(key, c)]]
        if rr:
            name = f"fig_{key}.png"
            with suppress(Exception):  # noqa: BLE001 - a figure must not lose the report
                _figure(out / name, rr, TITLES[key])
                figures[key] = name
    times["nominal runs"] = time.perf_counter() - t0

    # 3. over turbulence seeds
    t0 = time.perf_counter()
    S = run_seeds(runs, n, seeds, quick, prog("seed runs"))
    sections["seeds"] = ["## Over turbulence seeds", "",
                         f"Every comparison with turbulence off and seeds {', '.join(map(str, seeds))} (the scenarios' "
                         "wind and faults unchanged; scalar core). min-max over the N runs:", ""] + seeds_table(S)
    times["seed runs"] = time.perf_counter() - t0

    # 4. fault level from the envelope
    t0 = time.perf_counter()
    F = None
    if only is None:
        F, sections["fault_level"] = section_fault_level(out, n, quick, seeds)
        times["fault level"] = time.perf_counter() - t0

    verdicts = seed_verdicts(S, F) + _mt_verdict(R)
    wall = time.perf_counter() - wall0
    report = write_report(out, R, verdicts, quick, wall, n, figures, sections, times, seeds)
    summary = {f"{k}__{c}": {kk: vv for kk, vv in r.items() if kk not in ("t", "e", "traceback")}
               for (k, c), r in R.items()}
    seeds_json = {f"{k}__{c}": v for (k, c), v in S.items()}
    (out / "reproduction.json").write_text(json.dumps({"verdicts": verdicts, "runs": summary, "seed_runs": seeds_json,
                                                       "preset_study": study, "fault_level": F, "paper": PAPER,
                                                       "quick": quick, "wall_s": wall, "times_s": times},
                                                      indent=1, default=_json))
    return {"report": report, "runs": R, "seed_runs": S, "verdicts": verdicts, "wall_s": wall, "study": study,
            "fault_level": F}


def _json(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    return o.item() if isinstance(o, (np.floating, np.integer)) else str(o)
