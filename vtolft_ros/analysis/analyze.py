# SPDX-License-Identifier: Apache-2.0
"""``vtolft analyze``: everything computed from one bag, as one JSON-ready dict.

The summary keys are those of ``vtolft sim --json`` / ``vtolft run --json`` with the same meaning
and the same numbers (the metrics come from :func:`vtolft_ros.core.simulation.run_metrics`, the
single implementation), plus ``fault_phases``, ``saturation``, ``estimator``, ``diagnosis`` (the
fault estimate scored against the truth, :mod:`.diagnosis`), ``settings``,
``partial`` and ``warnings``. Definitions: docs/analysis.md and the report's "Definitions".
"""

from __future__ import annotations

import json
import math
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.quaternion import quat_conj, quat_mul
from ..core.scenario import load_preset, load_scenario
from ..core.simulation import run_metrics
from ..errors import BagError, ConfigError, VtolftError
from ..topics import DEFAULT_NAMESPACE
from . import signals as S
from .diagnosis import score_run
from .rundata import bag_info, load_run

#: the metric settings without a run description or flag: steady-state start (s), CT threshold (m), CT hold (s)
DEFAULTS = {"steady_state_start": 10.0, "ct_threshold": 0.1, "ct_hold": 1.0}
DEFAULT_F_MAX = 5.4          # N, Section 6 of the paper ("maximum output of each propeller")

#: the keys `vtolft sim --json` prints (same meaning here), which `vtolft run` prints too (plus its own)
SUMMARY_KEYS = ("scenario", "controller", "duration_s", "md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s",
                "crashed", "crash_reason", "end_reason", "per_axis", "mt_position_us", "mt_attitude_us")


@dataclass
class Options:
    """Analysis settings; None = from the bag's run description (vtolft_run.json) or the default."""
    namespace: str | None = None
    steady_state_start: float | None = None
    ct_threshold: float | None = None
    ct_hold: float | None = None
    recovery_factor: float = S.DEFAULT_RECOVERY_FACTOR
    recovery_floor_m: float = S.DEFAULT_RECOVERY_FLOOR_M
    recovery_cap_m: float = S.DEFAULT_RECOVERY_CAP_M
    f_max: float | None = None
    sat_tol_n: float = S.DEFAULT_SAT_TOL_N
    max_lag_s: float = S.DEFAULT_MAX_LAG_S

    def validate(self) -> "Options":
        for k, flag in (("ct_threshold", "--ct-threshold"), ("ct_hold", "--ct-hold"),
                        ("recovery_factor", "--recovery-factor"), ("recovery_floor_m", "--recovery-floor"),
                        ("recovery_cap_m", "--recovery-cap"),
                        ("f_max", "--f-max"), ("max_lag_s", "--max-lag")):
            v = getattr(self, k)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{flag} must be a finite number > 0 (got {v})")
        if self.steady_state_start is not None and not (math.isfinite(self.steady_state_start)
                                                        and self.steady_state_start >= 0):
            raise ConfigError(f"--steady-state-start must be >= 0 s (got {self.steady_state_start})")
        if self.recovery_cap_m < self.recovery_floor_m:
            raise ConfigError(f"--recovery-cap ({self.recovery_cap_m} m) must be >= --recovery-floor "
                              f"({self.recovery_floor_m} m)")
        if not (math.isfinite(self.sat_tol_n) and self.sat_tol_n >= 0):
            raise ConfigError(f"--sat-tol must be >= 0 N (got {self.sat_tol_n})")
        return self


# --------------------------------------------------------------------------------------- locations

def bag_dir_of(path) -> Path | None:
    """The bag directory of ``path`` (itself, or the directory of a bare .mcap that is part of one)."""
    p = Path(path)
    if p.is_dir():
        return p
    if (p.parent / "metadata.yaml").is_file() or (p.parent / "vtolft_run.json").is_file():
        return p.parent
    return None


def run_dir_of(path) -> Path | None:
    """The `vtolft run` directory holding the bag (OUT/bag, OUT/params, OUT/summary.json), if any."""
    b = bag_dir_of(path)
    if b is None:
        return None
    r = b.resolve().parent
    if (r / "summary.json").is_file() or ((r / "params").is_dir() and (r / "logs").is_dir()):
        return r
    return None


def default_report_dir(path) -> Path:
    """``<run dir>/report`` for a bag in a `vtolft run` directory, else ``<bag>_report`` beside the bag."""
    r = run_dir_of(path)
    if r is not None:
        return r / "report"
    b = bag_dir_of(path) or Path(path)
    return b.with_name(b.name.removesuffix(".part").removesuffix(".mcap") + "_report")


