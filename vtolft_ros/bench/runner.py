# SPDX-License-Identifier: Apache-2.0
"""Run the selected benchmark parts, collect one JSON document, render the table."""

from __future__ import annotations

import os
import platform
import shutil
import sys
import tempfile
import time
import traceback
from contextlib import suppress
from pathlib import Path

from ..summary import na as _f
from . import TARGETS
from .messages import RATES as _LOOP_RATES

LOOP_MSGS = sum(r for r, _ in _LOOP_RATES.values())   # messages per sim s the lockstep loop publishes


def meta(quick: bool, parts) -> dict:
    from importlib.metadata import version
    rclpy_v = "unknown"
    for dist in ("ros-jazzy-rclpy", "rclpy"):
        with suppress(Exception):
            rclpy_v = version(dist)
            break
    load = cpu_model = None
    with suppress(OSError):
        load = os.getloadavg()
    with suppress(OSError):
        cpu_model = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                          if ln.startswith("model name")), None)
    return {"timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "cpu_count": os.cpu_count(), "cpu_model": cpu_model,
            "python": platform.python_version(), "rclpy": rclpy_v,
            "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
            "platform": platform.platform(), "load_average_at_start": load, "quick": quick, "parts": list(parts)}

def run(parts, quick: bool, workdir: Path | None = None) -> dict:
    """Run ``parts`` (names from :data:`PARTS`) and return the results document; ``workdir``: where the runs
    go and stay (default: a temporary directory, removed)."""
    from . import compute, messages, rosloop
    from .cpu import CpuSampler
    log = lambda s: print(s, file=sys.stderr, flush=True)
    fns = {"controller": lambda w: compute.bench_controllers(quick),
           "inprocess": lambda w: compute.bench_inprocess(quick),
           "lockstep": lambda w: rosloop.bench_lockstep(w, quick),
           "realtime": lambda w: rosloop.bench_realtime(w, quick),
           "recorder": lambda w: rosloop.bench_recorder(w, quick),
           "sweep": lambda w: compute.bench_sweep(quick, w),
           "messages": lambda w: messages.bench_messages(quick),
           "profile": lambda w: rosloop.bench_profile(w, quick),
           "rtcauses": lambda w: rosloop.bench_rtcauses(w, quick)}
    own = workdir is None
    work = Path(tempfile.mkdtemp(prefix="vtolft_bench_")) if own else Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    doc = {"meta": meta(quick, parts), "results": {}, "wall_s": {}, "machine_load": {}}
    t_all = time.perf_counter()
    try:
        for p in parts:
            log(f"vtolft bench: {p} ...")
            with CpuSampler(interval=0.25) as cs:
                t0 = time.perf_counter()
                try:
                    doc["results"][p] = fns[p](work / p)
                except Exception as exc:   # report the failure, go on with the other parts
                    if rosloop.is_interrupt(exc):
                        raise KeyboardInterrupt from exc
                    doc["results"][p] = {"error": f"{type(exc).__name__}: {exc}",
                                         "traceback": traceback.format_exc(limit=5)}
                t1 = time.perf_counter()
                time.sleep(0.3)
            doc["wall_s"][p] = t1 - t0
            w = cs.window(t0 + 0.3, t1) if t1 - t0 > 0.6 else {}
            if w.get("available"):
                # cores busy with this bench's processes, and with everything else on the machine
                doc["machine_load"][p] = {"ours_cores": round(w["ours_cores"], 3),
                                          "others_cores": None if w["others_cores"] is None
                                          else round(w["others_cores"], 3), "cpu_count": w["cpu_count"]}
            log(f"vtolft bench: {p} done in {doc['wall_s'][p]:.1f} s")
    finally:
        doc["wall_s"]["total"] = time.perf_counter() - t_all
        if own:
            shutil.rmtree(work, ignore_errors=True)
        else:
            doc["meta"]["workdir"] = str(work)
    doc["table"] = rows(doc["results"])
    if doc["machine_load"]:
        doc["table"].append({"part": "machine", "figure": "cores busy: others (ours) per part", "value": ", ".join(
            f"{p} {m['others_cores']:.2f} ({m['ours_cores']:.2f})" for p, m in doc["machine_load"].items()
            if m.get("others_cores") is not None), "baseline": f"of {os.cpu_count()} CPUs; others = the machine's "
            "busy time minus this bench's", "ratio": None, "target": "", "met": ""})
    return doc


