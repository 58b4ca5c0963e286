# SPDX-License-Identifier: Apache-2.0
"""Score the fault diagnosis (``fault_estimate`` and its /diagnostics events) against the plant's truth.

The truth is the fault vector in force (``fault_active``), which only the plant, the recorder and
this analysis see. Definitions (also in the report):

- **onset**: a change of the fault vector at which rotor i goes from v_i < threshold to
  v_i >= threshold (the detector's own threshold; smaller faults are reported as "below threshold").
  **Detected** if the detector confirms an onset of that rotor at or after the change and before
  that rotor's next change; **delay** = confirmation time - change time (it includes the hold).
- **clearance**: rotor i goes from >= threshold to < threshold x clear_ratio; cleared and its delay
  likewise from the "cleared" events.
- **false alarm**: a confirmed onset of a rotor whose true v_i is below threshold x clear_ratio
  at the confirmation time and was so since the start of the run or its last clearance more than
  ``settle_s`` before (so a late confirmation of a fault that just ended is not counted);
  ``false_alarms_before_first_fault`` counts those confirmed before the first change to a
  non-zero fault vector.
- **settled window** of a fault phase: from the phase's onset + ``settle_s`` to its end, with
  ``settle_s`` = the detector's arming time arm_factor x (alpha_a + alpha_p) of the run's
  estimators (the fault_estimator reports it; 3 s if unknown).
  **Isolation**: over the settled window, the rotor with the largest mean estimate is a rotor with
  the largest true v (``largest_ok``), and the rotors whose mean estimate is >= threshold are
  exactly those with true v >= threshold (``set_ok``). **Settled error**: max over rotors and
  window samples of |v^_i - v_i| (``max_abs_error``) and of the window means (``mean_abs_error``).
"""

from __future__ import annotations

import math
from contextlib import suppress
from pathlib import Path

import numpy as np

from ..core.fault_estimator import estimator_time_constants
from ..core.params import DiagnosisParams
from ..summary import na, vec

DEFAULT_SETTLE_S = 3.0   #: without the run's own figure: >= 5 (alpha_a + alpha_p) of the shipped presets (2.25 s / 2.5 s)
TARGET_ERROR = 0.05      #: the issue's target for the settled estimate
TARGET_DELAY_S = 1.0     #: the issue's aim for the detection delay