def _f_max(bag, info: dict, override) -> tuple[float, str]:
    if override is not None:
        return float(override), "--f-max"
    r = run_dir_of(bag)
    if r is not None and (r / "params" / "plant_simulator.yaml").is_file():
        with suppress(Exception):  # noqa: BLE001 - fall through to the next source
            import yaml
            doc = yaml.safe_load((r / "params" / "plant_simulator.yaml").read_text())
            v = float(doc["/**"]["ros__parameters"]["vehicle"]["rotor_thrust_max"])
            return v, f"vehicle.rotor_thrust_max in {r / 'params' / 'plant_simulator.yaml'}"
    if info.get("scenario"):
        with suppress(VtolftError, OSError, ValueError):
            sc = load_scenario(str(info["scenario"]))
            return float(sc.params.vehicle.rotor_thrust_max), f"vehicle.rotor_thrust_max of scenario {sc.name}"
    if info.get("preset"):
        with suppress(VtolftError, OSError, ValueError):
            return float(load_preset(str(info["preset"])).vehicle.rotor_thrust_max), \
                f"vehicle.rotor_thrust_max of preset {info['preset']}"
    return DEFAULT_F_MAX, "default (paper Section 6: 5.4 N)"


def _fnum(d, k):
    with suppress(KeyError, TypeError, ValueError):
        v = float(d[k])
        return v if math.isfinite(v) else None
    return None


def _merge_faults(faults):
    """Fault phases: each change of the fault vector (repeats of the same vector are not a change)."""
    out = []
    for t, v in sorted(faults, key=lambda f: f[0]):
        v = tuple(float(x) for x in v)
        if out and out[-1][1] == v:
            continue
        out.append((float(t), v))
    return out


# ------------------------------------------------------------------------------------------ analysis

def analyze_bag(bag, options: Options | None = None):
    """(result dict, RunData) for the bag directory or .mcap file ``bag``."""
    opts = (options or Options()).validate()
    p = Path(bag)
    if not p.exists():
        raise BagError(f"{bag} does not exist; give a bag directory or an .mcap file")
    ns = opts.namespace
    if ns is None:
        ns = DEFAULT_NAMESPACE
        with suppress(OSError):
            ns = bag_info(p).get("namespace") or DEFAULT_NAMESPACE
    rd = load_run(p, ns)
    return analyze_run(rd, opts), rd