# -------------------------------------------------------------------------------------------------
# table

def _fn(name: str) -> str:
    """'file.py:12(func)' -> 'func'; '~:0(<built-in method rclpy._rclpy_pybind11.publish>)' -> 'publish'."""
    inner = name[name.find("(") + 1:-1] if name.endswith(")") and "(" in name else name
    if inner.startswith("<built-in method "):
        return inner[len("<built-in method "):].rstrip(">").split(".")[-1]
    if inner.startswith("<method "):
        return inner[len("<method "):].rstrip(">").replace("'", "")
    return inner


def _errors(d: dict) -> str:
    """The period error figures of ``d``, p50 / p99 / max (ms)."""
    return (f"{_f(d.get('error_p50_ms'), '{:.3f}')} / {_f(d.get('error_p99_ms'), '{:.3f}')} / "
            f"{_f(d.get('error_max_ms'), '{:.2f}')}")


def rows(res: dict) -> list:
    """Table rows: {part, figure, value, baseline, ratio, target, met}."""
    out = []

    def row(part, figure, value, baseline="", ratio=None, target="", met=None):
        out.append({"part": part, "figure": figure, "value": value, "baseline": baseline,
                    "ratio": None if ratio is None else round(ratio, 4), "target": target,
                    "met": "" if not target else "n/a" if met is None else "yes" if met else "NO"})

    def failed(part, label, r, n=80) -> bool:
        """True if the result ``r`` is an error, which then gets its row (the first ``n`` characters)."""
        if r and "error" in r:
            row(part, label, "error: " + r["error"][:n])
        return bool(r and "error" in r)

    def part(name, label, n=80):
        """The results of part ``name``; None if absent or failed."""
        return None if failed(name, label, res.get(name), n) else res.get(name)

    r = part("controller", "step time", None)
    if r:
        mt = r["paper_mt_us"]
        for name, c in r["controllers"].items():
            for loop in ("position", "attitude"):
                p = c[loop]
                row("controller", f"{name} {loop} med/p99 us", f"{p['median_us']:.1f} / {p['p99_us']:.1f}",
                    f"paper MT {mt:g}", p["median_us"] / mt)
            s = c["sum_median_us"]
            row("controller", f"{name} pos+att median us", f"{s:.1f}", f"paper MT {mt:g}", s / mt,
                f"< {TARGETS['controller_step_us']:g}", s < TARGETS["controller_step_us"])
        d = r.get("diagnosis")
        if d:
            a = r["controllers"]["proposed"]["attitude"]
            row("controller", "fault estimator med/p99 us", f"{d['median_us']:.1f} / {d['p99_us']:.1f}",
                f"proposed attitude step {a['median_us']:.1f}", d["median_us"] / a["median_us"],
                f"< {TARGETS['diagnosis_step_us']:g}", d["median_us"] < TARGETS["diagnosis_step_us"])
    r = part("inprocess", "RTF", None)
    if r:
        for name, s in r["scenarios"].items():
            row("inprocess", f"{name} RTF", f"{s['real_time_factor']:.1f}x",
                f"bare loop {s['bare_loop_real_time_factor']:.0f}x", s["ratio_to_bare"],
                f">= {TARGETS['inprocess_rtf']:g}", s["real_time_factor"] >= TARGETS["inprocess_rtf"])
        b = r.get("breakdown_case2")
        if b:
            row("inprocess", "case2 ms wall per sim s", f"{b['wall_ms_per_sim_s']:.2f}",
                f"plant {b['plant_step_ms_per_sim_s']:.2f}, ctrl {b['controllers_ms_per_sim_s']:.2f}, "
                f"wind {b['wind_ms_per_sim_s']:.2f}, rest {b['other_ms_per_sim_s']:.2f}")
    r = res.get("lockstep")
    if r:
        bare = r.get("bare_mean_real_time_factor") or (r.get("bare") or {}).get("real_time_factor")
        bl = f"bare ping {bare:.2f}x" if bare else "bare ping n/a"
        if r.get("bare_spread") is not None:
            bl += f" (mean of first/last, spread {r['bare_spread']:.0%})"
        br = (r.get("bare_recorder") or {}).get("real_time_factor")
        for key, label in (("bare", "bare 3-proc ping RTF (first)"), ("bare_after", "bare 3-proc ping RTF (last)"),
                           ("bare_full", "bare ping, all messages RTF"),
                           ("bare_recorder", "bare ping + recorder RTF"),
                           ("ros", "ROS lockstep RTF (recorder)"),
                           ("ros_processes", "ROS lockstep RTF (recorder, 3 procs)"),
                           ("ros_no_recorder", "ROS lockstep RTF (no recorder, 3 procs)"),
                           ("composed", "loop executable RTF (no recorder)")):
            if key not in r:
                continue
            s = r.get(key) or {}
            if failed("lockstep", label, s):
                continue
            v = s.get("real_time_factor")
            value = f"{_f(v, '{:.2f}')}x"
            if key in ("bare", "bare_after"):
                row("lockstep", label, value, "the floor: no physics, no control")
            elif key == "composed":
                row("lockstep", label, value, bl, s.get("ratio_to_bare"),
                    f">= {TARGETS['composed_rtf']:g}", None if v is None else v >= TARGETS["composed_rtf"])
            elif key in ("ros", "ros_processes"):
                ok = None if v is None or not bare else (v >= TARGETS["lockstep_rtf"] and
                                                          v / bare >= TARGETS["lockstep_vs_bare"])
                how = "vtolft run (lockstep default: loop executable + recorder process)" if key == "ros" \
                    else "vtolft run --no-composed"
                vs_rec = f"; {s['ratio_to_bare_recorder']:.2f} of bare ping + recorder {br:.2f}x" \
                    if s.get("ratio_to_bare_recorder") and br else ""
                bag = s.get("bag_loss")
                lost = f"; bag lost {bag['lost']} of {bag['expected']}" if bag else ""
                row("lockstep", label, value, f"{how}; {bl}{vs_rec}{lost}", s.get("ratio_to_bare"),
                    f">= {TARGETS['lockstep_rtf']:g} and >= {TARGETS['lockstep_vs_bare']:g} bare", ok)
            else:       # bare_full, bare_recorder (with its recorded count), ros_no_recorder
                rec = s.get("recorded_total")
                row("lockstep", label, value, bl + (f"; {rec} messages recorded" if rec is not None else ""),
                    s.get("ratio_to_bare"))
            c = s.get("cpu") or {}
            if c.get("available"):
                per = c.get("cpu_ms_per_sim_s") or {}
                top = ", ".join(f"{k} {v:.0f}" for k, v in sorted(per.items(), key=lambda kv: -kv[1])[:3])
                row("lockstep", "  CPU ms per sim s", f"{c.get('ours_cpu_ms_per_sim_s', 0):.0f}",
                    f"{top}; cores: ours {c['ours_cores']:.2f}, others {_f(c.get('others_cores'), '{:.2f}')} "
                    f"of {c['cpu_count']}")
    r = part("messages", "per-message cost")
    if r:
        o = r["per_message_us"].get("odometry", {})
        row("messages", "odometry build / read us", f"{o.get('build_us', 0):.1f} / {o.get('read_us', 0):.1f}",
            f"rclpy {o.get('rclpy_build_serialize_us', 0):.1f} / {o.get('rclpy_deserialize_us', 0):.1f}; "
            f"{o.get('bytes')} B")
        row("messages", "Python msg work, ms per sim s", f"{r['loop_ms_per_sim_s']:.1f}",
            f"rclpy messages {r.get('rclpy_loop_ms_per_sim_s', 0):.1f}; {r['messages_per_sim_s']} msgs/sim s "
            f"published, {r['critical_path_messages_per_sim_s']} on the critical path")
    r = part("realtime", "period error")
    runs = (r.get("runs") or ({"5s": r} if "loops" in r else {})) if r else {}
    for name, run in runs.items():
        if failed("realtime", f"{name} period error", run):
            continue
        tag = name + (f" ({', '.join(f'{k}={v}' for k, v in run['env'].items())})" if run.get("env") else "")
        for key, L in run["loops"].items():
            c, s = L["controller_diagnostics"], L["subscriber_arrivals"]
            ok = None
            if c.get("error_p99_ms") is not None and c.get("error_max_ms") is not None:
                ok = (c["error_p99_ms"] <= TARGETS["realtime_p99_err_ms"]
                      and c["error_max_ms"] <= TARGETS["realtime_max_err_ms"] and not c.get("missed"))
            b, bb = L.get("bare_timer") or {}, L.get("bare_timer_beside") or {}
            base = f"bare timer {_errors(b)}, {b.get('missed', 'n/a')} missed" if b else ""
            if bb.get("error_p99_ms") is not None:
                base += f"; beside the run {_errors(bb)}, {bb.get('missed', 'n/a')} missed"
            gc_txt = ""
            if c.get("gc_auto_pauses") is not None:
                gc_txt = (f"; gc: {_f(c.get('gc_slack_collections'), '{:.0f}')} in the slack (max "
                          f"{_f(c.get('gc_slack_pause_max_ms'), '{:.2f}')} ms), "
                          f"{_f(c.get('gc_auto_pauses'), '{:.0f}')} automatic")
            if c.get("sched_fifo"):
                gc_txt += f"; SCHED_FIFO {c['sched_fifo']}"
            row("realtime", f"{tag} {key} period err p50/p99/max ms, missed",
                f"{_errors(c)}, {_f(c.get('missed'), '{:.0f}')} of {_f(c.get('periods'), '{:.0f}')}",
                (base + gc_txt).lstrip("; "),
                (c["error_p99_ms"] / b["error_p99_ms"]) if c.get("error_p99_ms") is not None
                and b.get("error_p99_ms") else None,
                f"p99 <= {TARGETS['realtime_p99_err_ms']:g}, max <= {TARGETS['realtime_max_err_ms']:g}, "
                "0 missed", ok)
            sok = None if s.get("error_p99_ms") is None else s["error_p99_ms"] <= TARGETS["realtime_subscriber_p99_ms"]
            row("realtime", f"{tag} {key} at subscriber p50/p99/max, missed",
                f"{_errors(s)}, {s.get('missed', 'n/a')} of {s.get('periods', 0)}",
                f"nominal {L['nominal_ms']:.3f} ms; incl. DDS delivery", None,
                f"p99 <= {TARGETS['realtime_subscriber_p99_ms']:g}", sok)
    r = part("recorder", "lossless rate")
    if r:
        hl = r.get("highest_lossless_rate")
        tried = ", ".join(f"{s['rate_target']:.0f}{'' if s['lossless'] else ' LOSS'}"
                          f"{'' if s['publisher_sustained'] else ' (pub ' + _f(s['rate_achieved'], '{:.0f}') + ')'}"
                          for s in r["steps"])
        row("recorder", "highest lossless msg/s", _f(hl, "{:.0f}"), f"tried {tried}; the loop makes {LOOP_MSGS} "
            f"msgs per sim s ({5 * LOOP_MSGS}/s at 5x)", None,
            f">= {TARGETS['recorder_msgs']:g}", None if hl is None else hl >= TARGETS["recorder_msgs"])
    r = part("sweep", "throughput")
    if r:
        single = r["single_run"]["vehicle_s_per_s"]
        row("sweep", "single simulate() vehicle-s/s", f"{single:.0f}")
        for n, p in r["parallel"].items():
            row("sweep", f"{n}-process simulate() vehicle-s/s", f"{p['vehicle_s_per_s']:.0f}",
                f"single {single:.0f}", p["speedup_vs_single"], f">= {TARGETS['sweep_vs']:g}",
                p["vehicle_s_per_s"] >= TARGETS["sweep_vs"])
        s = r.get("studies_sweep") or {}
        if s.get("status") == "measured":
            g = s.get("grid") or {}
            grid = (f"{len(g.get('controller', []))} controllers x faults {g.get('faults')} x wind {g.get('wind')} "
                    f"x onset {g.get('onset')}") if g else "?"
            vp = s.get("vehicle_s_on_path_per_s", s["vehicle_s_per_s"])
            ok = vp >= TARGETS["sweep_vs"] and (s.get("runs") or 0) >= TARGETS["sweep_runs"]
            row("sweep", "vtolft sweep vehicle-s/s (runs on the bisection path)", f"{vp:.0f}",
                f"single simulate() {single:.0f}; {grid} = {s.get('jobs')} jobs, {s.get('runs')} runs, "
                f"{s.get('workers')} workers, lookahead {s.get('lookahead', 1)}: "
                f"{s.get('vehicle_seconds_on_path', s['vehicle_seconds']):.0f} vehicle-s on the path of "
                f"{s['vehicle_seconds']:.0f} simulated ({s['vehicle_s_per_s']:.0f}/s, "
                f"{_f(s.get('vehicle_s_per_cpu_s'), '{:.0f}')} per CPU-s) in {s['wall_s']:.1f} s (whole command; "
                f"sweep proper {_f(s.get('sweep_reported_vehicle_s_per_s'), '{:.0f}')})",
                vp / single, f">= {TARGETS['sweep_vs']:g}, >= {TARGETS['sweep_runs']} runs", ok)
        else:
            row("sweep", "vtolft sweep", s.get("status", "n/a"))
    r = part("profile", "lockstep")
    for name, p in (r["processes"].items() if r else ()):
        if failed("profile", name, p, None):
            continue
        top = p.get("top_tottime") or []
        row("profile", f"{name} top 3 (CPU self time)", "; ".join(f"{_fn(t['function'])} {_f(t.get('share'), '{:.0%}')}"
                                                                 for t in top[:3]),
            f"of {_f(p.get('total_s'), '{:.1f}')} CPU s (whole process)")
    return out


def _cell(v) -> str:
    if v is None:
        return ""
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def render(doc: dict) -> str:
    m = doc["meta"]
    head = (f"vtolft bench ({'quick' if m['quick'] else 'full'})  {m['timestamp']}  {m['cpu_count']} CPUs "
            f"({m.get('cpu_model') or '?'}), load {tuple(round(x, 2) for x in m['load_average_at_start'] or ())}, "
            f"Python {m['python']}, rclpy {m['rclpy']}")
    cols = ("part", "figure", "value", "baseline", "ratio", "target", "met")
    table = [[_cell(r[c]) for c in cols] for r in doc["table"]]
    w = [max(len(c), *(len(t[i]) for t in table)) if table else len(c) for i, c in enumerate(cols)]
    lines = [head, "  ".join(c.ljust(w[i]) for i, c in enumerate(cols)), "  ".join("-" * x for x in w)]
    lines += ["  ".join(t[i].ljust(w[i]) for i in range(len(cols))).rstrip() for t in table]
    lines.append(f"ratio = value / baseline (the baseline measured in the same run); wall time "
                 f"{doc['wall_s'].get('total', 0):.0f} s")
    return "\n".join(lines)
