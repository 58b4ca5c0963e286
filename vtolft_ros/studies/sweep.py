# SPDX-License-Identifier: Apache-2.0
"""The fault-tolerance envelope: the largest loss of effectiveness each controller tolerates.

For each controller, fault set (rotor 1 alone, rotors 1+2 together, each rotor alone), mean wind speed
and fault onset time on the experiment's circle (the case2 trajectory and preset), the largest
v in [0, 0.99) such that a step fault of v on those rotors at the onset does not lose tracking, found
by bisection (tolerance ``tol``, default 0.01) over batched simulations (vtolft_ros.core.batch).

Loss of tracking (:class:`LossCriterion`, evaluated on |e| = |p - p0| at every position tick in the
window [onset, onset + window), window = 10 s): the run is LOST if

  (a) the vehicle crashes, diverges or flips (the plant's and simulate()'s own end conditions), or
  (b) |e| > ``lost_error`` (0.5 m, the circle's radius) continuously for more than ``lost_time`` (2 s), or
  (c) it has not recovered: the mean of |e| over the last ``recover_span`` (2 s) of the window exceeds
      ``recover_error`` (0.3 m);

otherwise it is TRACKING. A run that is lost without any fault (v = 0) gets v_max = 0 and
``nominal_lost`` (the controller does not track in that wind at all; no envelope). Why 0.3 m and not 0.2 m
for (c): docs/studies.md.

Bisection assumes the outcome is monotone in v (tolerated below a threshold, lost above); each job
evaluates v = 0, then halves [ok, lost] starting from [0, 0.99] until it is narrower than ``tol``. The
reported ``v_max`` is the largest tolerated value found (a lower bound within ``tol`` of the threshold),
``v_lost`` the smallest lost one.

Speed: :class:`ChunkRunner` (chunks of jobs in parallel processes, or on a Dask cluster, ``--dask``).
Static hover limit (Remark 1's wrench map; 0.525 for one rotor and for rotors 1+2): :func:`static_limit`,
derived in docs/studies.md.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from contextlib import suppress
from dataclasses import dataclass
from itertools import groupby
from pathlib import Path

import numpy as np

from ..core.batch import Batch, RowSpec, check_supported
from ..core.params import CONTROLLERS
from ..core.plant import initial_state
from ..core.scenario import load_scenario
from ..core.schedule import Schedule, validate_fault, validate_wind
from ..errors import ConfigError
from . import run_all, span

REASONS = ("tracking", "crashed", "excursion", "not recovered", "incomplete")
FAULT_SETS = ("1", "1+2", "2", "3", "4")
DEFAULT_CONTROLLERS = ("proposed", "pid", "observer", "nonsingular")
DEFAULT_WIND = (0.0, 2.0, 4.0, 6.0, 8.0)
DEFAULT_ONSETS = (10.0, 13.0, 16.0, 19.0, 22.0)


# ------------------------------------------------------------------------------------------------
# loss-of-tracking criterion

@dataclass(frozen=True)
class LossCriterion:
    """When a run has lost tracking after a fault at ``onset`` (see the module docstring)."""
    lost_error: float = 0.5      # m
    lost_time: float = 2.0       # s, continuously above lost_error
    recover_error: float = 0.3   # m, mean |e| over the last recover_span of the window
    recover_span: float = 2.0    # s
    window: float = 10.0         # s after the onset

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"loss criterion: {f.name} must be a positive number, got {v!r}")
        if self.recover_span > self.window:
            raise ConfigError("loss criterion: recover_span must not exceed the window")

    def describe(self) -> str:
        return (f"lost if it crashes/diverges/flips, or |p - p0| > {self.lost_error:g} m for more than "
                f"{self.lost_time:g} s continuously, or the mean |p - p0| over the last {self.recover_span:g} s of the "
                f"{self.window:g} s after the onset exceeds {self.recover_error:g} m (not recovered)")


class LossTracker:
    """Streaming, vectorised :class:`LossCriterion` over N runs (one per row, each with its own onset).

    Call :meth:`update` at every position tick with the rows' times and errors (rows given by index),
    :meth:`crash` for rows whose vehicle crashed, then :meth:`finish`. ``done`` marks rows whose
    outcome is known (lost by (a)/(b), or the window has ended).
    """

    def __init__(self, onset, crit: LossCriterion):
        self.crit = crit
        self.onset = np.asarray(onset, float)
        n = len(self.onset)
        self.above_since = np.full(n, np.nan)
        self.reason = np.zeros(n, dtype=np.int64)      # index into REASONS; 0 = none (yet)
        self.done = np.zeros(n, dtype=bool)
        self.tail_sum = np.zeros(n)
        self.tail_n = np.zeros(n)
        self.max_e = np.full(n, np.nan)            # max |e| in the window (NaN: no sample yet)
        self.last_t = np.full(n, -np.inf)
        self.t_decided = np.full(n, np.nan)
        # the window's bounds per row, as update() compares them (onset - 1e-9, (onset + window) - 1e-9, and
        # the start of the recovery span ((onset + window) - recover_span) - 1e-9)
        self._lo = self.onset - 1e-9
        self._hi = self.onset + crit.window - 1e-9
        self._tail0 = self.onset + crit.window - crit.recover_span - 1e-9

    def crash(self, rows, t: float | None = None):
        rows = np.asarray(rows, dtype=np.int64)
        rows = rows[~self.done[rows]]
        self.reason[rows] = 1
        self.done[rows] = True
        if t is not None:
            self.t_decided[rows] = t

    def update(self, rows, t, e):
        c = self.crit
        rows = np.asarray(rows, dtype=np.int64)
        t = np.asarray(t, float)
        e = np.asarray(e, float)
        live = ~self.done[rows]
        hi = self._hi[rows]
        inwin = live & (t >= self._lo[rows]) & (t < hi)
        ended = live & (t >= hi)
        n_in = np.count_nonzero(inwin)
        if n_in:
            if n_in == len(rows):          # every row in its window (the common case): no selection
                r, ti, ei = rows, t, e
            else:
                r, ti, ei = rows[inwin], t[inwin], e[inwin]
            self.max_e[r] = np.fmax(self.max_e[r], np.where(np.isfinite(ei), ei, np.inf))
            self.last_t[r] = ti
            above = ~(ei <= c.lost_error)            # NaN counts as above
            since = self.above_since[r]
            since = np.where(above, np.where(np.isnan(since), ti, since), np.nan)
            self.above_since[r] = since
            exc = above & (ti - since > c.lost_time + 1e-9)
            if exc.any():
                rr = r[exc]
                self.reason[rr] = 2
                self.done[rr] = True
                self.t_decided[rr] = ti[exc]
            tail = ti >= self._tail0[r]
            n_tail = np.count_nonzero(tail)
            if n_tail:
                if n_tail < len(r):
                    r, ei = r[tail], ei[tail]
                self.tail_sum[r] += ei
                self.tail_n[r] += 1.0
        if np.count_nonzero(ended):
            self._close(rows[ended], t[ended])

    def _close(self, rows, t):
        c = self.crit
        t = np.broadcast_to(np.asarray(t, float), rows.shape)
        keep = ~self.done[rows]
        rows, t = rows[keep], t[keep]
        if not len(rows):
            return
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.tail_sum[rows] / self.tail_n[rows]
        bad = ~(mean <= c.recover_error)
        self.reason[rows[bad]] = 3
        self.done[rows] = True
        self.t_decided[rows] = t

    def finish(self):
        """Close every row still open (its window complete or not); returns (lost bool array, reason array)."""
        c = self.crit
        open_ = np.flatnonzero(~self.done)
        if len(open_):
            complete = self.last_t[open_] >= self.onset[open_] + c.window - 1.0 / 60.0
            inc = open_[~complete]
            self.reason[inc] = 4
            self.done[inc] = True
            self._close(open_[complete], self.last_t[open_[complete]])
        return self.reason != 0, self.reason.copy()


def error_recorder(holder: dict):
    """A batch ``record`` callback keeping the position tick's time and tracking error |p - p0| (m, per row) in
    ``holder`` ("t", "e")."""
    def rec(batch, t, ref):
        X = batch.X
        holder["t"] = t
        holder["e"] = np.sqrt((X[0] - ref[0][0]) ** 2 + (X[1] - ref[0][1]) ** 2 + (X[2] - ref[0][2]) ** 2)
    return rec


def assess_trace(t, e, onset: float, crashed: bool = False, crit: LossCriterion | None = None) -> dict:
    """The criterion on one run's |e| trace (position-tick times ``t``, errors ``e``): the same code as the sweep.

    Returns {"lost", "reason", "max_error_m", "tail_mean_m", "t_decided_s"}. A run whose trace ends before
    the window ends is "crashed" if ``crashed`` else "incomplete" (both count as lost).
    """
    crit = crit or LossCriterion()
    tr = LossTracker([onset], crit)
    t = np.asarray(t, float)
    e = np.asarray(e, float)
    row = np.zeros(1, dtype=np.int64)
    for ti, ei in zip(t, e):
        tr.update(row, np.array([ti]), np.array([ei]))
        if tr.done[0]:
            break
    if crashed and not tr.done[0]:
        tr.crash(row, t[-1] if len(t) else onset)
    lost, reason = tr.finish()
    # for the record (not the decision): the window's max and its last recover_span's mean, also after an early loss
    win = (t >= onset - 1e-9) & (t < onset + crit.window - 1e-9)
    tail = win & (t >= onset + crit.window - crit.recover_span - 1e-9)
    return {"lost": bool(lost[0]), "reason": REASONS[int(reason[0])],
            "max_error_m": float(np.max(e[win])) if win.any() else float("nan"),
            "tail_mean_m": (float(np.mean(e[tail])) if tail.any() and t[-1] >= onset + crit.window - 1.0 / 60.0
                            else float("nan")),
            "t_decided_s": float(tr.t_decided[0])}


# ------------------------------------------------------------------------------------------------
# bisection

def bisect_thresholds(evaluate, n: int, lo: float = 0.0, hi: float = 0.99, tol: float = 0.01, probes: int = 1,
                      lookahead: int = 1, path: list | None = None):
    """Per-job threshold of a monotone predicate, all jobs searched together.

    ``evaluate(jobs, v) -> lost`` (bool array) for job indices ``jobs`` at values ``v`` (a job may appear
    several times). Each job is first evaluated at ``lo``; a job lost there gets v_ok = v_lost = lo and
    ``lost_at_lo``. Otherwise [ok, bad] = [lo, hi] is narrowed until bad - ok <= tol (``hi`` itself is never
    evaluated: it is assumed lost). ``probes`` = 1 is bisection; k > 1 evaluates k equally spaced points per
    round (a (k+1)-section: fewer, larger batches, more runs in total).

    ``lookahead`` = L > 1 (bisection only) evaluates in one round every point the next L bisection steps of a job
    could need (its subtree of depth L, 2^L - 1 points; the first round: ``lo`` and the first L - 1 steps), then
    walks the bisection through them: the same points, the same arithmetic, so the same result as L = 1 in L times
    fewer rounds (each round is one batch of simulations as long as its slowest row), at the price of the points
    off the path. ``n_evaluations`` counts the points on the path only (as L = 1 would); ``path`` (a list), if given,
    gets those points as (job, v).
    Returns (v_ok, v_lost, lost_at_lo, n_evaluations) arrays.
    """
    check_search(probes, lookahead)
    if lookahead > 1:
        return _bisect_lookahead(evaluate, n, lo, hi, tol, lookahead, [] if path is None else path)
    ok = np.full(n, float(lo))
    bad = np.full(n, float(hi))
    evals = np.zeros(n, dtype=np.int64)
    jobs = np.arange(n)
    first = np.asarray(evaluate(jobs, ok.copy()), dtype=bool)
    evals += 1
    lost_lo = first.copy()
    bad[lost_lo] = lo
    frac = np.arange(1, probes + 1) / (probes + 1.0)
    while True:
        act = np.flatnonzero(~lost_lo & (bad - ok > tol + 1e-12))
        if not len(act):
            break
        pts = ok[act, None] + (bad[act] - ok[act])[:, None] * frac[None, :]      # (A, k), increasing
        lost = np.asarray(evaluate(np.repeat(act, probes), pts.reshape(-1)), dtype=bool).reshape(len(act), probes)
        evals[act] += probes
        # monotone: the interval becomes [last tolerated point before the first lost one, first lost one]
        first_lost = np.where(lost.any(axis=1), lost.argmax(axis=1), probes)
        for a, j in enumerate(act):
            f = first_lost[a]
            if f < probes:
                bad[j] = pts[a, f]
            if f > 0:
                ok[j] = pts[a, f - 1]
    return ok, bad, lost_lo, evals


def check_search(probes: int, lookahead: int):
    if probes < 1 or lookahead < 1 or (lookahead > 1 and probes != 1):
        raise ConfigError(f"--lookahead {lookahead} with --probes {probes}: both must be >= 1, and --lookahead above 1 "
                          "needs --probes 1 (bisection); use --lookahead 1 with --probes k > 1")


def _bisect_lookahead(evaluate, n, lo, hi, tol, depth, path: list):
    """bisect_thresholds with probes = 1 and lookahead = ``depth`` (see there); the path's points go to ``path``."""
    ok, bad = [float(lo)] * n, [float(hi)] * n
    lost_lo = [False] * n
    evals = [0] * n
    started = [False] * n

    def mid(a, b):
        return float(np.float64(a) + (np.float64(b) - np.float64(a)) * 0.5)   # as bisect_thresholds' pts

    def subtree(a, b, d, out):
        if d <= 0 or not (b - a > tol + 1e-12):
            return
        m = mid(a, b)
        out.append(m)
        subtree(a, m, d - 1, out)
        subtree(m, b, d - 1, out)

    while True:
        jobs, pts = [], []
        for j in range(n):
            if lost_lo[j]:
                continue
            mine = []
            if not started[j]:
                mine.append(float(lo))
                subtree(ok[j], bad[j], depth - 1, mine)
            else:
                subtree(ok[j], bad[j], depth, mine)
            jobs.extend([j] * len(mine))
            pts.extend(mine)
        if not jobs:
            break
        lost = np.asarray(evaluate(np.asarray(jobs, dtype=np.int64), np.asarray(pts, dtype=float)), dtype=bool)
        outcome = {(j, v): bool(ls) for j, v, ls in zip(jobs, pts, lost)}
        for j in sorted(set(jobs)):
            if not started[j]:
                started[j] = True
                evals[j] += 1
                path.append((j, float(lo)))
                if outcome[(j, float(lo))]:
                    lost_lo[j] = True
                    bad[j] = float(lo)
                    continue
            while bad[j] - ok[j] > tol + 1e-12:
                m = mid(ok[j], bad[j])
                if (j, m) not in outcome:
                    break
                evals[j] += 1
                path.append((j, m))
                if outcome[(j, m)]:
                    bad[j] = m
                else:
                    ok[j] = m
    return np.array(ok), np.array(bad), np.array(lost_lo, dtype=bool), np.array(evals, dtype=np.int64)