def score(faults, t, v, conf, events, threshold: float, clear_ratio: float, t_end: float,
          settle_s: float = DEFAULT_SETTLE_S) -> dict:
    """Scores from plain data: ``faults`` [(t, v4)] changes (first at t = 0), ``t``/``v``/``conf`` the
    estimate series (s, n x 4), ``events`` [(kind, rotor 0..3, t_confirmed, t_start, v)]."""
    t = np.asarray(t, float)
    v = np.asarray(v, float).reshape(-1, 4)
    changes = [(float(tc), tuple(float(x) for x in fv)) for tc, fv in faults]
    if not changes or changes[0][0] > 1e-9:
        changes.insert(0, (0.0, (0.0, 0.0, 0.0, 0.0)))
    clear = threshold * clear_ratio
    onsets_ev = [e for e in events if e[0] == "onset"]
    cleared_ev = [e for e in events if e[0] == "cleared"]

    def next_change(i, k):   # time of rotor i's next change after change k
        return next((tc for tc, fv in changes[k + 1:] if fv[i] != changes[k][1][i]), math.inf)

    onsets, clearances, below = [], [], []
    for k in range(1, len(changes)):
        tc, fv = changes[k]
        prev = changes[k - 1][1]
        for i in range(4):
            if prev[i] < threshold <= fv[i]:
                end = next_change(i, k)
                hit = next((e for e in onsets_ev if e[1] == i and tc - 1e-9 <= e[2] < end), None)
                onsets.append({"t_s": tc, "rotor": i + 1, "v": fv[i], "detected": hit is not None,
                               "delay_s": None if hit is None else hit[2] - tc,
                               "estimated_onset_s": None if hit is None else hit[3]})
            elif 0.0 < fv[i] < threshold and prev[i] < fv[i]:
                below.append({"t_s": tc, "rotor": i + 1, "v": fv[i]})
            if prev[i] >= threshold and fv[i] < clear:
                end = next_change(i, k)
                hit = next((e for e in cleared_ev if e[1] == i and tc - 1e-9 <= e[2] < end), None)
                clearances.append({"t_s": tc, "rotor": i + 1, "cleared": hit is not None,
                                   "delay_s": None if hit is None else hit[2] - tc})

    def true_at(tt):         # the last change at or before tt
        return next((fv for tc, fv in reversed(changes) if tc <= tt + 1e-9), changes[0][1])

    def last_above(i, tt):   # last time before tt that rotor i's true fault was >= clear
        last = -math.inf
        for k, (tc, fv) in enumerate(changes):
            if tc > tt:
                break
            if fv[i] >= clear:
                nxt = changes[k + 1][0] if k + 1 < len(changes) else math.inf
                last = max(last, min(nxt, tt))
        return last

    first_fault = next((tc for tc, fv in changes if any(x > 0 for x in fv)), math.inf)
    false_alarms = []
    for e in onsets_ev:
        i, tconf = e[1], e[2]
        if true_at(tconf)[i] < clear and tconf - last_above(i, tconf) > settle_s:
            false_alarms.append({"t_s": tconf, "rotor": i + 1, "v_est": e[4]})
    phases = []
    for k, (tc, fv) in enumerate(changes):
        end = changes[k + 1][0] if k + 1 < len(changes) else t_end
        m = (t >= tc + settle_s) & (t < end)
        ph = {"onset_s": tc, "end_s": end, "fault": list(fv), "samples": int(m.sum())}
        if m.any() and not np.isnan(v[m]).any():
            est = v[m].mean(axis=0)
            err = np.abs(v[m] - np.asarray(fv))
            ph["estimate_mean"] = [float(x) for x in est]
            ph["max_abs_error"] = float(err.max())
            ph["mean_abs_error"] = float(np.abs(est - np.asarray(fv)).max())
            if any(x >= threshold for x in fv):
                top = max(fv)
                ph["largest_ok"] = bool(fv[int(np.argmax(est))] == top)
                ph["set_ok"] = ({i for i in range(4) if est[i] >= threshold}
                                == {i for i in range(4) if fv[i] >= threshold})
        phases.append(ph)
    delays = [o["delay_s"] for o in onsets if o["detected"]]
    faulty = [p for p in phases if "largest_ok" in p]
    settled = [p for p in phases if "max_abs_error" in p]
    out = {"threshold": threshold, "clear_ratio": clear_ratio, "settle_s": settle_s,
           "onsets": onsets, "below_threshold": below, "clearances": clearances, "false_alarms": false_alarms,
           "false_alarms_before_first_fault": sum(1 for f in false_alarms if f["t_s"] < first_fault),
           "phases": phases, "events": [list(e) for e in events],
           "all_detected": all(o["detected"] for o in onsets),
           "max_delay_s": max(delays) if delays else None,
           "isolated": all(p["largest_ok"] and p["set_ok"] for p in faulty) if faulty else None,
           "max_settled_error": max(p["max_abs_error"] for p in settled) if settled else None}
    out["met"] = bool(out["all_detected"] and (out["max_delay_s"] or 0.0) < TARGET_DELAY_S
                      and out["isolated"] is not False and out["false_alarms_before_first_fault"] == 0
                      and (out["max_settled_error"] is None or out["max_settled_error"] <= TARGET_ERROR))
    return out


