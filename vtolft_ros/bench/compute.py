# SPDX-License-Identifier: Apache-2.0
"""Benchmarks of the pure core (no ROS): controller step time, in-process loop speed, sweep throughput."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..core.loop_schedule import EVENT_TOL_S, LoopSchedule, next_events
from ..core.scenario import load_scenario

PAPER_MT_US = 216.0
SCENARIO = "case2"          # the README's main job: faults and wind, experimental preset


def _stats_us(ns):
    a = np.asarray(ns, dtype=float) * 1e-3
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "mean_us": float(a.mean()),
            "max_us": float(a.max()), "n": int(a.size)}


def _inputs(sc, controller, duration):
    """Realistic step inputs from a short closed-loop run: position (states, references), attitude (the state
    at each attitude tick, the setpoint of the latest position tick <= t), fault estimator (commands, estimates)."""
    from ..core.simulation import simulate
    res = simulate(sc, controller=controller, duration=duration)
    P, A = res.pos, res.att
    tup = lambda row: tuple(float(v) for v in row)  # noqa: E731
    pos = [(tup(P["p"][i]), tup(P["v"][i]), tup(P["p0"][i]), tup(P["p0d"][i]), tup(P["p0dd"][i]))
           for i in range(len(P["t"]))]
    j = np.searchsorted(P["t"], A["t"] + 1e-9, side="right") - 1
    att = [(tup(A["q"][i]), tup(A["w"][i]), tup(P["q_c_raw"][j[i]]), float(P["thrust"][j[i]]))
           for i in range(len(A["t"]))]
    diag = [(float(A["t"][i]), tup(A["rotor_cmd"][i]), tup(A["tau_hat"][i]), tup(P["u_hat"][j[i]]), tup(A["q"][i]))
            for i in range(len(A["t"]))]
    return pos, att, diag, res.step_time_us


def time_steps(step, inputs, into: list) -> None:
    """Call ``step(*args)`` for every ``args`` of ``inputs``, appending each call's time (ns) to ``into``."""
    pc = time.perf_counter_ns
    for args in inputs:
        c0 = pc()
        step(*args)
        into.append(pc() - c0)


def bench_controllers(quick: bool) -> dict:
    """Per controller: position and attitude step time, median and p99 over replayed closed-loop inputs."""
    from ..core.controllers import make_attitude_controller, make_position_controller
    from ..core.params import CONTROLLERS
    sc = load_scenario(SCENARIO)
    duration, passes = (8.0, 2) if quick else (25.0, 5)
    over = []      # the cost of the timing itself (two clock reads around an empty call of the same arity)
    time_steps(lambda *a: None, [(1, 2, 3, 4, 5)] * 5000, over)
    out = {"scenario": SCENARIO, "replay_duration_s": duration, "passes": passes, "paper_mt_us": PAPER_MT_US,
           "timer_overhead_median_us": float(np.median(over)) * 1e-3, "controllers": {}, "notes": []}
    from ..core.fault_estimator import make_fault_estimator
    for name in CONTROLLERS:
        pos_in, att_in, diag_in, in_loop_us = _inputs(sc, name, duration)
        tp, ta, td = [], [], []
        for _ in range(passes):
            time_steps(make_position_controller(name, sc.params).step, pos_in, tp)
            time_steps(make_attitude_controller(name, sc.params).step, att_in, ta)
        sp, sa = _stats_us(tp), _stats_us(ta)
        out["controllers"][name] = {"position": sp, "attitude": sa,
                                    "sum_median_us": sp["median_us"] + sa["median_us"],
                                    "in_loop_mean_us": in_loop_us}
        if name == "proposed":     # the fault estimator's step per attitude tick, on the run's commands
            for _ in range(passes):
                time_steps(make_fault_estimator("proposed", sc.params).step, diag_in, td)
            out["diagnosis"] = _stats_us(td)
    return out


# -------------------------------------------------------------------------------------------------
# in-process loop

