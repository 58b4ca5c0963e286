# SPDX-License-Identifier: Apache-2.0
"""The report's figures (matplotlib object API, Agg canvas, PNG): the paper's Figs. 2-5, 10-12, 15-16.

Every time plot marks the fault onsets (vertical dashed red lines, the new fault vector written at
the top) and the steady-state start (grey dotted). Long runs are decimated to at most
``MAX_POINTS`` samples per line (plain striding) so a 10-minute bag plots quickly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..summary import vec

MAX_POINTS = 20000
DPI = 110
FIGURES = ("trajectory.png", "position.png", "error.png", "attitude.png", "estimates.png", "rotors.png")


def _figure(w, h):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), dpi=DPI, layout="constrained")


def _dec(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _title(result, what):
    sc = result.get("scenario") or "unknown scenario"
    ctl = result.get("controller") or "unknown controller"
    extra = "  [partial: truncated bag]" if result.get("data", {}).get("truncated") else ""
    return f"{sc} / {ctl}: {what}{extra}"


def _onsets(result):
    """(t, fault vector) of the fault changes worth a line (not the fault-free start)."""
    return [(ph["onset_s"], ph["fault"]) for ph in result.get("fault_phases", [])
            if not (ph["index"] == 0 and ph["nominal"] and ph["onset_s"] <= 1e-9)]


def _marks(ax, result, label_faults=False, legend_entries=True, text=None, steady=True):
    """The fault onsets (each written ``text(v)``, default the fault vector, if ``label_faults``) and, if ``steady``,
    the steady-state start; in the legend if ``legend_entries``."""
    for k, (t, v) in enumerate(_onsets(result)):
        ax.axvline(t, color="tab:red", ls="--", lw=1.0, alpha=0.8,
                   label="fault onset" if k == 0 and legend_entries else None)
        if label_faults:
            ax.annotate(text(v) if text else f"v={vec(v)}", xy=(t, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(2, -2), textcoords="offset points", ha="left", va="top", fontsize=7, color="tab:red")
    tss = result.get("settings", {}).get("steady_state_start_s")
    if steady and tss is not None:
        ax.axvline(tss, color="0.5", ls=":", lw=1.0, label="steady-state start" if legend_entries else None)


def _dress(ax, result, ylabel: str, first: bool, loc="best", fontsize=8, marks=True, **legend):
    """A time plot's axis: the fault and steady-state marks (labelled on the ``first`` axis), y label, grid, legend."""
    if marks:
        _marks(ax, result, label_faults=first, legend_entries=first)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc=loc, fontsize=fontsize, **legend)


def _save(fig, result, what: str, path: Path, *time_axes):
    for ax in time_axes:
        ax.set_xlabel("time (s)")
    fig.suptitle(_title(result, what))
    fig.savefig(path)


def trajectory(rd, result, path: Path):
    import mpl_toolkits.mplot3d  # noqa: F401  - registers the 3d projection
    fig = _figure(7.5, 6.5)
    ax = fig.add_subplot(projection="3d")
    p, p0, t = rd.pos["p"], rd.pos["p0"], rd.pos["t"]
    s = _dec(len(t))
    ax.plot(p0[s, 0], p0[s, 1], p0[s, 2], "k--", lw=1.0, label="reference $p_0$")
    ax.plot(p[s, 0], p[s, 1], p[s, 2], color="tab:blue", lw=1.2, label="vehicle $p$")
    ax.scatter(*p[0], color="tab:green", marker="o", s=30, label="start")
    ax.scatter(*p[-1], color="tab:purple", marker="*", s=60, label="end")
    for to, v in _onsets(result):
        i = min(int(np.searchsorted(t, to)), len(t) - 1)
        ax.scatter(*p[i], color="tab:red", marker="x", s=50,
                   label=f"fault onset {to:g} s v={vec(v)}")
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(_title(result, "3-D trajectory"))
    fig.savefig(path)


def position(rd, result, path: Path):
    fig = _figure(9, 7)
    axs = fig.subplots(3, 1, sharex=True)
    t, p, p0 = rd.pos["t"], rd.pos["p"], rd.pos["p0"]
    s = _dec(len(t))
    for i, ax in enumerate(axs):
        ax.plot(t[s], p0[s, i], "k--", lw=1.0, label=f"reference ${'xyz'[i]}_0$")
        ax.plot(t[s], p[s, i], color="tab:blue", lw=1.0, label=f"${'xyz'[i]}$")
        _dress(ax, result, f"{'xyz'[i]} (m)", i == 0)
    _save(fig, result, "position vs reference", path, axs[-1])