# ------------------------------------------------------------------------------------------------
# static limits

def static_limit(vehicle, wind: float = 0.0, drag_coefficient: float = 0.0) -> float:
    """Largest v any faulty rotor may lose and still hold the hover wrench (zero torque, yaw included) in a
    steady wind ``wind`` (m/s): 1 - sqrt((m g)^2 + (c_d w^2)^2) / (4 f_max). Same for one rotor and for 1+2."""
    T = math.hypot(vehicle.mass * vehicle.gravity, drag_coefficient * wind * wind)
    return 1.0 - T / (4.0 * vehicle.rotor_thrust_max)


def fault_mask(label: str) -> tuple:
    """'1' -> (1, 0, 0, 0), '1+2' -> (1, 1, 0, 0) ..."""
    idx: set = set()
    with suppress(ValueError):
        idx = {int(x) for x in str(label).split("+")}
    if not idx or not idx <= {1, 2, 3, 4}:
        raise ConfigError(f"fault set {label!r}: expected rotor numbers 1-4 joined by '+', e.g. 1, 1+2, 3")
    return tuple(1.0 if i + 1 in idx else 0.0 for i in range(4))


# ------------------------------------------------------------------------------------------------
# one chunk of jobs (one controller): runs in a worker process or a Dask worker

def _base_rows(base, winds_seeds):
    x0 = initial_state(base.initial_position, tuple(math.radians(a) for a in base.initial_euler_deg))
    return [RowSpec(base.trajectory(), x0, [(0.0, (0.0, 0.0, 0.0, 0.0))], [(0.0, (float(w), 0.0, 0.0))],
                    dataclasses.replace(base.turbulence, seed=int(seed)), tag=(w, seed)) for w, seed in winds_seeds]