def analyze_run(rd, options: Options | None = None) -> dict:
    """The analysis of loaded run data (see the module docstring for the keys)."""
    opts = (options or Options()).validate()
    info = dict(rd.info or {})
    warnings = list(rd.warnings)
    pos, att = rd.pos, rd.att
    if not len(pos["t"]):
        raise BagError(f"bag {rd.bag_path}: no position tick found (no odometry message has the stamp of a "
                       f"reference message{'; the bag is truncated before the first one' if rd.truncated else ''});"
                       " nothing to analyse")
    if not info:
        warnings.append("no run description (vtolft_run.json) beside the bag: scenario unknown, settings are "
                        "defaults or flags")
    t_ss, ct_thr, ct_hold = (getattr(opts, k) if getattr(opts, k) is not None else float(info.get(k, v))
                             for k, v in DEFAULTS.items())
    m = run_metrics(pos, att, t_ss, ct_thr, ct_hold)
    dpos = rd.diagnostics.get("vtolft/position_controller", {})
    datt = rd.diagnostics.get("vtolft/attitude_controller", {})
    dplant = rd.diagnostics.get("vtolft/plant_simulator", {})
    t_last = float(pos["t"][-1])
    if info.get("source") == "vtolft sim" and info.get("duration_s") is not None and not rd.truncated:
        duration = float(info["duration_s"])          # what `vtolft sim` printed (plant steps run x dt)
    else:
        duration = round(t_last + 1.0 / 120.0, 6)     # what `vtolft run` prints (last position tick + 1/120 s)
    end_reason = info.get("end_reason") or dplant.get("end_reason")
    crashed = bool(info["crashed"]) if "crashed" in info else bool(end_reason and end_reason.startswith("crashed"))
    crash_reason = end_reason[len("crashed: "):] if crashed and end_reason and end_reason.startswith("crashed: ") \
        else None
    controller = info.get("controller") or dpos.get("controller") or datt.get("controller")
    rtf = None
    rdir = run_dir_of(rd.bag_path) if rd.bag_path else None
    if rdir is not None and (rdir / "summary.json").is_file():
        with suppress(OSError, ValueError):
            rtf = json.loads((rdir / "summary.json").read_text()).get("real_time_factor")
    out = {"scenario": info.get("scenario"), "controller": controller, "duration_s": duration,
           "md_m": m.get("md_m"), "sd_m": m.get("sd_m"), "rmse_m": m.get("rmse_m"),
           "max_error_m": m.get("max_error_m"), "ec_n": m.get("ec_n"), "ct_s": m.get("ct_s"),
           "crashed": crashed, "crash_reason": crash_reason, "end_reason": end_reason, "per_axis": m.get("per_axis"),
           "mt_position_us": _fnum(dpos, "compute_time_mean_us"), "mt_attitude_us": _fnum(datt, "compute_time_mean_us"),
           "real_time_factor": rtf, "bag": str(rd.bag_path)}
    out.update({k: info[k] for k in ("mode", "domain_id") if k in info})   # what `vtolft run --json` adds
    if out["mt_position_us"] is None or out["mt_attitude_us"] is None:
        warnings.append("MT unknown: no controller compute_time_mean_us in /diagnostics"
                        + (" (lost with the truncated end of the bag)" if rd.truncated else ""))
    if rd.truncated:
        warnings.append(f"truncated: the bag is incomplete ({'; '.join(rd.problems) or 'no footer'}); the analysis "
                        f"covers the recovered part, {float(pos['t'][0]):.3f}-{t_last:.3f} s"
                        + (f" of a {float(info['duration_s']):g} s run" if info.get("duration_s") else ""))
    if m.get("md_m") is None:
        warnings.append(f"the data end at {t_last:.3f} s, before the steady-state start {t_ss:g} s: MD, SD, RMSE, "
                        "max and per-axis are undefined")
    f_max, f_src = _f_max(rd.bag_path or ".", info, opts.f_max)
    if f_src.startswith("default"):
        warnings.append(f"f_max not found in the run's parameters; assumed {f_max:g} N for the saturation fractions")

    en = np.linalg.norm(pos["p"] - pos["p0"], axis=1)
    have_cmd = not np.isnan(att["rotor_cmd"]).all() if len(att["t"]) else False
    missing = set(rd.topics_missing)
    ns = rd.namespace.rstrip("/")

    # fault phases
    phases = []
    fl = _merge_faults(rd.faults)
    if not fl:
        warnings.append(f"no {ns}/fault_active messages: fault phases unknown")
    for i, (t0, v) in enumerate(fl):
        t1 = fl[i + 1][0] if i + 1 < len(fl) else None
        mk = (pos["t"] >= t0 - 1e-9) & ((pos["t"] < t1 - 1e-9) if t1 is not None else True)
        prev = fl[i - 1][0] if i else -math.inf
        pre = (pos["t"] >= max(t_ss, prev) - 1e-9) & (pos["t"] < t0 - 1e-9)
        pre_rmse = S.rms(en[pre]) if pre.any() else None
        thr = S.recovery_threshold(pre_rmse, opts.recovery_factor, opts.recovery_floor_m, opts.recovery_cap_m)
        rec = S.recovery(pos["t"][mk], en[mk], t0, thr, ct_hold)
        ma = (att["t"] >= t0 - 1e-9) & ((att["t"] < t1 - 1e-9) if t1 is not None else True)
        steady = mk & (pos["t"] >= t_ss - 1e-9)
        phases.append({"index": i, "fault": list(v), "nominal": not any(v), "onset_s": t0,
                       "end_s": t1 if t1 is not None else float(max(t_last, t0)),
                       "pre_fault_rmse_m": pre_rmse, "recovery_threshold_m": thr, **rec,
                       "steady_rmse_m": S.rms(en[steady]) if steady.any() else None,
                       "saturation": S.saturation_fractions(att["rotor_cmd"][ma], f_max, opts.sat_tol_n)
                       if have_cmd else None})
    sat_all = S.saturation_fractions(att["rotor_cmd"], f_max, opts.sat_tol_n) if have_cmd else None
    if not have_cmd:
        warnings.append(f"no {ns}/rotor_thrust_cmd: rotor saturation fractions unknown")

    # estimators
    est = {}
    for key, src, etopic, ttopic, e_arr, tr_arr, unit, frame in (
            ("position", pos, "position_controller/estimate", "disturbance/force", "u_hat", "dist_force", "m/s^2",
             "world"),
            ("attitude", att, "attitude_controller/estimate", "disturbance/torque", "tau_hat", "dist_torque", "N m",
             "base_link")):
        lacking = [f"{ns}/{t}" for t in (etopic, ttopic) if f"{ns}/{t}" in missing]
        sec = {"estimate": f"{ns}/{etopic}", "truth": f"{ns}/{ttopic}", "unit": unit, "frame": frame}
        if lacking:
            sec["missing"] = lacking
            sec["note"] = f"not computed: the bag has no {' and no '.join(lacking)}"
            warnings.append(f"estimator ({key}): {sec['note']}")
        else:
            q = S.estimate_quality(src["t"], src[e_arr], att["t"], att[tr_arr], t_ss, opts.max_lag_s)
            if q is None:
                sec["note"] = "not computed: no samples with both estimate and truth after the steady-state start"
                warnings.append(f"estimator ({key}): {sec['note']}")
            else:
                sec.update(q)
                e_ok = src[e_arr][~np.isnan(src[e_arr]).any(axis=1)]
                if len(e_ok) and not np.any(e_ok):
                    sec["note"] = "the estimate is identically zero (this controller has no estimator)"
        est[key] = sec

    partial = bool(rd.truncated or any(f"{ns}/{t}" in missing for t in (
        "rotor_thrust_cmd", "position_controller/estimate", "attitude_controller/estimate", "disturbance/force",
        "disturbance/torque", "fault_active", "attitude_controller/q_c_filtered")))
    if missing:
        warnings.append("topics missing from the bag: " + ", ".join(sorted(missing)))
    out["realism"] = _realism(info, pos, att, t_ss)
    out.update(fault_phases=phases, saturation={"f_max_n": f_max, "per_rotor": sat_all}, estimator=est,
               settings={"steady_state_start_s": t_ss, "ct_threshold_m": ct_thr, "ct_hold_s": ct_hold,
                         "recovery_factor": opts.recovery_factor, "recovery_floor_m": opts.recovery_floor_m,
                         "recovery_cap_m": opts.recovery_cap_m,
                         "recovery_hold_s": ct_hold, "f_max_n": f_max, "f_max_source": f_src,
                         "sat_tol_n": opts.sat_tol_n, "max_lag_s": opts.max_lag_s, "namespace": rd.namespace},
               data={"t_start_s": float(pos["t"][0]), "t_end_s": t_last, "position_ticks": int(len(pos["t"])),
                     "attitude_ticks": int(len(att["t"])), "truncated": bool(rd.truncated),
                     "topics_missing": sorted(missing)},
               partial=partial, warnings=warnings)
    out["diagnosis"] = score_run(rd, t_last)   # None without a fault_estimate in the bag
    return out