def error(rd, result, path: Path):
    fig = _figure(9, 8.5)
    axs = fig.subplots(4, 1, sharex=True)
    t = rd.pos["t"]
    e = rd.pos["p"] - rd.pos["p0"]
    en = np.linalg.norm(e, axis=1)
    s = _dec(len(t))
    for i, ax in enumerate(axs[:3]):
        ax.plot(t[s], e[s, i], color=("tab:blue", "tab:orange", "tab:green")[i], lw=1.0,
                label=f"$e_{'xyz'[i]} = {'xyz'[i]} - {'xyz'[i]}_0$")
        ax.axhline(0.0, color="0.7", lw=0.8)
        _dress(ax, result, f"$e_{'xyz'[i]}$ (m)", i == 0)
    ax = axs[3]
    ax.plot(t[s], en[s], color="k", lw=1.0, label="$|e|$")
    st = result.get("settings", {})
    if st.get("ct_threshold_m") is not None:
        ax.axhline(st["ct_threshold_m"], color="tab:green", ls="-.", lw=1.0,
                   label=f"CT threshold {st['ct_threshold_m']:g} m")
    if result.get("ct_s") is not None:
        ax.axvline(result["ct_s"], color="tab:green", lw=1.2, label=f"CT = {result['ct_s']:.2f} s")
    first = True
    for ph in result.get("fault_phases", []):
        if ph["index"] == 0 and ph["nominal"]:
            continue
        ax.hlines(ph["recovery_threshold_m"], ph["onset_s"], ph["end_s"], color="tab:red", lw=1.0, ls=(0, (1, 1)),
                  label="recovery threshold" if first else None)
        if ph.get("peak_time_s") is not None:
            ax.plot(ph["peak_time_s"], ph["peak_error_m"], "v", color="tab:red", ms=6,
                    label="peak after onset" if first else None)
        if ph.get("recovered_at_s") is not None and ph.get("exceeded"):
            ax.plot(ph["recovered_at_s"], ph["recovery_threshold_m"], "o", mfc="none", color="tab:red", ms=7,
                    label="recovered" if first else None)
        first = False
    _dress(ax, result, "$|e|$ (m)", False, "upper right", 7, ncol=2)
    _save(fig, result, "tracking error", path, ax)


def attitude(rd, result, path: Path):
    fig = _figure(9, 8)
    axs = fig.subplots(4, 1, sharex=True)
    t, q, qc = rd.att["t"], rd.att["q"], rd.att["q_c"]
    s = _dec(len(t))
    have_qc = not np.isnan(qc).all()
    for i, ax in enumerate(axs):
        c = "wxyz"[i]
        if have_qc:
            ax.plot(t[s], qc[s, i], "k--", lw=1.0, label=f"command $q_{{c,{c}}}$")
        ax.plot(t[s], q[s, i], color="tab:blue", lw=1.0, label=f"$q_{c}$")
        _dress(ax, result, f"$q_{c}$ (-)", i == 0)
    if not have_qc:
        axs[0].text(0.5, 0.5, "q_c_filtered not recorded", transform=axs[0].transAxes, ha="center", color="tab:red")
    _save(fig, result, "attitude q vs filtered command q_c", path, axs[-1])


def estimates(rd, result, path: Path):
    fig = _figure(11, 8)
    axs = fig.subplots(3, 2, sharex=True)
    cols = (("position", rd.pos["t"], rd.pos["u_hat"], rd.att["t"], rd.att["dist_force"], r"$\hat u_{u}$",
             "disturbance/force", "m/s$^2$"),
            ("attitude", rd.att["t"], rd.att["tau_hat"], rd.att["t"], rd.att["dist_torque"], r"$\hat\tau_{u}$",
             "disturbance/torque", "N m"))
    for j, (key, te, ev, tt, tv, sym, truth, unit) in enumerate(cols):
        sec = result.get("estimator", {}).get(key, {})
        se, sv = _dec(len(te)), _dec(len(tt))
        for i in range(3):
            ax = axs[i, j]
            c = "xyz"[i]
            if not np.isnan(tv).all():
                ax.plot(tt[sv], tv[sv, i], "k-", lw=1.0, alpha=0.7, label=f"truth ({truth})")
            if not np.isnan(ev).all():
                ax.plot(te[se], ev[se, i], color="tab:blue", lw=1.0, label=f"estimate {sym}")
            ax_q = sec.get("axes", {}).get(c)
            if ax_q:
                lag = "n/a" if ax_q["lag_s"] is None else f"{ax_q['lag_s'] * 1e3:.0f} ms"
                ax.text(0.01, 0.03, f"RMSE {ax_q['rmse']:.3g} {unit.replace('$', '')}, lag {lag}",
                        transform=ax.transAxes, fontsize=7, va="bottom",
                        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5})
            if sec.get("missing"):
                ax.text(0.5, 0.5, "not recorded: " + ", ".join(sec["missing"]), transform=ax.transAxes,
                        ha="center", fontsize=7, color="tab:red",
                        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "tab:red", "pad": 2})
            _dress(ax, result, f"{c} ({unit})", i == 0, fontsize=7)
        axs[0, j].set_title(f"{key} loop ({'world' if j == 0 else 'body'} frame)", fontsize=10)
    _save(fig, result, "dynamics estimates vs true lumped disturbance (cf. paper Fig. 4)", path, *axs[-1])