class ChunkRunner:
    """The batched runs of one chunk (one controller): pre-fault snapshots, then windows after the onsets.

    ``jobs``: (fault label, wind m/s, onset s, seed). The pre-fault flight of each (wind, seed) is simulated
    once and copied at every onset (:meth:`vtolft_ros.core.batch.Batch.take`); :meth:`evaluate` then runs
    the window after the onset of each requested (job, v) as one batch.
    """

    def __init__(self, controller: str, jobs, crit: LossCriterion, scenario: str = "case2"):
        self.crit = crit
        self.base = load_scenario(scenario)
        self.params = self.base.params
        self.controller = controller
        self.jobs = [tuple(j) for j in jobs]
        ws = sorted({(float(j[1]), int(j[3])) for j in self.jobs})
        self.onsets = sorted({float(j[2]) for j in self.jobs})
        pre = Batch.from_rows(_base_rows(self.base, ws), controller, self.params,
                              horizon_s=max(self.onsets) + crit.window + 1.0)
        self.dt = dt = pre.dt
        lcm = pre.schedule.period
        self.veh_ticks = 0
        self.snaps = {}
        for on in self.onsets:
            k_on = int(round(on / dt))
            if abs(k_on * dt - on) > 1e-9 or k_on % lcm:
                raise ConfigError(f"onset {on:g} s must be a multiple of {lcm * dt:g} s (the loops' common period)")
            n = k_on - int(pre.k[0])
            pre.run(n)
            self.veh_ticks += n * pre.n
            self.snaps[on] = pre.take(np.arange(pre.n))
        index = {w: i for i, w in enumerate(ws)}
        self.job_row = np.array([index[(float(j[1]), int(j[3]))] for j in self.jobs])
        self.job_on = np.array([float(j[2]) for j in self.jobs])
        self.job_mask = np.array([fault_mask(j[0]) for j in self.jobs])
        self.n_window = int(round(crit.window / dt))
        self.pre_ticks = self.veh_ticks        # vehicle-ticks of the pre-fault flights
        self.run_ticks: dict = {}              # vehicle-ticks simulated per distinct run (its key)
        self.batches = 0
        self.batch_rows = 0

    def key(self, j: int, v: float) -> tuple:
        """The distinct run of job ``j`` at loss ``v`` (identical runs, e.g. every fault set at v = 0, share one)."""
        fv = tuple(float(v) * m for m in self.job_mask[j])
        return (int(self.job_row[j]), float(self.job_on[j]), fv)

    def evaluate(self, idx, v, traces: bool = False) -> dict:
        """Run job ``idx[i]`` with loss ``v[i]`` on its rotors from its onset for the window.

        Returns {"lost", "reason" (str), "max_error_m"} arrays aligned with ``idx`` (and "traces": a list of
        (t, e) per entry if ``traces``; then rows are not dropped early)."""
        keys: dict = {}                       # identical runs (every v = 0) run once
        inv = np.array([keys.setdefault(self.key(j, vv), len(keys)) for j, vv in zip(idx, v)], dtype=np.int64)
        uniq = list(keys)
        order = sorted(range(len(uniq)), key=lambda u: self.onsets.index(uniq[u][1]))     # grouped by onset
        parts = [self.snaps[on].take([uniq[u][0] for u in grp]) for on, grp in groupby(order, lambda u: uniq[u][1])]
        b = parts[0] if len(parts) == 1 else Batch.concat(parts)
        ks = [uniq[u] for u in order]
        b.set_fault_events([[(key[1], key[2])] for key in ks])
        tracker = LossTracker([key[1] for key in ks], self.crit)
        rowmap = np.arange(len(ks))
        row_ticks = np.zeros(len(ks), dtype=np.int64)
        holder = {}
        tr_t = [[] for _ in ks] if traces else None
        tr_e = [[] for _ in ks] if traces else None

        rec = error_recorder(holder)
        seg = n_crashed = 0                 # ticks, crashed rows since the last compaction (row_ticks[rowmap] += seg)
        with np.errstate(all="ignore"):
            for step in range(self.n_window + 1):
                holder.clear()
                if traces:
                    alive = b.crashed == 0      # as simulate(): samples up to and including the crash tick
                b.tick(record=rec)
                self.veh_ticks += b.n
                seg += 1
                if "t" in holder:
                    tracker.update(rowmap, holder["t"], holder["e"])
                    if traces and step < self.n_window:
                        for r, ti, ei, al in zip(rowmap, holder["t"], holder["e"], alive):
                            if al:
                                tr_t[r].append(ti)
                                tr_e[r].append(ei)
                nc = np.count_nonzero(b.crashed)
                if nc != n_crashed:         # a row newly crashed (crash codes stay set; crash() skips the rows done)
                    tracker.crash(rowmap[b.crashed != 0])
                    n_crashed = nc
                if "t" in holder:
                    done = tracker.done[rowmap]
                    if done.all():
                        break
                    if not traces and done.sum() >= max(4, 0.25 * len(rowmap)):
                        row_ticks[rowmap] += seg
                        seg = n_crashed = 0
                        b = b.compact(~done)
                        rowmap = rowmap[~done]
        row_ticks[rowmap] += seg
        lost_u, reason_u = tracker.finish()
        for key, n in zip(ks, row_ticks):
            self.run_ticks[key] = self.run_ticks.get(key, 0) + int(n)
        self.batches += 1
        self.batch_rows += len(ks)
        sel = np.argsort(order)[inv]          # the batch row of each entry (order: batch row -> distinct run)
        out = {"lost": lost_u[sel], "reason": [REASONS[int(x)] for x in reason_u[sel]],
               "max_error_m": tracker.max_e[sel]}
        if traces:
            out["traces"] = [(np.array(tr_t[i]), np.array(tr_e[i])) for i in sel]
        return out