def bare_loop(n: int, schedule, events) -> float:
    """The in-process loop's skeleton: the same tick loop, event check and schedule look-up as
    :meth:`vtolft_ros.core.simulation.ClosedLoop.tick`, trivial work in place of control and physics.

    ``schedule``: the run's :class:`~vtolft_ros.core.loop_schedule.LoopSchedule`; ``events``: its fault and
    wind events, time-sorted. Returns the wall time (s) of ``n`` ticks.
    """
    x = (0.0,) * 13
    ne = len(events)
    ei = 0
    ev_next = events[0][0] if ne else math.inf
    dt = schedule.dt
    acc = 0.0
    w0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        if t + EVENT_TOL_S >= ev_next:       # phase events
            ei = next_events(events, ei, t)
            ev_next = events[ei][0] if ei < ne else math.inf
        pos_due, att_due, _ctl, _sense, _clock, _status = schedule.due(k)
        if pos_due:        # position tick: envelope check + position step
            acc += x[0] + x[1]
        if att_due:
            acc += x[6]
    return time.perf_counter() - w0


def _breakdown(sc, duration: float) -> dict:
    """Where a tick's time goes: plant step, wind, controllers, the rest (wrappers on one ClosedLoop)."""
    from ..core.simulation import ClosedLoop
    loop = ClosedLoop(sc)
    pc = time.perf_counter
    acc = {"plant_step": 0.0, "wind_step": 0.0}

    def timed(fn, key):
        def w(*a):
            c0 = pc()
            r = fn(*a)
            acc[key] += pc() - c0
            return r
        return w
    loop.plant.step = timed(loop.plant.step, "plant_step")
    loop.wind.step = timed(loop.wind.step, "wind_step")
    n = int(round(duration / loop.dt))
    w0 = pc()
    for _ in range(n):
        loop.tick()
    wall = pc() - w0
    sim = n * loop.dt
    ms = lambda s: 1e3 * s / sim     # ms of wall per sim second
    ctrl = loop.t_pos + loop.t_att
    return {"sim_s": sim, "wall_ms_per_sim_s": ms(wall), "plant_step_ms_per_sim_s": ms(acc["plant_step"]),
            "wind_ms_per_sim_s": ms(acc["wind_step"]), "controllers_ms_per_sim_s": ms(ctrl),
            "other_ms_per_sim_s": ms(wall - acc["plant_step"] - acc["wind_step"] - ctrl),
            "plant_step_us": 1e6 * acc["plant_step"] / n}


def bench_inprocess(quick: bool) -> dict:
    from ..core.simulation import simulate
    reps = 3
    out = {"scenarios": {}, "repetitions": reps,
           "notes": ["real_time_factor: the best of the repetitions (the least disturbed by other load on the "
                     "machine); real_time_factor_median beside it; bare loop likewise"]}
    for name in ("paper-sim", "case2"):
        sc = load_scenario(name)
        dur = 10.0 if quick else min(sc.duration, 60.0)
        runs = [simulate(sc, duration=dur) for _ in range(reps)]
        res = min(runs, key=lambda r: r.wall_time_s)
        rtf = res.duration_s / res.wall_time_s
        rtf_med = float(np.median([r.duration_s / r.wall_time_s for r in runs]))
        schedule = LoopSchedule(sc.params)
        n = schedule.ticks(dur)
        ev = sorted(list(sc.fault_events()) + list(sc.wind_events()), key=lambda e: e[0])
        walls = [bare_loop(n, schedule, ev) for _ in range(3)]
        bare_rtf = dur / min(walls)
        out["scenarios"][name] = {"duration_s": res.duration_s, "wall_s": res.wall_time_s, "real_time_factor": rtf,
                                  "real_time_factor_median": rtf_med,
                                  "bare_loop_real_time_factor": bare_rtf, "ratio_to_bare": rtf / bare_rtf,
                                  "crashed": res.crashed}
    out["breakdown_case2"] = _breakdown(load_scenario("case2"), 5.0 if quick else 20.0)
    return out


# -------------------------------------------------------------------------------------------------
# sweep throughput

def _one_run(args):
    name, duration = args
    from ..core.simulation import simulate
    sc = load_scenario(name)
    t0 = time.perf_counter()
    res = simulate(sc, duration=duration)
    return res.duration_s, time.perf_counter() - t0