def score_run(rd, t_end: float) -> dict | None:
    """Scores of a bag's RunData (None if it has no fault_estimate)."""
    if not rd.diag:
        return None
    st = rd.diagnostics.get("vtolft/fault_estimator", {}) if rd.diagnostics else {}
    d = DiagnosisParams()        # the settings the run's fault_estimator reported, else the defaults
    th, cr, settle = d.threshold, d.clear_ratio, DEFAULT_SETTLE_S
    with suppress(ValueError):
        th, cr, settle = (float(st.get("threshold", d.threshold)), float(st.get("clear_ratio", d.clear_ratio)),
                          float(st.get("settle_s", DEFAULT_SETTLE_S)))
    return score(rd.faults, rd.diag["t"], rd.diag["v"], rd.diag["conf"], rd.diag_events, th, cr, t_end, settle)


def score_sim(res, params) -> dict | None:
    """Scores of an in-process SimResult (None if the run had no fault estimate); the settled window from
    onset + arm_factor x (alpha_a + alpha_p) of its estimators."""
    est = res.att.get("fault_est")
    if est is None or not len(est) or np.isnan(est[0][0]):
        return None
    d = params.diagnosis
    tc = estimator_time_constants(res.controller, params)
    return score(res.faults, res.att["t"], est, res.att["fault_conf"], res.diagnosis_events, d.threshold,
                 d.clear_ratio, res.duration_s, DEFAULT_SETTLE_S if tc is None else d.arm_factor * (tc[0] + tc[1]))


def markdown(sc: dict | None, heading: str = "## Fault diagnosis") -> list[str]:
    """Report lines for the scores ``sc`` (from :func:`score`)."""
    L = [heading, ""]
    if sc is None:
        return L + ["No `fault_estimate` in the bag (the controller has no estimator, or the fault_estimator did "
                    "not run).", ""]
    L += [f"Threshold {sc['threshold']:g}, clearing below {sc['threshold'] * sc['clear_ratio']:g}, settled "
          f"window from onset + {sc['settle_s']:g} s. Verdict against the targets (every onset detected within "
          f"{TARGET_DELAY_S:g} s, isolated, settled error <= {TARGET_ERROR:g}, no false alarm before the first "
          f"fault): **{'met' if sc['met'] else 'NOT met'}**.", ""]
    if sc["onsets"]:
        L += ["| onset (s) | rotor | true v | detected | delay (s) | estimated onset (s) |", "|---|---|---|---|---|---|"]
        L += [f"| {o['t_s']:.3f} | {o['rotor']} | {o['v']:g} | {'yes' if o['detected'] else '**no**'} | "
              f"{na(o['delay_s'], '{:.3f}')} | {na(o['estimated_onset_s'], '{:.3f}')} |" for o in sc["onsets"]]
        L.append("")
    L += [f"- rotor {c['rotor']} fault ended at {c['t_s']:.3f} s: "
          + (f"cleared after {c['delay_s']:.3f} s" if c["cleared"] else "**not cleared**") for c in sc["clearances"]]
    L += [f"- rotor {b['rotor']}: v = {b['v']:g} from {b['t_s']:.3f} s is below the threshold (not scored)"
          for b in sc["below_threshold"]]
    L += [f"- false alarms: {len(sc['false_alarms'])} ({sc['false_alarms_before_first_fault']} before the first "
          "fault)" + "".join(f"; rotor {f['rotor']} at {f['t_s']:.3f} s" for f in sc["false_alarms"]), "",
          "| phase onset (s) | true v | settled mean v^ | max \\|v^ - v\\| | largest = faulty | detected set |",
          "|---|---|---|---|---|---|"]
    for p in sc["phases"]:
        if "estimate_mean" not in p:
            continue
        L.append(f"| {p['onset_s']:.3f} | {vec(p['fault'])} | "
                 f"[{', '.join(f'{x:.3f}' for x in p['estimate_mean'])}] | {p['max_abs_error']:.3f} | "
                 f"{_yn(p.get('largest_ok'))} | {_yn(p.get('set_ok'))} |")
    L.append("")
    return L


def _yn(x):
    return "-" if x is None else ("yes" if x else "**no**")