def run_chunk(spec: dict) -> dict:
    """Bisect the jobs of ``spec`` (one controller). Picklable in and out (processes, Dask)."""
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    crit = LossCriterion(**spec["criterion"])
    runner = ChunkRunner(spec["controller"], spec["jobs"], crit, spec.get("scenario", "case2"))
    hi, tol = spec.get("hi", 0.99), spec.get("tol", 0.01)
    at_lost = {}

    def evaluate(idx, v):
        r = runner.evaluate(idx, v)
        for j, vv, lost, rsn, mx in zip(idx, v, r["lost"], r["reason"], r["max_error_m"]):
            if lost:
                at_lost[(int(j), float(vv))] = (rsn, float(mx))
        return r["lost"]

    path: list = []         # with lookahead > 1: the runs on the bisection path (what lookahead = 1 simulates)
    ok, bad, lost0, evals = bisect_thresholds(evaluate, len(runner.jobs), 0.0, hi, tol, spec.get("probes", 1),
                                              spec.get("lookahead", 1), path)
    prm = runner.params
    rows = []
    for j, (label, w, on, seed) in enumerate(runner.jobs):
        rsn, mx = at_lost.get((j, float(bad[j])), ("", float("nan")))     # the run at v_lost
        rows.append({"controller": runner.controller, "faults": label, "wind_mps": float(w), "onset_s": float(on),
                     "seed": int(seed), "v_max": float(ok[j]), "v_lost": float(bad[j]), "nominal_lost": bool(lost0[j]),
                     "censored": bool(ok[j] >= hi - tol), "reason_at_v_lost": rsn, "max_error_at_v_lost_m": mx,
                     "evaluations": int(evals[j]),
                     "static_limit": static_limit(prm.vehicle, w, prm.plant.drag_coefficient)})
    path_ticks = runner.pre_ticks + sum(runner.run_ticks.get(k, 0) for k in {runner.key(j, v) for j, v in path}) \
        if path else runner.veh_ticks
    return {"rows": rows, "vehicle_seconds": runner.veh_ticks * runner.dt,
            "vehicle_seconds_on_path": path_ticks * runner.dt, "wall_s": time.perf_counter() - wall0,
            "cpu_s": time.process_time() - cpu0, "batches": runner.batches, "batch_rows": runner.batch_rows,
            "pid": os.getpid()}


