# SPDX-License-Identifier: Apache-2.0
"""Fault-level claims from the envelope: the largest rotor-1 loss each controller tolerates in Case III.

The paper (Section 6.2.3) reports the proposed controller tolerating v1 = 35 % (Case III example 1) and
failing at 45 %, and PID losing tracking at 35 % (while completing Case II with 30 %). Here, for each
turbulence setting (off and seeds 1-16 by default), the Case III flight (4 m/s wind, Table 3's v3 = 10 %, v4 = 15 %
from 10 s) is simulated once to 20 s and snapshot; then at 20 s the fault vector becomes (v1, 0, 0, 0), as
in the bundled Case II / III scenarios (their 20 s entry replaces the 10 s one), and the tolerated v1 found
by bisection with the sweep's loss criterion (:class:`vtolft_ros.studies.sweep.LossCriterion`, the 10 s
after the onset), all seeds in one batch (vtolft_ros.core.batch). A grid of v1 values gives, per v1, the peak
error in the window and the recovery time (the time after the onset until |e| is back below the scenario's CT
threshold, 0.1 m, for 1 s).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.batch import Batch, RowSpec
from ..core.metrics import convergence_time
from ..core.scenario import load_scenario
from .presets import seed_variants
from .sweep import LossCriterion, LossTracker, REASONS, bisect_thresholds, error_recorder

BASE = "case3-ex1"
ONSET = 20.0
OTHER = (0.0, 0.0, 0.0)        # v2, v3, v4 from the onset: the scenarios' 20 s entry is (v1, 0, 0, 0)
V_GRID = tuple(round(0.05 * i, 2) for i in range(0, 11))   # 0 ... 0.5
HI = 0.6       # bisection's upper end: above the static hover limit 1 - m g / (4 f_max) = 0.525, so lost


class FaultLevel:
    """Batched windows after the 20 s v1 step for every turbulence setting of Case III (one controller)."""

    def __init__(self, controller: str, seeds):
        self.crit = LossCriterion()
        base = load_scenario(BASE)
        self.variants = seed_variants(base, seeds)
        pre_faults = [(t, v) for t, v in base.fault_events() if t < ONSET - 1e-9]
        rows = []
        for lab, sc in self.variants:
            r = RowSpec.from_scenario(sc, tag=lab)
            r.fault_events = list(pre_faults)
            rows.append(r)
        pre = Batch.from_rows(rows, controller, base.params, horizon_s=ONSET + self.crit.window + 1.0)
        pre.run(int(round(ONSET / pre.dt)))
        self.snap = pre
        self.n_window = int(round(self.crit.window / pre.dt))
        self.ct_threshold, self.ct_hold = base.ct_threshold, base.ct_hold

    def evaluate(self, idx, v, traces: bool = False) -> dict:
        """Rows ``idx`` (indices into the variants) with v1 = ``v`` from 20 s: lost, reason, max |e| (and traces)."""
        idx = np.asarray(idx, dtype=np.int64)
        b = self.snap.take(idx)
        b.set_fault_events([[(ONSET, (float(x),) + OTHER)] for x in v])
        tracker = LossTracker([ONSET] * len(idx), self.crit)
        rows = np.arange(len(idx))
        tt = [[] for _ in idx]
        ee = [[] for _ in idx]
        holder = {}
        rec = error_recorder(holder)
        for _step in range(self.n_window + 1):
            holder.clear()
            alive = b.crashed == 0
            with np.errstate(all="ignore"):
                b.tick(record=rec)
            if "t" in holder:
                alive = alive & (b.crashed == 0)
                tracker.update(rows[alive], holder["t"][alive], holder["e"][alive])
                if traces:
                    for r in rows[alive]:
                        tt[r].append(holder["t"][r])
                        ee[r].append(holder["e"][r])
            cr = b.crashed != 0
            if cr.any():
                tracker.crash(rows[cr])
            if not traces and tracker.done.all():
                break
        lost, reason = tracker.finish()
        out = {"lost": lost, "reason": [REASONS[int(x)] for x in reason], "max_error_m": tracker.max_e.copy()}
        if traces:
            out["traces"] = [(np.array(a), np.array(e)) for a, e in zip(tt, ee)]
        return out

    def thresholds(self, tol: float = 0.01, hi: float = HI, probes: int = 3) -> list:
        """Tolerated v1 per variant by bisection (``probes`` = 3: quartering, fewer batches): [{"seed", "v_max",
        "v_lost"}]. ``hi`` (assumed lost, never run) is above the static hover limit 0.525."""
        ok, bad, lost0, _ev = bisect_thresholds(lambda j, v: self.evaluate(j, v)["lost"], len(self.variants), 0.0,
                                                hi, tol, probes)
        return [{"seed": lab, "v_max": float(o), "v_lost": float(b), "nominal_lost": bool(l0)}
                for (lab, _sc), o, b, l0 in zip(self.variants, ok, bad, lost0)]

    def grid(self, values=V_GRID) -> list:
        """Peak error and recovery time at each v1 of ``values`` for every variant: [{"v", "seed", ...}]."""
        n = len(self.variants)
        idx = np.tile(np.arange(n), len(values))
        vv = np.repeat(np.asarray(values, float), n)
        r = self.evaluate(idx, vv, traces=True)
        out = []
        for i, (j, v) in enumerate(zip(idx, vv)):
            t, e = r["traces"][i]
            rec = convergence_time(t, e, self.ct_threshold, self.ct_hold) if len(t) else None
            out.append({"v": float(v), "seed": self.variants[j][0], "lost": bool(r["lost"][i]),
                        "reason": r["reason"][i], "peak_m": float(np.max(e)) if len(e) else math.nan,
                        "recovery_s": (rec - ONSET) if rec is not None else math.nan})
        return out


def run(controller: str, seeds, tol: float = 0.01) -> dict:
    """Worker: thresholds and grid of one controller (picklable in and out)."""
    fl = FaultLevel(controller, seeds)
    return {"controller": controller, "thresholds": fl.thresholds(tol), "grid": fl.grid()}


def figure(path, results: dict) -> None:
    """Peak error and recovery time vs v1 (median and range over the seeds) for each controller."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 6), dpi=100, layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for c, res in results.items():
        g = res["grid"]
        vs = sorted({x["v"] for x in g})
        for ax, key in ((ax1, "peak_m"), (ax2, "recovery_s")):
            vals = np.array([[x[key] for x in g if x["v"] == v] for v in vs], float)     # v x seed
            if key == "recovery_s":      # not recovered in the window (NaN) is drawn at the window length
                vals = np.where(np.isnan(vals), 10.0, vals)
            line = ax.plot(vs, np.median(vals, axis=1), marker="o", ms=3, label=c)[0]
            ax.fill_between(vs, vals.min(axis=1), vals.max(axis=1), color=line.get_color(), alpha=0.2)
        th = [t["v_max"] for t in res["thresholds"]]
        for ax in (ax1, ax2):
            ax.axvspan(min(th), max(th), color=line.get_color(), alpha=0.08)
    for ax in (ax1, ax2):
        ax.axvline(0.45, color="tab:red", ls="--", lw=0.8)
        ax.axvline(0.35, color="tab:purple", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
    ax1.set(ylabel="peak |e| in the 10 s window (m)", title="Fault level: peak error and recovery vs rotor-1 loss")
    ax2.set(ylabel="recovery time to |e| < 0.1 m (s)\n(10 = not recovered)",
            xlabel="v1 stepped at 20 s (Case III, 4 m/s wind); bands: range over seeds; shaded: tolerated-v1 "
                   "spread; red dashed: paper's 45 %, purple dotted: 35 %")
    ax1.legend()
    fig.savefig(path)