def figure(t, v, faults, events, t_end, path, title: str = "") -> None:
    """Estimated vs true v_i per rotor, with the detector's onsets and clearances."""
    from matplotlib.figure import Figure
    t = np.asarray(t, float)
    v = np.asarray(v, float).reshape(-1, 4)
    changes = sorted((float(a), tuple(b)) for a, b in faults) or [(0.0, (0.0,) * 4)]
    if changes[0][0] > 0:
        changes.insert(0, (0.0, (0.0,) * 4))
    fig = Figure(figsize=(9, 8))
    axes = fig.subplots(4, 1, sharex=True)
    for i, ax in enumerate(axes):
        ts = [c[0] for c in changes] + [t_end]
        vs = [c[1][i] for c in changes] + [changes[-1][1][i]]
        ax.step(ts, vs, where="post", color="k", lw=1.5, label="true v (plant)")
        ax.plot(t, v[:, i], color="C0", lw=1.0, label="estimate v^")
        for e in events:
            if e[1] == i:
                ax.axvline(e[2], color="C3" if e[0] == "onset" else "C2", ls="--", lw=0.8)
        ax.set_ylabel(f"rotor {i + 1}")
        ax.set_ylim(-0.02, max(0.2, float(np.nanmax(v)) + 0.05 if len(v) else 0.2, max(vs) + 0.05))
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t (s)   (dashed: detected onset red, cleared green)")
    fig.suptitle(title or "Fault diagnosis: estimated vs true loss of effectiveness")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


# ------------------------------------------------------------------------------------------------
# vtolft reproduce: a self-contained section (studies/reproduce.py calls these two functions)

def reproduction_entry(res, scenario, out_dir, key: str, controller: str) -> dict | None:
    """Score one reproduce run's fault estimate and draw its figure into OUT (None without estimates)."""
    sc = score_sim(res, scenario.params)
    if sc is None:
        return None
    name = f"fig_diagnosis_{key}__{controller}.png"
    with suppress(Exception):  # noqa: BLE001 - a figure must not lose the report
        figure(res.att["t"], res.att["fault_est"], res.faults, res.diagnosis_events, res.duration_s,
               Path(out_dir) / name, f"{key} / {controller}: estimated vs true v_i")
        sc["figure"] = name
    return sc


def reproduction_section(R: dict) -> list[str]:
    """REPRODUCTION.md lines: the diagnosis scores of every run that has them (R: (key, controller) -> run)."""
    L = ["## Fault diagnosis from the estimators (not in the paper)", "",
         "The `fault_estimator` (vtolft_ros/core/fault_estimator.py) reads which rotor lost how much out of the "
         "controllers' dynamics estimates; it never feeds back. Scored against the plant's true fault vector "
         "(definitions: vtolft_ros/analysis/diagnosis.py). Targets: every onset detected within "
         f"{TARGET_DELAY_S:g} s, the faulty rotor(s) isolated, settled estimate within {TARGET_ERROR:g} of the "
         "true v_i, no false alarm before the first fault.", "",
         "| run | controller | onsets detected | delays (s) | isolated | max settled error | false alarms (before "
         "1st fault) | targets |", "|---|---|---|---|---|---|---|---|"]
    figs = []
    for (k, c), r in R.items():
        d = (r or {}).get("diagnosis")
        if not d:
            continue
        det = sum(o["detected"] for o in d["onsets"])
        delays = ", ".join(f"r{o['rotor']} {o['delay_s']:.2f}" if o["detected"] else f"r{o['rotor']} **missed**"
                           for o in d["onsets"]) or "-"
        L.append(f"| {k} | {c} | {det}/{len(d['onsets'])} | {delays} | {_yn(d['isolated'])} | "
                 f"{na(d['max_settled_error'], '{:.3f}')} | "
                 f"{len(d['false_alarms'])} ({d['false_alarms_before_first_fault']}) "
                 f"| {'met' if d['met'] else '**not met**'} |")
        if d.get("figure"):
            figs.append(f"![diagnosis {k} {c}]({d['figure']})")
    return L + [""] + figs + [""]