def _warm(_):
    from ..core import simulation  # noqa: F401  (import cost out of the timed part)
    return os.getpid()


#: the grid of the bench's ``vtolft sweep`` (jobs = controllers x fault sets x winds x onsets; each job
#: bisects the fault magnitude: runs = the evaluations of all jobs)
SWEEP_GRID_QUICK = {"controller": ["proposed", "pid"], "faults": "1,1+2,2,3,4", "wind": "0,4,8", "onset": "10"}
SWEEP_GRID_FULL = {"controller": ["proposed", "pid"], "faults": "1,1+2,2,3,4", "wind": "0,2,4,6,8",
                   "onset": "10,13,16,19"}


def _measure_vtolft_sweep(quick: bool, work) -> dict:
    """``vtolft sweep`` as a user runs it (a subprocess of the real command, figures included): vehicle-s
    per wall s of the whole command and of the sweep proper (its own info), with the grid and run count."""
    grid = SWEEP_GRID_QUICK if quick else SWEEP_GRID_FULL
    out_dir = (Path(work) if work else Path(tempfile.mkdtemp(prefix="vtolft_bench_sweep_"))) / "sweep"
    cmd = [sys.executable, "-m", "vtolft_ros.cli", "sweep", "--out", str(out_dir), "--controller", *grid["controller"],
           "--faults", grid["faults"], "--wind", grid["wind"], "--onset", grid["onset"], "--quiet"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        return {"status": f"vtolft sweep failed (status {r.returncode}): {r.stderr.strip()[-300:]}"}
    doc = json.loads((out_dir / "sweep.json").read_text())
    info, rows = doc["info"], doc["rows"]
    vs = info["vehicle_seconds"]
    return {"status": "measured", "command": "vtolft " + " ".join(cmd[3:]), "grid": grid, "jobs": len(rows),
            "runs": int(sum(int(x.get("evaluations") or 0) for x in rows)), "workers": info.get("workers"),
            "vehicle_seconds": vs, "wall_s": wall, "vehicle_s_per_s": vs / wall,
            "sweep_wall_s": info.get("wall_s"),
            "sweep_reported_vehicle_s_per_s": info.get("vehicle_seconds_on_path_per_wall_s",
                                                       info.get("vehicle_seconds_per_wall_s")),
            "cpu_s": info.get("cpu_s"), "lookahead": info.get("lookahead", 1),
            # the runs on the bisection path (what lookahead 1 simulates): the figure the target is judged on
            "vehicle_seconds_on_path": info.get("vehicle_seconds_on_path", vs),
            "vehicle_s_on_path_per_s": info.get("vehicle_seconds_on_path", vs) / wall,
            "vehicle_s_per_cpu_s": vs / info["cpu_s"] if info.get("cpu_s") else None}


def bench_sweep(quick: bool, work=None) -> dict:
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp
    ncpu = os.cpu_count() or 1
    dur = 10.0 if quick else 40.0
    sim_s, wall = _one_run((SCENARIO, dur))
    out = {"scenario": SCENARIO, "run_duration_s": dur,
           "single_run": {"sim_s": sim_s, "wall_s": wall, "vehicle_s_per_s": sim_s / wall}, "parallel": {}}
    ctx = mp.get_context("fork") if hasattr(os, "fork") else None
    for nproc in sorted({ncpu, 2 * ncpu} if not quick else {ncpu}):
        runs = 2 * nproc
        with ProcessPoolExecutor(max_workers=nproc, mp_context=ctx) as pool:
            list(pool.map(_warm, range(nproc)))
            t0 = time.perf_counter()
            res = list(pool.map(_one_run, [(SCENARIO, dur)] * runs))
            w = time.perf_counter() - t0
        tot = sum(r[0] for r in res)
        out["parallel"][str(nproc)] = {"processes": nproc, "runs": runs, "vehicle_seconds": tot, "wall_s": w,
                                       "vehicle_s_per_s": tot / w, "speedup_vs_single": (tot / w) / (sim_s / wall)}
    out["studies_sweep"] = _measure_vtolft_sweep(quick, work)
    return out
