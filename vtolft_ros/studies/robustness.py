# SPDX-License-Identifier: Apache-2.0
"""Robustness study: tracking error vs measurement noise, latency and model error on Case II.

For the proposed controller and the three baselines, in-process runs of ``case2`` (Section 6.2.2) with one
thing made worse at a time (:data:`GRID`, built by :func:`scenario_for`; the table of axes: docs/robustness.md):
the ``mocap`` profile's noise times a factor; latency of D plant steps (1/600 s each); the controllers' model
mass or inertia times a factor; and (proposed only) the estimators' alpha_p = alpha_a (s) against noise or latency.

Every point is run for ``seeds`` seeds (the turbulence seed and the sensor-noise seed move together); a cell is
the mean steady-state RMSE of the true tracking error (t >= 10 s, m) over the seeds that did not crash, its
spread (max - min) and the number of crashed runs.

``vtolft robustness --out DIR`` writes DIR/ROBUSTNESS.md, robustness.csv/.json and the figures.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from pathlib import Path

from ..errors import ConfigError
from . import run_all

# The core (and with it numpy) is imported inside the functions: `vtolft` imports this module at start-up
# for GRID (studies/cli.py), and `vtolft --help` should not pay for it.

CONTROLLERS = ("proposed", "nonsingular", "observer", "pid")

#: the study's grid: axis -> levels (the bandwidth axis: (noise factor, alpha) pairs)
GRID = {
    "noise": (0.0, 1.0, 3.0, 10.0, 30.0),
    "latency": (0, 3, 6, 9, 12),
    "mass": (0.7, 0.85, 1.0, 1.15, 1.3),
    "inertia": (0.5, 0.75, 1.0, 1.5, 2.0),
    "bandwidth": tuple((n, a) for n in (0.0, 3.0, 10.0) for a in (0.05, 0.1, 0.25, 0.5, 1.0)),
    "bandwidth_latency": tuple((d, a) for d in (3, 6, 9) for a in (0.05, 0.1, 0.25, 0.5)),
}
QUICK_GRID = {"noise": (0.0, 10.0), "latency": (0, 6), "mass": (1.0, 1.2), "inertia": (1.0, 1.5),
              "bandwidth": ((3.0, 0.1), (3.0, 0.25)), "bandwidth_latency": ((6, 0.1),)}
AXIS_LABEL = {"noise": "noise factor on the mocap profile", "latency": "latency D (plant steps of 1/600 s)",
              "mass": "model mass / true mass", "inertia": "model inertia / true inertia",
              "bandwidth": "alpha_p = alpha_a (s)", "bandwidth_latency": "alpha_p = alpha_a (s)"}


def scenario_for(axis: str, level, seed: int, base="case2"):
    """The Case II variant of one study point (seed 0 = the scenario's own turbulence seed)."""
    from ..core import params as P
    from ..core.scenario import load_scenario
    from ..core.sensors import PROFILES, SensorParams
    sc = load_scenario(base)
    sc = dataclasses.replace(sc, turbulence=dataclasses.replace(sc.turbulence, seed=sc.turbulence.seed + seed))
    mocap = PROFILES["mocap"]
    if axis in ("bandwidth", "bandwidth_latency"):     # the estimators' alpha, then noise or latency as below
        x, alpha = level
        sc = sc.with_params(P.replace(sc.params, position={"alpha_p": float(alpha)},
                                      attitude={"alpha_a": float(alpha)}))
        axis, level = ("noise" if axis == "bandwidth" else "latency"), x
    if axis == "noise":
        return sc.with_sensors(mocap.scaled(float(level), latency_steps=0, seed=seed, profile=f"mocap noise x{level:g}"))
    if axis == "latency":
        return sc.with_sensors(SensorParams(rate_hz=sc.params.plant.rate_hz, latency_steps=int(level), seed=seed,
                                            profile=f"delay {int(level)} steps"))
    if axis == "mass":
        return sc.with_model_error({"mass": float(level)})
    if axis == "inertia":
        return sc.with_model_error({"inertia": [float(level)] * 3})
    raise ValueError(axis)


def run_point(job) -> dict:
    """One run (a worker's unit): job = (controller, axis, level, seed, duration)."""
    from ..core.params import check_conditions
    from ..core.simulation import simulate
    controller, axis, level, seed, duration = job
    sc = scenario_for(axis, level, seed)
    t0 = time.perf_counter()
    res = simulate(sc, controller=controller, duration=duration)
    s = res.summary()
    cond = check_conditions(sc.model_params(), sc.a0_bar(), controller)
    return {"controller": controller, "axis": axis, "level": list(level) if isinstance(level, tuple) else level,
            "seed": seed, "rmse_m": s["rmse_m"], "max_error_m": s["max_error_m"], "crashed": res.crashed,
            "end_reason": res.end_reason, "conditions_ok": cond.ok, "wall_s": time.perf_counter() - t0,
            "sim_s": res.duration_s}


def jobs_for(grid, seeds: int, duration: float):
    """The runs of the study: (controller, axis, level, seed, duration); the bandwidth axes for proposed only."""
    return [(c, axis, lv, s, duration) for axis, levels in grid.items()
            for c in (("proposed",) if axis.startswith("bandwidth") else CONTROLLERS) for lv in levels for s in range(seeds)]


def aggregate(rows):
    """(axis, level key, controller) -> {mean, spread, n, crashed, conditions_ok}."""
    groups: dict = {}
    for r in rows:
        key = (r["axis"], json.dumps(r["level"]), r["controller"])
        groups.setdefault(key, []).append(r)
    out = {}
    for key, rs in groups.items():
        ok = [r["rmse_m"] for r in rs if not r["crashed"] and r["rmse_m"] is not None]
        out[key] = {"mean": sum(ok) / len(ok) if ok else None, "spread": (max(ok) - min(ok)) if len(ok) > 1 else 0.0,
                    "n": len(rs), "crashed": sum(1 for r in rs if r["crashed"]),
                    "conditions_ok": all(r["conditions_ok"] for r in rs)}
    return out


#: mean steady-state RMSE above which a point counts as lost (tracking is gone even without a crash), m
LOST_RMSE_M = 1.0


def _cell(a) -> str:
    if a is None:
        return "-"
    if a["mean"] is None:
        return f"crashed ({a['crashed']}/{a['n']})"
    txt = f"{a['mean']:.3f}"
    if a["n"] > 1:
        txt += f" ± {a['spread'] / 2:.3f}"
    if a["crashed"]:
        txt += f" ({a['crashed']}/{a['n']} crashed)"
    if a["mean"] > LOST_RMSE_M:
        txt += " lost"
    return txt


def measure_rtf_ratio(duration: float = 10.0, repeats: int = 5) -> dict:
    """In-process real-time factor of case2 (series recorded, as ``vtolft sim``) with the mocap sensors on vs
    off: best of ``repeats`` alternating runs in this process, on the process's CPU time (on a shared machine
    the wall time mostly measures the other processes) and on wall time; plus the sensor model's own CPU cost
    per simulated second (record + measured at the loop's call pattern). The ratios are the figures to read."""
    from ..core.scenario import load_scenario
    from ..core.sensors import PROFILES, SensorModel
    from ..core.simulation import simulate
    sc = load_scenario("case2")
    simulate(sc, duration=1.0)      # warm up (imports, caches)
    cpu = {"off": math.inf, "mocap": math.inf}
    wall = {"off": math.inf, "mocap": math.inf}
    for _ in range(repeats):
        for name, s in (("off", None), ("mocap", PROFILES["mocap"])):
            c0, w0 = time.process_time(), time.perf_counter()
            simulate(sc.with_sensors(s), duration=duration)
            cpu[name] = min(cpu[name], time.process_time() - c0)
            wall[name] = min(wall[name], time.perf_counter() - w0)
    x = tuple(float(i) for i in range(13))
    own = math.inf
    for _ in range(repeats):
        m = SensorModel(PROFILES["mocap"], 600.0)
        c0 = time.process_time()
        for k in range(int(600 * duration)):
            if k % m.div == 0:
                m.record(k, x)
            if k % 5 == 0 or k % 3 == 0:
                m.measured(k)
        own = min(own, time.process_time() - c0)
    return {"rtf_off": duration / cpu["off"], "rtf_mocap": duration / cpu["mocap"], "ratio": cpu["off"] / cpu["mocap"],
            "wall_ratio": wall["off"] / wall["mocap"], "sensor_ms_per_sim_s": 1e3 * own / duration,
            "loop_ms_per_sim_s": 1e3 * cpu["off"] / duration, "duration_s": duration, "repeats": repeats,
            "load_average": os.getloadavg()[0], "cpus": os.cpu_count()}


def figures(agg, grid, out: Path) -> list:
    """robustness.png (a panel per axis: RMSE vs level, every controller) and bandwidth.png (proposed: RMSE vs
    alpha), each if the grid has its axes."""
    from matplotlib.figure import Figure
    paths = []
    kinds = (("robustness.png", ("noise", "latency", "mass", "inertia"), (4.2, 3.6), _main_panel),
             ("bandwidth.png", ("bandwidth", "bandwidth_latency"), (5.5, 3.8), _alpha_panel))
    for name, names, (w, h), panel in kinds:
        axes = [a for a in names if a in grid]
        if not axes:
            continue
        fig = Figure(figsize=(w * len(axes), h))
        axs = fig.subplots(1, len(axes), squeeze=False)[0]
        for ax, axis in zip(axs, axes):
            panel(ax, axis, grid[axis], agg)
        if panel is _main_panel:      # one y label, one legend and a title for the row of panels
            axs[0].set_ylabel("steady-state RMSE of |p - p0| (m)")
            axs[-1].legend(fontsize=8)
            fig.suptitle("Case II: tracking error vs measurement noise, latency and model error (x = a crashed seed)")
        fig.tight_layout()
        paths.append(out / name)
        fig.savefig(paths[-1], dpi=110)
    return paths


def _main_panel(ax, axis, levels, agg):
    xs = list(range(len(levels)))
    for c in CONTROLLERS:
        ys, crash_x = [], []
        for i, lv in enumerate(levels):
            a = agg.get((axis, json.dumps(lv), c))
            ys.append(a["mean"] if a and a["mean"] is not None else float("nan"))
            if a and a["crashed"]:
                crash_x.append(i)
        line, = ax.plot(xs, ys, "o-", label=c)
        if crash_x:
            top = max([y for y in ys if y == y] or [1.0])
            ax.plot(crash_x, [top * 1.15] * len(crash_x), "x", color=line.get_color(), ms=9)
    ax.set_xticks(xs, [f"{lv:g}" for lv in levels])
    ax.set(xlabel=AXIS_LABEL[axis], yscale="log")
    ax.grid(True, alpha=0.3)


def _alpha_panel(ax, axis, levels, agg):
    xs_ = sorted({lv[0] for lv in levels})
    alphas = sorted({lv[1] for lv in levels})
    for n in xs_:
        ys = []
        for a in alphas:
            g = agg.get((axis, json.dumps([n, a]), "proposed"))
            ys.append(g["mean"] if g and g["mean"] is not None else float("nan"))
        ax.plot(alphas, ys, "o-", label=f"noise x{n:g}" if axis == "bandwidth" else f"latency {n} steps")
    ax.set(xscale="log", yscale="log", xlabel="estimator time constant alpha_p = alpha_a (s)",
           ylabel="steady-state RMSE (m)")
    ax.axvline(0.25, color="grey", ls=":", label="paper-experiment alpha_p (0.25 s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("proposed: estimator bandwidth vs " + ("noise" if axis == "bandwidth" else "latency")
                 + " (missing = crashed)")


def render(agg, grid, meta) -> str:
    L = ["# Robustness study: measurement noise, latency and model error (Case II)", ""]
    L.append(f"`{meta['command']}` on {meta['date']}: {meta['runs']} in-process runs of `case2` "
             f"({meta['duration_s']:g} s each, {meta['seeds']} seed(s) per point), {meta['wall_s']:.0f} s wall on "
             f"{meta['jobs']} process(es). Metric: steady-state RMSE of the true tracking error |p - p0| "
             "(t >= 10 s, m): mean over the seeds that did not crash ± half their spread, and the crashed count; "
             f"'lost' = a mean above {LOST_RMSE_M:g} m.")
    L.append("")
    if any(a in grid for a in ("noise", "latency", "mass", "inertia")):
        L += ["![robustness](robustness.png)", ""]
    for axis in ("noise", "latency", "mass", "inertia"):
        if axis not in grid:
            continue
        L += [f"## {axis}: {AXIS_LABEL[axis]}", "", "| level | " + " | ".join(CONTROLLERS) + " |",
              "|---|" + "---|" * len(CONTROLLERS)]
        for lv in grid[axis]:
            level = f"{lv} ({lv / 0.6:.0f} ms)" if axis == "latency" else f"{lv:g}"   # latency: plant steps of 1/600 s
            cells = " | ".join(_cell(agg.get((axis, json.dumps(lv), c))) for c in CONTROLLERS)
            L.append(f"| {level} | {cells} |")
        L.append("")
    for axis in ("bandwidth", "bandwidth_latency"):     # noise (with the paper's conditions) or latency vs alpha
        if axis not in grid:
            continue
        noise = axis == "bandwidth"
        xs = sorted({lv[0] for lv in grid[axis]})
        L += [f"## Estimator bandwidth against {'noise (proposed)' if noise else 'latency (proposed, no noise)'}", ""]
        if noise or "bandwidth" not in grid:
            L += ["![bandwidth](bandwidth.png)", ""]
        L += ["| alpha_p = alpha_a (s) | " + " | ".join(f"noise x{x:g}" if noise else f"latency {x} ({x / 0.6:.0f} ms)"
                                                     for x in xs) + (" | paper's conditions |" if noise else " |"),
              "|---|" + "---|" * (len(xs) + noise)]
        for a in sorted({lv[1] for lv in grid[axis]}):
            cells = [agg.get((axis, json.dumps([x, a]), "proposed")) for x in xs]
            cond = "hold" if all(c and c["conditions_ok"] for c in cells) else "**violated**"
            L.append(f"| {a:g} | " + " | ".join(_cell(c) for c in cells) + (f" | {cond} |" if noise else " |"))
        L.append("")
    rtf = meta.get("rtf")
    if rtf:
        L += ["## Cost of the sensor model", "",
              f"In-process real-time factor of `case2` (series recorded) with the `mocap` sensors on / off, best of "
              f"{rtf['repeats']} alternating {rtf['duration_s']:g} s runs in one process, on CPU time: "
              f"{rtf['rtf_mocap']:.0f}x / {rtf['rtf_off']:.0f}x = **{rtf['ratio']:.2f}** (target >= 0.90; on wall "
              f"time {rtf['wall_ratio']:.2f}). The sensor model itself costs {rtf['sensor_ms_per_sim_s']:.2f} ms of CPU "
              f"per simulated second against {rtf['loop_ms_per_sim_s']:.1f} ms for the whole loop without it. "
              f"Measured on a shared machine ({rtf['cpus']} CPUs, load average {rtf['load_average']:.1f} at the "
              "time): read the ratios, not the absolute rates.", ""]
    return "\n".join(L) + "\n"


def robustness(out: Path, *, seeds: int = 2, duration: float | None = None, jobs: int | None = None,
               quick: bool = False, bench: bool = True, axes=None, progress=None) -> dict:
    """Run the study (``axes``: a subset of GRID's) and write its report; returns {'rows', 'agg', 'report', 'meta'}."""
    if seeds < 1:
        raise ConfigError(f"--seeds {seeds}: must be >= 1")
    grid = QUICK_GRID if quick else GRID
    if axes:
        unknown = sorted(set(axes) - set(grid))
        if unknown:
            raise ConfigError(f"--axes: unknown axis {', '.join(unknown)}; known: {', '.join(grid)}")
        grid = {a: grid[a] for a in grid if a in axes}
    dur = duration if duration is not None else (15.0 if quick else 40.0)
    if not 10.0 < dur <= 40.0:
        raise ConfigError(f"--duration {dur}: must be in (10, 40] s (the metric window starts at 10 s)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    job_list = jobs_for(grid, seeds, dur)
    n_jobs = jobs or min(os.cpu_count() or 1, 4)
    t0 = time.perf_counter()
    every_10th = (lambda done, total: progress(done, total) if done % 10 == 0 or done == total else None) \
        if progress else None
    rows = run_all(run_point, job_list, n_jobs, every_10th, chunksize=2)
    wall = time.perf_counter() - t0
    agg = aggregate(rows)
    meta = {"command": f"vtolft robustness{' --quick' if quick else ''} --seeds {seeds}"
                       + (f" --axes {','.join(grid)}" if axes else ""),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "runs": len(rows), "duration_s": dur,
            "seeds": seeds, "wall_s": wall, "jobs": n_jobs}
    if bench:
        meta["rtf"] = measure_rtf_ratio(duration=5.0 if quick else 10.0)
    with open(out / "robustness.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()})
    (out / "robustness.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1, default=str))
    figures(agg, grid, out)
    report = out / "ROBUSTNESS.md"
    report.write_text(render(agg, grid, meta))
    return {"rows": rows, "agg": agg, "report": report, "meta": meta}

