# SPDX-License-Identifier: Apache-2.0
"""The per-bag report: ``report.md`` + the figures + ``analysis.json`` in one directory.

:func:`write_report` is what the orchestrator calls after a run and what ``vtolft analyze`` does.
The markdown reads without running anything: metrics, fault phases, saturation, estimators,
figures, the definitions used and every warning (partial / truncated data first).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import BagError
from ..summary import json_safe, na as _v, vec as _vec
from .analyze import analyze_bag, default_report_dir
from .diagnosis import markdown as diag_md

DEFINITIONS = """\
- **Tracking error** e = p - p0 at each position tick (120 Hz): the true position p (odometry, or
  ground_truth/odometry when the controllers got a measured state) and the reference p0 the
  position controller used at that tick (same stamp).
- **MD / SD** (paper Tables 2, 4, 6): mean and standard deviation (population) of the signed error
  components of all three axes pooled, over the steady-state window t >= {tss:g} s.
- **RMSE / max**: root mean square and maximum of |e| over the same window; per axis: mean, std and
  max |.| of each component.
- **CT** (convergence time): the first time |e| drops below {ctt:g} m and stays below it for
  {cth:g} s (or until the end of the run); "n/a" if that never happens.
- **EC** (energy consumption): mean total actual rotor thrust sum_i int f_i dt / T (N) over the whole
  run, thrusts held from each attitude tick to the next.
- **MT**: mean compute time of one control step (us), from the controllers' /diagnostics
  `compute_time_mean_us` (last value in the bag).
- **Fault phase**: each change of the fault vector v on `fault_active` starts a phase, which lasts
  until the next change (or the end of the data). Phase 0 is the fault-free start.
- **Peak |e|**: max |e| within the phase (onset <= t < next onset).
- **Recovery threshold** = min(max({rf:g} x pre-fault RMSE, {rfl:g} m), {rcap:g} m), the pre-fault
  RMSE being the RMSE of |e| over the previous phase's part after the steady-state start (only the
  floor if that part is empty). The cap stops a run that had already diverged before the fault
  from "recovering" into a threshold of metres. **Recovery time**: from the onset to the first
  time after the peak at which |e| is below the threshold and stays below for {rh:g} s (or until
  the phase ends); 0 if the peak never reaches the threshold; "not recovered" if it never gets
  back within the phase.
- **Steady RMSE** (per phase): RMSE of |e| within the phase, after the steady-state start.
- **Saturation fraction**: share of attitude ticks at which a rotor command `rotor_thrust_cmd` is at
  0 (<= {tol:g} N) or at f_max = {fmax:g} N (>= f_max - {tol:g} N) ({fsrc}).
- **Estimator quality**: estimate vs the plant's true lumped disturbance after the steady-state
  start — position loop u_u^ vs `disturbance/force` (m/s^2, world; truth interpolated to the 120 Hz
  ticks), attitude loop tau_u^ vs `disturbance/torque` (N m, body). RMSE and bias (mean of
  estimate - truth) per axis; **lag**: the shift (|lag| <= {lag:g} s, parabolic sub-sample
  refinement) maximising the cross-correlation of the mean-removed signals, positive = the
  estimate lags the truth; **corr**: that correlation, normalised (1 = same shape).