def derived_scenario(base, fault_label: str, v: float, wind: float, onset: float, seed: int, duration=None,
                     name=None):
    """The Scenario a sweep job is equivalent to (for simulate(), the ROS loop, or a bag): ``base`` with no
    fault until ``onset``, then ``v`` on the rotors of ``fault_label``; wind ``wind`` m/s along +x from t = 0;
    turbulence seed ``seed``."""
    fv = [float(v) * m for m in fault_mask(fault_label)]
    return dataclasses.replace(
        base, name=name or f"{base.name}-sweep-r{fault_label}-v{v:g}-w{wind:g}-t{onset:g}-s{seed}",
        duration=float(duration if duration is not None else onset + LossCriterion().window),
        fault_schedule=Schedule([{"t": float(onset), "value": fv}], (0, 0, 0, 0), validate_fault, "sweep faults"),
        wind_schedule=Schedule([{"t": 0.0, "value": [float(wind), 0.0, 0.0]}], (0, 0, 0), validate_wind, "sweep wind"),
        turbulence=dataclasses.replace(base.turbulence, seed=int(seed)))


# ------------------------------------------------------------------------------------------------
# the whole sweep

def make_specs(controllers, fault_sets, winds, onsets, seeds, n_workers, crit: LossCriterion, scenario="case2",
               tol=0.01, hi=0.99, probes=1, lookahead=1):
    base = load_scenario(scenario)
    check_supported(base)
    seed_list = [base.turbulence.seed + i for i in range(seeds)]
    specs = []
    per = max(1, math.ceil(n_workers / max(1, len(controllers))))
    for c in controllers:
        jobs = [(f, float(w), float(o), s) for f in fault_sets for w in winds for o in onsets for s in seed_list]
        k = min(per, len(jobs))
        for i in range(k):
            part = jobs[i::k]
            specs.append({"controller": c, "jobs": part, "criterion": dataclasses.asdict(crit), "scenario": scenario,
                          "tol": tol, "hi": hi, "probes": probes, "lookahead": lookahead})
    return specs


