# SPDX-License-Identifier: Apache-2.0
"""Signal-level metrics of the bag analysis beyond the paper's (pure numpy, tested on synthetic signals):
fault recovery, rotor saturation, estimate vs truth. The paper's metrics (MD, SD, RMSE, max, per-axis, CT,
EC) are :mod:`vtolft_ros.core.metrics`.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.metrics import convergence_time

DEFAULT_RECOVERY_FACTOR = 1.5
DEFAULT_RECOVERY_FLOOR_M = 0.1
DEFAULT_RECOVERY_CAP_M = 1.0
DEFAULT_SAT_TOL_N = 1e-6
DEFAULT_MAX_LAG_S = 2.0


def _f(x):
    return None if x is None or not math.isfinite(x) else float(x)


def rms(x) -> float | None:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def recovery_threshold(pre_fault_rmse, factor: float = DEFAULT_RECOVERY_FACTOR,
                       floor: float = DEFAULT_RECOVERY_FLOOR_M, cap: float = DEFAULT_RECOVERY_CAP_M) -> float:
    """min(max(factor * pre-fault steady RMSE, floor), cap) (m); ``floor`` if there is no pre-fault RMSE.

    The cap keeps a run that had no steady state before the fault (already diverged, |e| of metres)
    from "recovering" into a threshold as large as its failure."""
    if pre_fault_rmse is None or not math.isfinite(pre_fault_rmse):
        return float(floor)
    return float(min(max(factor * pre_fault_rmse, floor), cap))


def recovery(t, err_norm, onset: float, threshold: float, hold: float) -> dict:
    """Peak |e| after ``onset`` and recovery below ``threshold`` (samples ``t``, ``err_norm`` of one phase).

    ``peak_error_m`` / ``peak_time_s``: max of |e| over the samples (t >= onset). Recovery: if the
    peak stays below ``threshold`` the fault never pushed |e| out of the band, recovery time 0;
    otherwise the first time after the peak at which |e| < threshold and stays below it for
    ``hold`` s (or until the samples end), as CT. ``recovery_time_s`` is that time minus ``onset``
    (None if |e| never gets back below).
    """
    t = np.asarray(t, float)
    e = np.asarray(err_norm, float)
    m = t >= onset - 1e-9
    t, e = t[m], e[m]
    out = {"peak_error_m": None, "peak_time_s": None, "exceeded": None, "recovered": None,
           "recovered_at_s": None, "recovery_time_s": None}
    if not len(t):
        return out
    i = int(np.argmax(e))
    out.update(peak_error_m=float(e[i]), peak_time_s=float(t[i]))
    if e[i] < threshold:
        out.update(exceeded=False, recovered=True, recovered_at_s=float(t[0]), recovery_time_s=0.0)
        return out
    tr = convergence_time(t[i:], e[i:], threshold, hold)
    out.update(exceeded=True, recovered=tr is not None, recovered_at_s=tr,
               recovery_time_s=None if tr is None else float(tr - onset))
    return out


def saturation_fractions(cmd, f_max: float, tol: float = DEFAULT_SAT_TOL_N) -> list | None:
    """Per rotor ``{"low", "high", "total"}``: share of samples with cmd <= tol (at 0) or >= f_max - tol.

    Rows with a NaN (no command recorded at that tick) are left out; None if no row is left.
    """
    c = np.asarray(cmd, float)
    if c.ndim != 2 or not len(c):
        return None
    c = c[~np.isnan(c).any(axis=1)]
    if not len(c):
        return None
    lo = np.mean(c <= tol, axis=0)
    hi = np.mean(c >= f_max - tol, axis=0)
    return [{"low": float(a), "high": float(b), "total": float(a) + float(b)} for a, b in zip(lo, hi)]


def xcorr_lag(est, truth, dt: float, max_lag_s: float = DEFAULT_MAX_LAG_S) -> tuple[float | None, float | None]:
    """Lag (s) maximising the cross-correlation of two uniformly sampled signals, and that correlation.

    Positive lag: ``est`` lags ``truth`` (est(t) ~ truth(t - lag)). Means are removed; the peak is
    searched over |lag| <= max_lag_s and refined by a parabola through the three best samples. The
    correlation is normalised (1 = same shape). (None, None) if either signal is constant; lag None
    if the maximum is at the edge of the search window (no peak within +-max_lag_s).
    """
    a = np.asarray(est, float) - np.mean(est)
    b = np.asarray(truth, float) - np.mean(truth)
    n = len(a)
    if n < 3 or len(b) != n:
        return None, None
    na, nb = float(np.sqrt(np.sum(a * a))), float(np.sqrt(np.sum(b * b)))
    scale = max(float(np.max(np.abs(est))), float(np.max(np.abs(truth))), 1e-300)
    if na <= 1e-9 * scale * math.sqrt(n) or nb <= 1e-9 * scale * math.sqrt(n) or na == 0 or nb == 0:
        return None, None
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    c = np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(b, nfft)), nfft)   # c[k] = sum a[m] b[m-k]
    kmax = int(min(n - 1, max(1, round(max_lag_s / dt))))
    lags = np.arange(-kmax, kmax + 1)
    vals = c[lags % nfft]
    j = int(np.argmax(vals))
    if kmax < n - 1 and j in (0, len(vals) - 1):
        return None, float(vals[j] / (na * nb))   # at the edge of the window: no peak inside it
    frac = 0.0
    if 0 < j < len(vals) - 1:
        y0, y1, y2 = vals[j - 1], vals[j], vals[j + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            frac = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
    return float((lags[j] + frac) * dt), float(vals[j] / (na * nb))


def estimate_quality(t_est, est, t_true, truth, t_start: float, max_lag_s: float = DEFAULT_MAX_LAG_S) -> dict | None:
    """Estimate vs truth per axis over t >= t_start: RMSE, bias, truth RMS/std, lag and correlation.

    The truth is linearly interpolated onto the estimate's sample times (identity when both come
    from the same ticks). For the lag both are put on a uniform grid of the estimate's median
    sample period. Samples with NaN are dropped. None if nothing is left.
    """
    te = np.asarray(t_est, float)
    e = np.asarray(est, float).reshape(len(te), -1)
    tt = np.asarray(t_true, float)
    x = np.asarray(truth, float).reshape(len(tt), -1)
    okt = ~np.isnan(x).any(axis=1)
    tt, x = tt[okt], x[okt]
    if len(tt) < 2:
        return None
    m = (te >= t_start - 1e-9) & ~np.isnan(e).any(axis=1) & (te >= tt[0] - 1e-9) & (te <= tt[-1] + 1e-9)
    te, e = te[m], e[m]
    if len(te) < 3:
        return None
    same = len(te) == len(tt) and np.array_equal(te, tt)
    xi = x if same else np.column_stack([np.interp(te, tt, x[:, i]) for i in range(x.shape[1])])
    dt = float(np.median(np.diff(te)))
    grid = np.arange(te[0], te[-1] + 0.5 * dt, dt) if dt > 0 else te
    axes = {}
    for i, ax in enumerate("xyz"[: e.shape[1]]):
        d = e[:, i] - xi[:, i]
        lag, corr = xcorr_lag(np.interp(grid, te, e[:, i]), np.interp(grid, te, xi[:, i]), dt, max_lag_s) \
            if dt > 0 else (None, None)
        axes[ax] = {"rmse": float(np.sqrt(np.mean(d * d))), "bias": float(np.mean(d)),
                    "truth_rms": float(np.sqrt(np.mean(xi[:, i] ** 2))), "truth_std": float(np.std(xi[:, i])),
                    "lag_s": _f(lag), "corr": _f(corr)}
    return {"samples": int(len(te)), "t_start_s": float(te[0]), "t_end_s": float(te[-1]), "axes": axes}