"""


def _pct(x):
    return "n/a" if x is None else f"{100 * x:.1f} %"


def render_markdown(result: dict, figures: list) -> str:
    r = result
    st = r.get("settings", {})
    title = f"{r.get('scenario') or 'unknown scenario'} / {r.get('controller') or 'unknown controller'}"
    d = r.get("data", {})
    L = [f"# Run report: {title}", "", f"Bag: `{r.get('bag')}`  ",
         f"Data: {d.get('t_start_s', 0):.3f}-{d.get('t_end_s', 0):.3f} s, {d.get('position_ticks')} position "
         f"ticks, {d.get('attitude_ticks')} attitude ticks  ",
         f"Duration {_v(r.get('duration_s'), '{:.3f}', ' s')}; end: {r.get('end_reason') or 'unknown'}; "
         f"crashed: {'**yes**' if r.get('crashed') else 'no'}", ""]
    if r.get("partial") or r.get("warnings"):
        L += ["## Warnings", ""]
        if r.get("partial"):
            L += ["> **Partial analysis**: " + ("the bag is truncated; only the recovered part is analysed. "
                                               if d.get("truncated") else "")
                  + ("some topics are missing; the sections that need them say so." if d.get("topics_missing")
                     else ""), ""]
        L += [f"- {w}" for w in r.get("warnings", [])] + [""]
    L += ["## Metrics", "", "| Metric | Value | Definition |", "|---|---|---|"]
    tss = st.get("steady_state_start_s")
    L.append(f"| MD | {_v(r.get('md_m'), unit=' m')} | mean of pooled signed error components, t >= {tss:g} s |")
    L.append(f"| SD | {_v(r.get('sd_m'), unit=' m')} | std of pooled signed error components, t >= {tss:g} s |")
    L.append(f"| RMSE | {_v(r.get('rmse_m'), unit=' m')} | RMS of \\|e\\|, t >= {tss:g} s |")
    L.append(f"| max | {_v(r.get('max_error_m'), unit=' m')} | max of \\|e\\|, t >= {tss:g} s |")
    L.append(f"| CT | {_v(r.get('ct_s'), '{:.2f}', ' s')} | first time \\|e\\| < {st.get('ct_threshold_m'):g} m held "
             f"{st.get('ct_hold_s'):g} s |")
    L.append(f"| EC | {_v(r.get('ec_n'), '{:.3f}', ' N')} | mean total actual rotor thrust |")
    L.append(f"| MT position | {_v(r.get('mt_position_us'), '{:.1f}', ' us')} | mean compute time of a position step |")
    L += [f"| MT attitude | {_v(r.get('mt_attitude_us'), '{:.1f}', ' us')} | mean compute time of an attitude "
          "step |", ""]
    pa = r.get("per_axis") or {}
    if pa:
        L += ["| Axis | mean (m) | std (m) | max \\|.\\| (m) |", "|---|---|---|---|"]
        for ax in "xyz":
            a = pa.get(ax, {})
            L.append(f"| {ax} | {_v(a.get('mean_m'))} | {_v(a.get('std_m'))} | {_v(a.get('max_abs_m'))} |")
        L.append("")
    rz = r.get("realism") or {}
    if rz:
        L += ["## Measured state and controller model", ""]
        L.append(f"- Controllers' input: {rz.get('sensors')}; the metrics use the true state "
                 f"(`{rz.get('state_source')}`).")
        me = rz.get("measurement_error")
        if me:
            L.append(f"- Measurement error (measured - true, RMS over the run): position "
                     f"{_v(me.get('position_rms_m'), '{:.5f}', ' m')}, velocity {_v(me.get('velocity_rms_m_s'), '{:.4f}', ' m/s')}, "
                     f"attitude {_v(me.get('attitude_rms_deg'), '{:.3f}', ' deg')}, rate "
                     f"{_v(me.get('rate_rms_rad_s'), '{:.4f}', ' rad/s')} (includes the latency and the hold).")
            L.append(f"- RMSE of the measured position against p0 (what the controllers saw): "
                     f"{_v(rz.get('rmse_measured_m'), unit=' m')}; of the true position: {_v(r.get('rmse_m'), unit=' m')}.")
        L.append(f"- Controller model error (model = vehicle x factors): **{rz.get('model_error')}**"
                 + ("" if rz.get("model_error") in (None, "none") else
                    f"; vehicle (truth) mass {rz['vehicle_truth']['mass']:g} kg, inertia {_vec(rz['vehicle_truth']['inertia'])}; "
                    f"controllers' model mass {rz['vehicle_model']['mass']:g} kg, inertia "
                    f"{_vec(rz['vehicle_model']['inertia'])}" if rz.get("vehicle_truth") and rz.get("vehicle_model") else "") + ".")
        L += [f"- Gust: {g.get('type')} " + ", ".join(f"{k} {v}" for k, v in g.items() if k != "type")
              for g in rz.get("gusts") or []] + [""]
    L += ["## Fault phases", ""]
    phases = r.get("fault_phases") or []
    if not phases:
        L.append("No fault_active messages in the bag: phases unknown.")
    else:
        L += ["| # | onset (s) | fault v | pre-fault RMSE (m) | threshold (m) | peak \\|e\\| (m) | at (s) | "
              "recovery (s) | steady RMSE (m) | saturated rotor 1 / 2 / 3 / 4 |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for ph in phases:
            rec = ("not recovered" if ph.get("recovered") is False else _v(ph.get("recovery_time_s"), "{:.2f}"))
            sat = ph.get("saturation")
            sats = " / ".join(_pct(s["total"]) for s in sat) if sat else "n/a"
            L.append(f"| {ph['index']} | {ph['onset_s']:.3f} | {_vec(ph['fault'])}{' (none)' if ph['nominal'] else ''}"
                     f" | {_v(ph.get('pre_fault_rmse_m'))} | {_v(ph.get('recovery_threshold_m'))} | "
                     f"{_v(ph.get('peak_error_m'))} | {_v(ph.get('peak_time_s'), '{:.2f}')} | {rec} | "
                     f"{_v(ph.get('steady_rmse_m'))} | {sats} |")
    L.append("")
    sat = r.get("saturation") or {}
    L += ["## Rotor saturation (whole run)", ""]
    if sat.get("per_rotor"):
        L += [f"f_max = {sat['f_max_n']:g} N ({st.get('f_max_source')}).", "",
              "| Rotor | at 0 | at f_max | total |", "|---|---|---|---|"]
        L += [f"| {i + 1} | {_pct(s['low'])} | {_pct(s['high'])} | {_pct(s['total'])} |"
              for i, s in enumerate(sat["per_rotor"])]
    else:
        L.append("Unknown: the bag has no rotor_thrust_cmd.")
    L.append("")
    L += ["## Estimators", ""]
    rows = []
    for key, sec in (r.get("estimator") or {}).items():
        if "axes" not in sec:
            L.append(f"- {key} loop ({sec.get('estimate')} vs {sec.get('truth')}): {sec.get('note', 'not computed')}")
            continue
        if sec.get("note"):
            L.append(f"- {key} loop: {sec['note']}")
        for ax, a in sec["axes"].items():
            lag = "n/a" if a["lag_s"] is None else f"{1e3 * a['lag_s']:.1f}"
            rows.append(f"| {key} | {ax} | {a['rmse']:.4g} | {a['bias']:.3g} | {a['truth_rms']:.4g} | "
                        f"{a['truth_std']:.4g} | {lag} | {_v(a['corr'], '{:.3f}')} | {sec['unit']} |")
    if rows:
        if L[-1] != "":
            L.append("")
        L += ["| Loop | axis | RMSE | bias | truth RMS | truth std | lag (ms) | corr | unit |",
              "|---|---|---|---|---|---|---|---|---|", *rows]
    L.append("")
    if "diagnosis" in r:
        L += diag_md(r["diagnosis"])
    captions = {"diagnosis.png": "Fault diagnosis: estimated vs true loss of effectiveness per rotor",
                "trajectory.png": "3-D trajectory and reference (cf. paper Figs. 2, 8, 13)",
                "position.png": "Position vs reference per axis (cf. Figs. 9, 14, 17)",
                "error.png": "Tracking error per axis and |e| with CT and recovery thresholds (cf. Fig. 3)",
                "attitude.png": "Attitude quaternion q vs filtered command q_c (cf. Figs. 10, 15)",
                "estimates.png": "Dynamics estimates vs true lumped disturbances (cf. Figs. 4, 11)",
                "rotors.png": "Rotor commands and actual thrusts with the saturation limit (cf. Figs. 5, 12, 16)"}
    if figures:
        L += ["## Figures", ""]
        for f in figures:
            name = Path(f).name
            L += [f"### {captions.get(name, name)}", "", f"![{captions.get(name, name)}]({name})", ""]
    L += ["## Definitions", "", DEFINITIONS.format(
        tss=tss, ctt=st.get("ct_threshold_m"), cth=st.get("ct_hold_s"), rf=st.get("recovery_factor"),
        rfl=st.get("recovery_floor_m"), rcap=st.get("recovery_cap_m"), rh=st.get("recovery_hold_s"),
        tol=st.get("sat_tol_n"),
        fmax=st.get("f_max_n"), fsrc=st.get("f_max_source"), lag=st.get("max_lag_s"))]
    L += ["Settings: " + ", ".join(f"{k} = {v}" for k, v in st.items()), ""]
    return "\n".join(L)


def write_report(bag_path, out_dir=None, options=None, *, result=None, rundata=None, figures: bool = True) -> Path:
    """Analyse ``bag_path`` and write ``report.md``, the PNGs and ``analysis.json`` to ``out_dir``
    (default :func:`~vtolft_ros.analysis.analyze.default_report_dir`). Returns the report.md path.

    ``result``/``rundata`` (from :func:`analyze_bag`) skip the second analysis when already done.
    """
    from .figures import write_all
    if result is None or rundata is None:
        result, rundata = analyze_bag(bag_path, options)
    out = Path(out_dir) if out_dir is not None else default_report_dir(bag_path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        figs = write_all(rundata, result, out, result.setdefault("warnings", [])) if figures else []
        (out / "analysis.json").write_text(json.dumps(json_safe(result), indent=2) + "\n")
        md = out / "report.md"
        md.write_text(render_markdown(result, figs))
    except OSError as e:
        raise BagError(f"cannot write the report to {out}: {e.strerror or e}; give a writable --out DIR") from e
    return md