def run_specs(specs, jobs: int | None = None, dask_address: str | None = None, progress=None, while_waiting=None):
    """Run chunk specs: in-process (jobs == 1), in a process pool, or on a Dask cluster (``while_waiting``:
    :func:`~vtolft_ros.studies.run_all`'s)."""
    results = []
    if dask_address:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--dask needs the 'distributed' package: pip install 'dask[distributed]'") from None
        client = Client(dask_address) if isinstance(dask_address, str) else dask_address
        try:
            futs = client.map(run_chunk, specs, pure=False)
            for f in futs:
                results.append(f.result())
                if progress:
                    progress(len(results), len(specs))
        finally:
            if isinstance(dask_address, str):
                client.close()
        return results
    return run_all(run_chunk, specs, jobs or os.cpu_count() or 1, progress, while_waiting=while_waiting)


CSV_FIELDS = ("controller", "faults", "wind_mps", "onset_s", "seed", "v_max", "v_lost", "nominal_lost", "censored",
              "reason_at_v_lost", "max_error_at_v_lost_m", "evaluations", "static_limit")


def sweep(out: Path, controllers=("proposed", "pid"), fault_sets=FAULT_SETS, winds=DEFAULT_WIND,
          onsets=DEFAULT_ONSETS, seeds=1, jobs=None, dask_address=None, crit: LossCriterion | None = None,
          tol=0.01, scenario="case2", progress=None, figures=True, probes=1, lookahead=2) -> dict:
    """Run the sweep and write ``out``/envelope.csv, envelope_<controller>.png, SUMMARY.md, sweep.json."""
    crit = crit or LossCriterion()
    for c in controllers:
        if c not in CONTROLLERS:
            raise ConfigError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}")
    for f in fault_sets:
        fault_mask(f)
    if seeds < 1:
        raise ConfigError("--seeds must be >= 1")
    check_search(probes, lookahead)
    if any(not (0.0 <= w <= 20.0) for w in winds):
        raise ConfigError("--wind values must be in [0, 20] m/s")
    base = load_scenario(scenario)
    if any(o < 0 or o + crit.window > 600 for o in onsets):
        raise ConfigError("--onset values must be >= 0 s")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n_workers = jobs or os.cpu_count() or 1
    if dask_address:
        n_workers = max(n_workers, 2)
    specs = make_specs(controllers, fault_sets, winds, onsets, seeds, n_workers, crit, scenario, tol, probes=probes,
                       lookahead=lookahead)
    wall0 = time.perf_counter()
    # the figures' matplotlib import once the first chunk has finished (on the core it left; the heat-map
    # processes below are forked with it)
    results = run_specs(specs, jobs=n_workers, dask_address=dask_address, progress=progress,
                        while_waiting=_import_matplotlib if figures else None)
    wall = time.perf_counter() - wall0
    rows = [r for res in results for r in res["rows"]]
    rows.sort(key=lambda r: (controllers.index(r["controller"]), list(fault_sets).index(r["faults"]), r["wind_mps"],
                             r["onset_s"], r["seed"]))
    veh_s = sum(r["vehicle_seconds"] for r in results)
    veh_path = sum(r.get("vehicle_seconds_on_path", r["vehicle_seconds"]) for r in results)
    info = {"scenario": scenario, "preset": base.preset, "controllers": list(controllers), "fault_sets": list(fault_sets),
            "winds_mps": list(winds), "onsets_s": list(onsets), "seeds": seeds, "tol": tol, "probes": probes, "lookahead": lookahead,
            "criterion": dataclasses.asdict(crit), "criterion_text": crit.describe(),
            "workers": n_workers, "dask": bool(dask_address), "chunks": len(specs),
            "vehicle_seconds": veh_s, "wall_s": wall, "vehicle_seconds_per_wall_s": veh_s / wall if wall > 0 else None,
            "vehicle_seconds_on_path": veh_path,
            "vehicle_seconds_on_path_per_wall_s": veh_path / wall if wall > 0 else None,
            "chunk_wall_s": [r["wall_s"] for r in results], "cpu_s": sum(r.get("cpu_s", 0.0) for r in results),
            "static_limit_hover": static_limit(base.params.vehicle),
            "turbulence": dataclasses.asdict(base.turbulence)}
    with open(out / "envelope.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        w.writeheader()
        w.writerows({k: (f"{r[k]:.4f}" if isinstance(r[k], float) else r[k]) for k in CSV_FIELDS} for r in rows)
    pngs = []
    if figures:
        maps = [([r for r in rows if r["controller"] == c], c, fault_sets, winds, onsets, out / f"envelope_{c}.png")
                for c in controllers]
        run_all(_heatmap_job, maps, 1 if dask_address else n_workers)      # one process per controller
        pngs = [m[-1].name for m in maps]
    info["figures"] = pngs
    (out / "SUMMARY.md").write_text(summary_markdown(rows, info, base.params))
    (out / "sweep.json").write_text(json.dumps({"info": info, "rows": rows}, indent=1, default=float))
    return {"info": info, "rows": rows}


def _import_matplotlib():
    import matplotlib.figure  # noqa: F401


def _heatmap_job(args):
    heatmap(*args)


def heatmap(rows, controller, fault_sets, winds, onsets, path):
    """One panel per fault set: wind (rows) x onset (columns) -> v_max (min over seeds); x = lost without fault."""
    from matplotlib.figure import Figure
    fs = [f for f in fault_sets if any(r["faults"] == f for r in rows)]
    fig = Figure(figsize=(3.2 * len(fs) + 1.2, 3.4), dpi=110, layout="constrained")
    axes = fig.subplots(1, len(fs), squeeze=False)[0]
    im = None
    for ax, f in zip(axes, fs):
        grid = np.full((len(winds), len(onsets)), np.nan)
        nom = np.zeros_like(grid, dtype=bool)
        for r in rows:
            if r["faults"] != f:
                continue
            i, j = list(winds).index(r["wind_mps"]), list(onsets).index(r["onset_s"])
            grid[i, j] = np.fmin(grid[i, j], r["v_max"])       # the smallest over the seeds
            nom[i, j] |= r["nominal_lost"]
        im = ax.imshow(grid, origin="lower", aspect="auto", vmin=0.0, vmax=0.6, cmap="viridis")
        for i in range(len(winds)):
            for j in range(len(onsets)):
                txt = "x" if nom[i, j] else ("" if np.isnan(grid[i, j]) else f"{grid[i, j]:.2f}")
                ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="w" if grid[i, j] < 0.35 else "k",
                        in_layout=False)
        ax.set_xticks(range(len(onsets)), [f"{o:g}" for o in onsets])
        ax.set_yticks(range(len(winds)), [f"{w:g}" for w in winds])
        ax.set(xlabel="fault onset (s)", ylabel="mean wind (m/s)", title=f"rotor{'s' if '+' in f else ''} {f}")
    if im is not None:
        fig.colorbar(im, ax=list(axes), label="largest tolerated loss v_max")
    fig.suptitle(f"{controller}: fault-tolerance envelope (x: lost without any fault)")
    fig.savefig(path)


