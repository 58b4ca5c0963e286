# SPDX-License-Identifier: Apache-2.0
"""The diagnosis envelope: the smallest loss of effectiveness the fault estimator isolates, per wind level.

For each fault set (rotor 1, rotors 1+2), mean wind (along +x) and turbulence seed, on the sweep's
scenario (the experiment's circle, case2's preset), a step fault of v on those rotors at ``onset``
is **isolated** if, within ``window`` s after the onset, the detector confirms an onset for exactly
the faulty rotors, and it raises no onset for any rotor before the fault nor for a healthy rotor
after it. The smallest isolated v in [0, ``v_hi``] is found by bisection (tolerance ``tol``),
assuming the outcome is monotone in v (isolated above a threshold); ``v_min`` is the smallest
isolated value found (an upper bound within ``tol`` of the threshold). With the detector's
threshold at 0.035 the floor is about that value plus what the estimate's no-fault spread and the
window take away.

In-process runs of :func:`vtolft_ros.core.simulation.simulate` (the same estimator as the node).
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

from ..core.scenario import load_scenario
from ..core.simulation import simulate
from . import run_all
from .sweep import derived_scenario, fault_mask

FIELDS = ("faults", "wind_mps", "seed", "v_min", "v_fail", "delay_at_v_min_s", "evaluations")


def isolated(res, faulty: set, onset: float, window: float) -> tuple[bool, float | None]:
    """(isolated?, the latest confirmation delay of the faulty rotors) for one run's detector events."""
    onsets = [e for e in res.diagnosis_events if e[0] == "onset"]
    if any(e[2] < onset - 1e-9 for e in onsets):
        return False, None
    if any(e[1] not in faulty for e in onsets):
        return False, None
    hit = {e[1]: e[2] - onset for e in onsets if e[2] <= onset + window}
    return (False, None) if set(hit) != faulty else (True, max(hit.values()))


def one(base, label: str, wind: float, seed: int, onset: float, window: float, tol: float, v_hi: float) -> dict:
    """The bisection of one cell: a row of :data:`FIELDS` (v_min None: not isolated even at ``v_hi``)."""
    faulty = {i for i, m in enumerate(fault_mask(label)) if m}
    n = 0

    def ok(v):
        nonlocal n
        n += 1
        sc = derived_scenario(base, label, v, wind, onset, seed, duration=onset + window)
        return isolated(simulate(sc), faulty, onset, window)

    good, d_good = ok(v_hi)
    lo, hi = 0.0, v_hi
    while good and hi - lo > tol:
        mid = 0.5 * (lo + hi)
        g, d = ok(mid)
        if g:
            hi, d_good = mid, d
        else:
            lo = mid
    row = {"faults": label, "wind_mps": wind, "seed": seed, "v_min": round(hi, 4), "v_fail": round(lo, 4),
           "delay_at_v_min_s": d_good, "evaluations": n}
    return row if good else row | {"v_min": None, "v_fail": v_hi}


def _one(args) -> dict:
    return one(*args)


def diagnosis_envelope(out: Path, winds, fault_sets=("1", "1+2"), seeds=1, scenario="case2", onset=10.0,
                       window=3.0, tol=0.005, v_hi=0.3, jobs=None) -> dict:
    """Run the study, write ``out``/diagnosis.csv and return {"rows", "markdown", "wall_s"}."""
    import os

    base = load_scenario(scenario)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    args = [(base, f, float(w), s + 1, onset, window, tol, v_hi) for f in fault_sets for w in winds for s in range(seeds)]
    w0 = time.perf_counter()
    rows = run_all(_one, args, jobs or os.cpu_count() or 1)
    wall = time.perf_counter() - w0
    with open(out / "diagnosis.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=FIELDS)
        wr.writeheader()
        wr.writerows(rows)
    return {"rows": rows, "markdown": markdown(rows, base.params.diagnosis, onset, window, tol), "wall_s": wall}


def markdown(rows, diag, onset, window, tol) -> str:
    L = ["## Diagnosis envelope: the smallest fault the fault estimator isolates", "",
         f"Step fault at {onset:g} s on the sweep's circle; isolated = exactly the faulty rotors detected within "
         f"{window:g} s, no other onset (threshold {diag.threshold:g}, hold {diag.hold_s:g} s); bisection to "
         f"{tol:g}. `v_min` is the smallest isolated v found.", "",
         "| faults | wind (m/s) | seed | v_min | largest not isolated | delay at v_min (s) |", "|---|---|---|---|---|---|"]
    for r in rows:
        vm = "not isolated at v_hi" if r["v_min"] is None else f"{r['v_min']:.3f}"
        d = "-" if r["delay_at_v_min_s"] is None else f"{r['delay_at_v_min_s']:.2f}"
        L.append(f"| {r['faults']} | {r['wind_mps']:g} | {r['seed']} | {vm} | {r['v_fail']:.3f} | {d} |")
    return "\n".join(L) + "\n"
