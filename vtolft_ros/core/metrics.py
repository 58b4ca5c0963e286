# SPDX-License-Identifier: Apache-2.0
"""Tracking metrics of the paper (Tables 2, 4, 6) and the ones engineers look at.

Definitions (PAPER_NOTES; the paper defines none of them):
- MD, SD: pool the signed components of e = p - p0 over the steady-state window (t >= t_ss; all
  three axes together), then their mean (MD) and standard deviation (SD, population, ddof = 0).
- RMSE, max: of |e| over the same window. Per-axis mean / std / max|.| too.
- CT (convergence time): the first time at which |e| drops below ``ct_threshold`` (m) and stays
  below it for at least ``ct_hold`` (s); None if that never happens.
- EC: mean total actual rotor thrust over the whole run, sum_i int f_i dt / T (N).
- MT: mean compute time of one control step (us), position and attitude separately.
"""

from __future__ import annotations

import numpy as np


def tracking_metrics(t, p, p0, t_ss: float) -> dict:
    t = np.asarray(t, float)
    e = np.asarray(p, float) - np.asarray(p0, float)
    mask = t >= t_ss - 1e-9
    per_axis: dict[str, dict[str, float]] = {}
    out: dict[str, object] = {"md_m": None, "sd_m": None, "rmse_m": None, "max_error_m": None, "per_axis": per_axis}
    if not mask.any():
        return out
    es = e[mask]
    pooled = es.reshape(-1)
    n = np.linalg.norm(es, axis=1)
    out.update(md_m=float(pooled.mean()), sd_m=float(pooled.std()), rmse_m=float(np.sqrt(np.mean(n * n))),
               max_error_m=float(n.max()))
    per_axis.update({ax: {"mean_m": float(es[:, i].mean()), "std_m": float(es[:, i].std()),
                          "max_abs_m": float(np.abs(es[:, i]).max())} for i, ax in enumerate("xyz")})
    return out


def convergence_time(t, err_norm, threshold: float, hold: float):
    """First time |e| drops below ``threshold`` and stays below for ``hold`` s (or to the end of the run)."""
    t = np.asarray(t, float)
    below = np.asarray(err_norm, float) < threshold
    n = len(t)
    i = 0
    while i < n:
        if not below[i]:
            i += 1
            continue
        j = i
        while j < n and below[j]:
            j += 1
        if j == n or t[j] - t[i] >= hold - 1e-9:
            return float(t[i])
        i = j
    return None


def energy_consumption(t, thrusts, end_time=None) -> float:
    """EC = sum_i int f_i dt / T (N): thrusts zero-order held from each sample to the next.

    The last sample is held for the median sample period (or to ``end_time``), so a run of N
    uniformly spaced samples of constant thrust F gives exactly F.
    """
    t = np.asarray(t, float)
    f = np.asarray(thrusts, float)
    if f.ndim == 2:
        f = f.sum(axis=1)
    if len(t) == 0:
        return float("nan")
    if len(t) == 1:
        return float(f[0])
    dt = np.diff(t)
    last = (end_time - t[-1]) if end_time is not None else float(np.median(dt))
    w = np.append(dt, last)
    return float(np.sum(f * w) / np.sum(w))