def summary_markdown(rows, info, params) -> str:
    winds, fsets, ctrls = info["winds_mps"], info["fault_sets"], info["controllers"]
    lim0 = info["static_limit_hover"]
    lims = [static_limit(params.vehicle, w, params.plant.drag_coefficient) for w in winds]
    L = ["# Fault-tolerance envelope", "",
         f"Base scenario `{info['scenario']}` (preset `{info['preset']}`): the experiment's circle p0 = [0.5 cos 0.5t, "
         "0.5 sin 0.5t, 1 - e^-0.5t] m from the ground, mean wind along +x at the listed speed from t = 0 with the "
         f"scenario's Dryden turbulence (sigma {info['turbulence']['sigma']}, seeds {info['seeds']}), no fault before "
         "the onset, then a step loss of effectiveness v on the listed rotors.", "",
         f"**Loss of tracking**: {info['criterion_text']}. Each cell is the largest tolerated v found by bisection "
         f"on [0, 0.99) to {info['tol']:g}; the cells give the range over the onsets "
         f"{', '.join(f'{o:g}' for o in info['onsets_s'])} s and the seeds. `lost@0` = tracking already lost without "
         "any fault at that wind and onset (no envelope; left out of the range).", "",
         f"**Static hover limit** (any one or two faulty rotors, zero torque incl. yaw): 1 - m g / (4 f_max) = "
         f"{lim0:.3f}; with steady wind drag: " + ", ".join(f"{x:.3f} at {w:g} m/s" for x, w in zip(lims, winds)) + ".",
         ""]
    for f in fsets:
        L += [f"## Rotor{'s' if '+' in f else ''} {f}", "", "| controller | " + " | ".join(f"{w:g} m/s" for w in winds)
              + " |", "|---|" + "---|" * len(winds)]
        for c in ctrls:
            cells = []
            for w in winds:
                rr = [r for r in rows if r["controller"] == c and r["faults"] == f and r["wind_mps"] == w]
                if not rr:
                    cells.append("-")
                    continue
                nl = sum(r["nominal_lost"] for r in rr)
                txt = span([r["v_max"] for r in rr if not r["nominal_lost"]], ".2f", "-")
                if nl:
                    txt = (txt + f" (lost@0 in {nl}/{len(rr)})") if nl < len(rr) else f"lost@0 ({nl}/{len(rr)})"
                cells.append(txt)
            L.append(f"| {c} | " + " | ".join(cells) + " |")
        L += ["| static limit | " + " | ".join(f"{x:.3f}" for x in lims) + " |", ""]
    if "proposed" in ctrls:
        L += ["## The proposed controller against the static limit", ""]
        for f in fsets:
            rr = [r for r in rows if r["controller"] == "proposed" and r["faults"] == f and not r["nominal_lost"]]
            if not rr:
                continue
            worst = min(r["v_max"] for r in rr)
            best = max(r["v_max"] for r in rr)
            L.append(f"- rotor{'s' if '+' in f else ''} {f}: v_max {worst:.2f}-{best:.2f} over all winds/onsets/seeds "
                     f"where it tracks without a fault, i.e. {100 * worst / lim0:.0f}-{100 * best / lim0:.0f} % of the "
                     f"static hover limit {lim0:.3f}.")
        L.append("")
    L += ["## Run statistics", ""]
    vs = info.get("vehicle_seconds_per_wall_s")
    L.append(f"- {len(rows)} jobs in {info['chunks']} chunks on {info['workers']} worker(s)"
             f"{' (Dask)' if info['dask'] else ''}; {info['vehicle_seconds']:.0f} simulated vehicle-seconds in "
             f"{info['wall_s']:.1f} s wall = {vs:.0f} vehicle-s per wall-s ({info['vehicle_seconds'] / info['cpu_s']:.0f} "
             "per CPU-s of the workers; the machine's other load shows as the difference)." if vs and info.get("cpu_s")
             else "")
    vp = info.get("vehicle_seconds_on_path")
    if vs and vp is not None and info.get("lookahead", 1) > 1:
        L.append(f"- Bisection lookahead {info['lookahead']}: {vp:.0f} of those vehicle-seconds are runs on the "
                 f"bisection path (what lookahead 1 simulates, in {info['lookahead']} times more rounds) = "
                 f"{vp / info['wall_s']:.0f} per wall-s; the rest are the points off the path.")
    L += ["- Outputs: `envelope.csv` (one row per controller/fault set/wind/onset/seed), `envelope_<controller>.png`, "
          "`sweep.json`.", ""]
    return "\n".join(L)
