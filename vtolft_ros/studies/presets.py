# SPDX-License-Identifier: Apache-2.0
"""The preset study: which working values replace the two printed experiment gains that cannot fly.

The paper's Section 6 prints alpha_p = 4 and kappa4 = 5. kappa4 = 5 is unstable at 200 Hz for
J = 0.0064 kg m^2 (kappa4 Ts / J = 3.9 > 2). alpha_p = 4 reads three ways: a 4 s filter (as printed),
a bandwidth of 4 1/s (alpha_p = 0.25 s), or a misprint of a small time constant (0.4 s, 0.04 s). This
study evaluates those readings and a log grid around them, with kappa4 on a grid below its stability
limit, and applies :data:`RULE` (in full there and in the report: admissible, reproduces the paper's
Tables 4 and 6 in every run, the smallest change from the printed values), fixed BEFORE any number is seen.

Everything else (K1, K2, kappa3, alpha_a, u_bar, delta_u_bar, the metrics' definitions, CT threshold
0.1 m held 1 s) stays as printed / as defined in vtolft_ros.core.metrics. Runs use the batched
simulator (vtolft_ros.core.batch, equal to the scalar core), one batch per candidate, candidates in
parallel processes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import numpy as np

from ..core import params as P
from ..core.batch import simulate_batch
from ..core.metrics import convergence_time, tracking_metrics
from ..core.scenario import load_scenario
from . import run_all, span

PRINTED = {"alpha_p": 4.0, "k4": 5.0}
#: the readings of the printed alpha_p = 4 (s)
READINGS = {4.0: "as printed: a 4 s filter", 0.25: "a bandwidth of 4 1/s (1/4 s; also the paper's Section 5 value)",
            0.4: "misprint of 0.4 s", 0.04: "misprint of 0.04 s"}
ALPHA_GRID = (4.0, 2.0, 1.0, 0.4, 0.25, 0.16, 0.1, 0.063, 0.04, 0.025)   # s: a log grid through the readings
K4_GRID = (0.5, 1.0, 2.0)               # N m s/rad; kappa4 Ts/J = 0.39, 0.78, 1.56 (2.0 fails the margin of rule 1)
RATE_MARGIN = 1.0                       # rule 1: kappa4 Ts / J <= 1 (gain margin 2 on the rate loop)
CASES = ("case1", "case2", "case3-ex1", "case3-ex2")
RULE_CASES = ("case2", "case3-ex1", "case3-ex2")
PAPER_SD = {"case2": 0.1004, "case3-ex1": 0.1202, "case3-ex2": 0.2361}      # m, Tables 4 and 6
PAPER_CT = 3.0                           # s, Tables 4 and 6 (proposed)
CT_FACTOR = 2.0                          # "within 2x of the paper's CT"
#: turbulence seeds (plus turbulence off); why 16, not 8, and the check on seeds 17-32: docs/studies.md
SEEDS = tuple(range(1, 17))

RULE = ("(1) admissible: `vtolft check` passes for the proposed controller (Assumptions 1-2, Proposition 1, "
        "Hurwitz (43)/(45), discrete stability at 120/200 Hz) with a gain margin of 2 (6 dB) on the rate loop, "
        "kappa4 Ts / J <= 1 (half the discrete limit of 2); (2) reproduces the paper's own numbers on Cases II "
        f"and III (case2, case3-ex1, case3-ex2) in EVERY run (turbulence off and seeds {SEEDS[0]}-{SEEDS[-1]}): no "
        f"crash, CT <= {CT_FACTOR:g} x {PAPER_CT:g} s, SD <= the paper's SD of that case (0.1004 / 0.1202 / 0.2361 m); "
        "(3) among those, the smallest change from the printed values (alpha_p = 4, kappa4 = 5): the smallest "
        "|log10(alpha_p / 4)| + |log10(kappa4 / 5)|. Fixed before the runs; no threshold or other gain is tuned.")


def seed_variants(sc, seeds=SEEDS):
    """[(label, scenario)]: turbulence off and each seed (a scenario without turbulence: itself, label None)."""
    if not sc.turbulence.enabled:
        return [(None, sc)]
    off = dataclasses.replace(sc, turbulence=dataclasses.replace(sc.turbulence, sigma=(0.0, 0.0, 0.0)))
    return [("off", off)] + [(int(s), dataclasses.replace(sc, turbulence=dataclasses.replace(sc.turbulence, seed=int(s))))
                             for s in seeds]


def candidates():
    """Every (alpha_p, k4) of the grid, plus the printed pair."""
    return [dict(PRINTED)] + [{"alpha_p": a, "k4": k} for a in ALPHA_GRID for k in K4_GRID]


def change(c) -> float:
    return sum(abs(math.log10(c[k] / PRINTED[k])) for k in PRINTED)


def evaluate(cands, seeds=SEEDS) -> list:
    """Conditions and the runs of candidates on Cases I-III, all admissible candidates in ONE batch (per-row
    alpha_p and kappa4, vtolft_ros.core.batch.Batch.set_row_gains). Worker: picklable in and out."""
    t0 = time.perf_counter()
    scs = [load_scenario(c) for c in CASES]
    base = scs[1].params
    a0 = max(sc.a0_bar() for sc in scs)
    variants = [(c, lab, v) for c, sc in zip(CASES, scs) for lab, v in seed_variants(sc, seeds)]
    out, rows, gains, owner = [], [], {"alpha_p": [], "k4": []}, []
    for cand in cands:
        prm = P.replace(base, position={"alpha_p": cand["alpha_p"]}, attitude={"k4": cand["k4"]})
        rep = P.check_conditions(prm, a0, "proposed")
        viol = list(rep.violations)
        margin = cand["k4"] / prm.attitude.rate_hz / min(prm.vehicle.inertia)
        if margin > RATE_MARGIN:
            viol.append(f"rate-loop margin: kappa4 Ts / J = {margin:.2f} > {RATE_MARGIN:g}")
        out.append(dict(cand, ok_conditions=not viol, stable=rep.ok, violations=viol,
                        rho=max((v for k, v in rep.details.items() if k.startswith("rho")), default=float("nan")),
                        runs=[]))
        if rep.ok:      # simulated when discretely stable (also without the margin: shown, not eligible)
            for c, lab, v in variants:
                rows.append((c, lab, v))
                owner.append(len(out) - 1)
                gains["alpha_p"].append(cand["alpha_p"])
                gains["k4"].append(cand["k4"])
    if rows:     # the scalar core's metric definitions on the batch's series
        res = simulate_batch([r[2] for r in rows], "proposed", base, row_gains=gains)
        for (c, lab, sc), o, r in zip(rows, owner, res):
            m = tracking_metrics(r["t"], r["p"], r["p0"], sc.steady_state_start)
            en = np.linalg.norm(r["p"] - r["p0"], axis=1) if len(r["t"]) else np.zeros(0)
            keep = {k: m[k] for k in ("md_m", "sd_m", "rmse_m", "max_error_m")}
            ct = convergence_time(r["t"], en, sc.ct_threshold, sc.ct_hold)
            out[o]["runs"].append({"case": c, "seed": lab, **keep, "ct_s": ct, "crashed": r["crashed"]})
    for o in out:
        o["wall_s"] = time.perf_counter() - t0
    return out


def passes(run) -> tuple:
    """(ok, margins) of one Case II/III run against rule (2): margins CT_limit - CT and paper SD - SD."""
    m_ct = CT_FACTOR * PAPER_CT - run["ct_s"] if run["ct_s"] is not None else -math.inf
    m_sd = PAPER_SD[run["case"]] - run["sd_m"] if run["sd_m"] is not None else -math.inf
    return (not run["crashed"] and m_ct >= 0 and m_sd >= 0), m_ct, m_sd


def judge(c: dict) -> dict:
    """Apply rules 1-2 to an evaluated candidate: k/N runs passing, worst margins."""
    rr = [r for r in c["runs"] if r["case"] in RULE_CASES]
    res = [passes(r) for r in rr]
    k = sum(1 for ok, _a, _b in res if ok)
    c = dict(c, k=k, n=len(rr), ct_margin=min((m for _o, m, _s in res), default=-math.inf),
             sd_margin=min((m for _o, _m, m in res), default=-math.inf))
    c["passes"] = bool(c["ok_conditions"] and rr and k == len(rr))
    return c


def preset_study(jobs: int = 1, seeds=SEEDS, progress=None) -> dict:
    """Evaluate every candidate, apply the rule; returns {"candidates", "chosen", "rule", "wall_s"}."""
    t0 = time.perf_counter()
    cands = candidates()
    n_chunks = max(1, min(len(cands), max(jobs, 1) * 3))        # chunks of a few candidates (memory, progress)
    chunks = [cands[i::n_chunks] for i in range(n_chunks)]
    res = [c for r in run_all(functools.partial(evaluate, seeds=seeds), chunks, jobs, progress) for c in r]
    order = {(c["alpha_p"], c["k4"]): i for i, c in enumerate(cands)}
    res.sort(key=lambda c: order[(c["alpha_p"], c["k4"])])
    judged = [judge(c) for c in res]
    ok = [c for c in judged if c["passes"]]
    chosen = min(ok, key=change) if ok else None
    return {"candidates": judged, "chosen": chosen, "rule": RULE, "seeds": list(seeds),
            "wall_s": time.perf_counter() - t0}


def markdown(study: dict) -> list:
    """The study's section of REPRODUCTION.md: the rule, the table, the choice."""
    ch = study["chosen"]
    n_runs = 1 + len(study["seeds"])
    L = ["## Preset study: the working values of alpha_p and kappa4", "",
         "**Rule (stated before the runs):** " + RULE, "",
         f"Each row: CT (s), SD, RMSE, max abs(e) (m) as min-max over the {n_runs} runs of each case (turbulence off and "
         f"seeds {study['seeds'][0]}-{study['seeds'][-1]}; Case I has no wind: one run); 'pass' = k/N runs of Cases II-III "
         "meeting rule (2); margins = the worst run's CT limit - CT (s) and paper SD - SD (m). Readings of the printed "
         "alpha_p = 4: " + "; ".join(f"{a:g} s = {t}" for a, t in READINGS.items()) + ".", "",
         "| alpha_p (s) | kappa4 | conditions | Case I CT / SD / RMSE / max | Case II CT / SD / RMSE / max | "
         "Case III-1 CT / SD / RMSE / max | Case III-2 CT / SD / RMSE / max | pass k/N | CT margin | SD margin | "
         "change |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in study["candidates"]:
        cells = []
        for case in CASES:
            rr = [r for r in c["runs"] if r["case"] == case]
            if not rr:
                cells.append("-")
                continue
            cr = sum(r["crashed"] for r in rr)
            cts = [r["ct_s"] for r in rr]
            ct = span(cts, ".1f") + (" (never in some)" if any(x is None for x in cts) else "")
            cells.append(f"{ct} / {span([r['sd_m'] for r in rr], '.3f')} / {span([r['rmse_m'] for r in rr], '.3f')}"
                         f" / {span([r['max_error_m'] for r in rr], '.3f')}" + (f" ({cr} crashed)" if cr else ""))
        cond = "ok" if c["ok_conditions"] else "violated: " + "; ".join(v.split(":")[0] for v in c["violations"][:2])
        cond = cond.replace("discrete stability, attitude loop axis x at 200 Hz", "discrete stability (attitude)")
        mark = " **chosen**" if ch is not None and c["alpha_p"] == ch["alpha_p"] and c["k4"] == ch["k4"] else ""
        fm = lambda x: f"{x:+.3f}" if math.isfinite(x) else "-"   # noqa: E731
        L.append(f"| {c['alpha_p']:g}{mark} | {c['k4']:g} | {cond} | " + " | ".join(cells)
                 + f" | {c.get('k', 0)}/{c.get('n', 0)} | {fm(c['ct_margin'])} | {fm(c['sd_margin'])} | {change(c):.2f} |")
    L.append("")
    if ch is None:
        L.append("**No candidate meets the rule**: the shipped working preset is NOT justified by this study.")
    else:
        L.append(f"**Chosen by the rule: alpha_p = {ch['alpha_p']:g} s, kappa4 = {ch['k4']:g}** (change "
                 f"{change(ch):.2f}; passes {ch['k']}/{ch['n']}, worst CT margin {ch['ct_margin']:+.2f} s, worst SD margin "
                 f"{ch['sd_margin']:+.4f} m).")
        rr = [r for r in ch["runs"] if r["case"] in RULE_CASES]
        zero = sum(1 for r in rr if r["ct_s"] == 0.0)
        if zero:
            L.append(f"CT = 0 in {zero}/{len(rr)} of its Case II-III runs: the run starts on the reference and abs(e) "
                     "stays below 0.1 m for the first 1 s of the climb, which the CT definition (the first time abs(e) < "
                     "0.1 m for 1 s) counts as converged even where abs(e) rises above 0.1 m later (its max column).")
    L.append(f"Study wall time: {study['wall_s']:.0f} s.")
    return L