def rotors(rd, result, path: Path):
    fig = _figure(9, 8.5)
    axs = fig.subplots(4, 1, sharex=True)
    t, cmd, act = rd.att["t"], rd.att["rotor_cmd"], rd.att["rotor_thrust"]
    s = _dec(len(t))
    fmax = result.get("saturation", {}).get("f_max_n")
    have_cmd = not np.isnan(cmd).all()
    sat = result.get("saturation", {}).get("per_rotor")
    for i, ax in enumerate(axs):
        if have_cmd:
            ax.plot(t[s], cmd[s, i], color="tab:blue", lw=1.0, label=f"command $f_{{c,{i + 1}}}$")
        ax.plot(t[s], act[s, i], color="tab:orange", lw=1.0, alpha=0.85, label=f"actual $f_{i + 1}$ (after fault)")
        if fmax is not None:
            ax.axhline(fmax, color="k", ls="--", lw=1.0, label=f"limit f_max = {fmax:g} N")
        ax.axhline(0.0, color="0.6", lw=0.8)
        _marks(ax, result, True, i == 0, text=lambda v, i=i: f"$v_{i + 1}$={v[i]:g}", steady=False)
        if sat:
            ax.text(0.01, 0.03, f"command at 0 or f_max: {100 * sat[i]['total']:.1f} % of ticks",
                    transform=ax.transAxes, fontsize=7, va="bottom",
                    bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5})
        if fmax is not None:
            ax.set_ylim(top=1.15 * fmax)
        _dress(ax, result, f"rotor {i + 1} (N)", False, "lower right", 7, marks=False, ncol=2)
    if not have_cmd:
        axs[0].text(0.5, 0.5, "rotor_thrust_cmd not recorded", transform=axs[0].transAxes, ha="center",
                    color="tab:red")
    _save(fig, result, "rotor thrust commands and actual thrusts (cf. paper Figs. 5, 12, 16)", path, axs[-1])


def error_overlay(runs, path: Path, title: str):
    """|e| vs time of several runs (``runs``: (label, RunData, result)) on one axis."""
    fig = _figure(9, 4.5)
    ax = fig.add_subplot()
    for label, rd, res in runs:
        t = rd.pos["t"]
        en = np.linalg.norm(rd.pos["p"] - rd.pos["p0"], axis=1)
        s = _dec(len(t))
        line, = ax.plot(t[s], en[s], lw=1.0, label=label + (" (crashed)" if res.get("crashed") else ""))
        for to, _v in _onsets(res):
            ax.axvline(to, color=line.get_color(), ls="--", lw=0.8, alpha=0.6)
    tss = {r.get("settings", {}).get("steady_state_start_s") for _l, _r, r in runs}
    for v in tss:
        if v is not None:
            ax.axvline(v, color="0.5", ls=":", lw=1.0, label="steady-state start")
    ax.plot([], [], color="0.3", ls="--", lw=0.8, label="fault onsets (run colour)")
    ax.set(xlabel="time (s)", ylabel="$|e| = |p - p_0|$ (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    fig.savefig(path)


def write_all(rd, result, out_dir: Path, warnings: list) -> list[Path]:
    """Write the figures; one that fails (odd data) is reported in ``warnings`` and left out."""
    out_dir = Path(out_dir)
    draw = {name: (lambda p, fn=fn: fn(rd, result, p))
            for name, fn in zip(FIGURES, (trajectory, position, error, attitude, estimates, rotors))}
    if getattr(rd, "diag", None):
        from .diagnosis import figure as diag_figure
        draw["diagnosis.png"] = lambda p: diag_figure(rd.diag["t"], rd.diag["v"], rd.faults, rd.diag_events,
                                                      float(rd.diag["t"][-1]), p,
                                                      _title(result, "fault diagnosis: estimated vs true v_i"))
    paths = []
    for name, fn in draw.items():
        p = out_dir / name
        try:
            fn(p)
        except OSError:
            raise
        except Exception as e:  # noqa: BLE001 - a plotting problem must not lose the report
            warnings.append(f"figure {name} could not be drawn ({type(e).__name__}: {e})")
            continue
        paths.append(p)
    return paths