def _realism(info: dict, pos: dict, att: dict, t_ss: float) -> dict:
    """Measured state vs truth, the controllers' model vs the vehicle, gusts (from the run description)."""
    sens = info.get("sensors")
    out = {"sensors": (sens or {}).get("description") if sens else "off (the controllers got the true state)",
           "state_source": "ground_truth/odometry" if "p_meas" in pos else "odometry",
           "model_error": info.get("model_error_text", "none"),
           "vehicle_truth": info.get("vehicle_truth"), "vehicle_model": info.get("vehicle_model"),
           "gusts": info.get("gusts") or []}
    if "p_meas" in pos and len(pos["t"]):
        win = pos["t"] >= t_ss - 1e-9
        e_meas = np.linalg.norm(pos["p_meas"] - pos["p0"], axis=1)
        dq = [quat_mul(quat_conj(a), b) for a, b in zip(att["q"], att["q_meas"])]
        ang = np.array([2.0 * math.atan2(math.sqrt(x[1] ** 2 + x[2] ** 2 + x[3] ** 2), abs(x[0])) for x in dq])
        out["measurement_error"] = {
            "position_rms_m": S.rms(np.linalg.norm(pos["p_meas"] - pos["p"], axis=1)),
            "velocity_rms_m_s": S.rms(np.linalg.norm(pos["v_meas"] - pos["v"], axis=1)),
            "attitude_rms_deg": math.degrees(S.rms(ang)) if len(ang) else None,
            "rate_rms_rad_s": S.rms(np.linalg.norm(att["w_meas"] - att["w"], axis=1))}
        out["rmse_measured_m"] = S.rms(e_meas[win]) if win.any() else None
    return out
