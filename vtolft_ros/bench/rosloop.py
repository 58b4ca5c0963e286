# SPDX-License-Identifier: Apache-2.0
"""Benchmarks on real processes and real DDS: lockstep loop, bare ping loop, composed loop,
realtime jitter, recorder throughput, and a profiled lockstep run.

Every measurement reserves its own ROS domain (:class:`vtolft_ros.orchestrate.DomainLease`) with
localhost-only discovery, so it never sees another run on the machine.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from contextlib import ExitStack, closing, contextmanager, suppress
from pathlib import Path

import numpy as np
import yaml

from ..errors import RunError
from ..orchestrate import (MODULES, NODES, DomainLease, Listener, Proc, Run, environ_restored, node_command,
                           recorder_env, run_env, write_recorder_params)
from ..topics import DEFAULT_NAMESPACE, READY, RECORDER_STATUS
from .messages import RATES

NS = DEFAULT_NAMESPACE
LOCKSTEP_SCENARIO = "case2"
REALTIME_SCENARIO = "hover"


def is_interrupt(exc: BaseException) -> bool:
    """vtolft run turns Ctrl-C / SIGTERM into an error of its own: the bench must stop on it, not go on."""
    return type(exc).__name__ == "RunInterrupted" or str(exc).startswith("interrupted")


def _attempt(store: dict, key: str, fn, *a, **kw) -> None:
    """``store[key] = fn(*a, **kw)``, or ``{"error": ...}``: one failing measurement must not lose the others
    (an interrupt stops the bench)."""
    try:
        store[key] = fn(*a, **kw)
    except Exception as exc:
        if is_interrupt(exc):
            raise KeyboardInterrupt from exc
        store[key] = {"error": f"{type(exc).__name__}: {exc}"}


def _py(module: str) -> list:
    return [sys.executable, "-m", module]


def _result(path: Path) -> dict:
    """The JSON result file a bench process wrote at its end ({} if it wrote none)."""
    with suppress(OSError, ValueError):
        return json.loads(Path(path).read_text())
    return {}


def _bag_counts(bag) -> dict:
    """{topic: messages} from a finished bag's metadata.yaml."""
    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def _wait_subscribed(domain: int, node_name: str, topics: list, proc: Proc, timeout: float) -> bool:
    """Wait (through the ROS graph) until ``node_name`` subscribes to every topic; False if ``proc`` died."""
    with closing(Listener(domain, name="bench_listener")) as ls:
        end = time.monotonic() + timeout
        while time.monotonic() < end and proc.alive():
            if all(any(i.node_name == node_name for i in ls.node.get_subscriptions_info_by_topic(t)) for t in topics):
                return True
            ls.spin(0.05)
        return False


def _recorder(domain: int, start, params: Path, namespace: str = "/", stop_timeout: float = 15.0) -> Proc:
    """The recorder executable with the params file ``params``, started by ``start`` (see :func:`_domain`),
    once it reports ``ready`` (every subscription exists)."""
    remap = ["-r", f"__ns:={namespace}"] if namespace != "/" else []
    rec = start("recorder", node_command("recorder") + ["--ros-args", "--params-file", str(params), *remap],
                stop_timeout, recorder_env)
    with closing(Listener(domain, namespace, name="bench_listener")) as ls:
        if not ls.wait_state(RECORDER_STATUS, READY, rec, 30.0):
            raise RunError(f"recorder did not report ready: {rec.tail()}")
    return rec


@contextmanager
def _domain(work: Path):
    """A ROS domain reserved for one measurement: yields ``(domain id, start)``, where ``start(name, cmd,
    stop_timeout=5.0, env_of=None)`` runs a process in it (log ``work/logs/<name>.log``; ``env_of`` maps the
    domain's environment to the process's, e.g. ``recorder_env``). Leaving stops them (SIGINT, waiting
    ``stop_timeout`` s), the last started first, then releases the domain."""
    lease = DomainLease()
    logs = work / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stops:
        stops.callback(lease.release)
        env = run_env(lease.id)

        def start(name: str, cmd: list, stop_timeout: float = 5.0, env_of=None) -> Proc:
            p = Proc(name, cmd, logs / f"{name}.log", env_of(env) if env_of else env)
            stops.callback(p.stop, signal.SIGINT, stop_timeout)
            return p
        yield lease.id, start


def _wait_exit(proc: Proc, timeout: float):
    end = time.monotonic() + timeout
    while proc.alive() and time.monotonic() < end:
        time.sleep(0.02)
    return not proc.alive()


def _observer(name: str, topics: list, result: Path, domain: int, start) -> Proc:
    """The observer process (started by ``start``, see :func:`_domain`), once it subscribes to ``topics``."""
    cmd = _py("vtolft_ros.bench.pingloop") + ["observe", "--ns", NS, "--result", str(result), "--timeout", "600"] + \
        [x for t in topics for x in ("--topic", t)]
    p = start(name, cmd, 10.0)
    if not _wait_subscribed(domain, "bench_observer", [t.partition(":")[0] for t in topics], p, 30.0):
        raise RunError(f"bench observer did not start: {p.tail()}")
    return p


def _clock_window(obs: dict):
    """[wall0, wall1, sim span] of the /clock arrivals [(wall, stamp)], or None."""
    a = obs.get("/clock") or []
    if len(a) < 2:
        return None
    (w0, t0), (w1, t1) = a[0], a[-1]
    return [w0, w1, t1 - t0] if w1 > w0 else None


# -------------------------------------------------------------------------------------------------
# lockstep: the real loop through vtolft run (with the recorder)

def lockstep_run(work: Path, duration: float, composed: bool = True, record: bool = True) -> dict:
    """``vtolft run case2`` (controller ``proposed``) in lockstep (:class:`vtolft_ros.orchestrate.Run`, the real
    executables: ``composed``, the default, the ``loop`` executable, else ``--no-composed``, one process per
    node); ``record``: with the recorder as users run it, else the loop alone (no recorder, no fault_estimator:
    no bag). RTF from the plant's end report and from the /clock arrivals at an observer process."""
    from ..core.scenario import load_scenario
    sc, controller = load_scenario(LOCKSTEP_SCENARIO), "proposed"
    obs_file = work / "lockstep_clock.json"
    with _domain(work) as (domain, start):
        _observer("clock_observer", ["/clock:rosgraph_msgs/msg/Clock"], obs_file, domain, start)
        t0 = time.perf_counter()
        summary = Run(sc, controller, "lockstep", work / "run", duration=duration, progress=False,
                      domain_id=domain, composed=composed, record=record,
                      diagnosis=None if record else False).execute()
    total = time.perf_counter() - t0
    window = _clock_window(_result(obs_file))
    bag_loss = None
    if record:
        with suppress(OSError, KeyError, TypeError, ValueError):
            bag_loss = _bag_loss(_bag_counts(summary["bag"]), duration)
    return {"scenario": LOCKSTEP_SCENARIO, "controller": controller, "duration_s": summary.get("duration_s"),
            "bag_loss": bag_loss, "composed": summary.get("composed"), "recorder": record,
            "real_time_factor_summary": summary.get("real_time_factor"),
            "real_time_factor": (window[2] / (window[1] - window[0]) if window else None)
            or summary.get("real_time_factor"), "window": window,
            "wall_total_s": total, "end_reason": summary.get("end_reason"),
            "mt_position_us": summary.get("mt_position_us"), "mt_attitude_us": summary.get("mt_attitude_us")}


# -------------------------------------------------------------------------------------------------
# the bare ping loop and the composed loop

def ping_loop(work: Path, duration: float, pattern: str = "critical", recorder: bool = False) -> dict:
    """The bare three-process ping loop; ``recorder``: with the recorder executable recording every
    loop topic beside it (as ``vtolft run`` starts it: sim time, keep-all), the bare recorder baseline."""
    with _domain(work) as (domain, start):
        rec = _recorder(domain, start, write_recorder_params(work / "recorder.yaml", work / "bag", NS), NS) \
            if recorder else None
        result = work / f"ping_{pattern}.json"
        for role in ("pos", "att", "plant"):
            cmd = _py("vtolft_ros.bench.pingloop") + [role, "--ns", NS, "--duration", str(duration),
                                                      "--pattern", pattern, "--timeout", str(60 + 10 * duration)]
            if role == "plant":
                cmd += ["--result", str(result)] + (["--subscribers", "3"] if recorder else [])
            elif recorder:
                cmd.append("--recorder")
            p = start(f"ping_{pattern}_{role}", cmd)
        if not _wait_exit(p, 90.0 + 10.0 * duration):
            raise RunError(f"bare ping loop ({pattern}) did not finish: {p.tail()}")
        res = _result(result)
        if not res:
            raise RunError(f"bare ping loop ({pattern}) failed: {p.tail()}")
        if rec is not None:
            time.sleep(1.0)
            rec.stop(signal.SIGINT, 15.0)
            try:
                res["recorded_total"] = sum(_bag_counts(work / "bag").values())
            except (OSError, KeyError, TypeError, ValueError):
                res["recorded_total"] = None
    res["pattern"] = pattern
    res["recorder"] = recorder
    return res


_TOPIC = {"position_estimate": "position_controller/estimate", "attitude_estimate": "attitude_controller/estimate",
          "q_c_filtered": "attitude_controller/q_c_filtered", "disturbance_force": "disturbance/force",
          "disturbance_torque": "disturbance/torque"}
#: messages per sim second of the lockstep loop's fixed-rate topics (what a lossless bag holds; not /clock,
#: which lockstep also publishes at the input barriers), by topic name relative to the namespace
LOOP_RATES = {_TOPIC.get(k, k): rate for k, (rate, _readers) in RATES.items() if k != "clock"}


def _bag_loss(counts: dict, duration: float) -> dict:
    """Expected vs recorded messages of the fixed-rate loop topics."""
    exp = {f"{NS}/{rel}": int(round(rate * duration)) for rel, rate in LOOP_RATES.items()}
    rec = sum(min(int(counts.get(name, 0)), e) for name, e in exp.items())
    return {"expected": sum(exp.values()), "recorded": rec, "lost": sum(exp.values()) - rec}


def bench_lockstep(work: Path, quick: bool) -> dict:
    dur = 10.0 if quick else 30.0   # shorter runs are dominated by the start
    out = {"duration_s": dur, "scenario": LOCKSTEP_SCENARIO, "executor": _executor_name(), "notes": [
        "bare: the three-process ping loop (vtolft_ros.bench.pingloop), critical-path messages only; bare_full: the "
        "same with every side output the nodes publish; bare_recorder: bare_full with the recorder executable "
        "recording every topic beside it (the floor of a recorded loop); ros: vtolft run as users run it (lockstep "
        "default: the three nodes composed in the loop executable, the recorder a process of its own); "
        "ros_processes: vtolft run --no-composed (one process per node, recorder); real_time_factor from the "
        "/clock arrivals at an observer process over the loop proper, real_time_factor_summary is the run "
        "summary's; ros_no_recorder: the three node processes without the recorder, composed: the loop "
        "executable without the recorder (both started by vtolft run's orchestrator, orchestrate.Run, with "
        "record=False: no recorder, no fault_estimator, no bag). cpu: CPU time of every process over the loop "
        "window, per simulated second, and the cores the rest of the machine used meanwhile."]}

    from .cpu import CpuSampler

    def sampled(fn, *a, **kw):
        with CpuSampler() as cs:
            r = fn(*a, **kw)
            time.sleep(0.1)
        if r.get("window"):
            r["cpu"] = cs.window(*r["window"])
        return r

    def attempt(key, fn, *a, **kw):
        _attempt(out, key, sampled, fn, *a, **kw)
    attempt("bare", ping_loop, work / "ping_critical", dur, "critical")
    attempt("bare_full", ping_loop, work / "ping_full", dur, "full")
    attempt("bare_recorder", ping_loop, work / "ping_full_rec", dur, "full", True)
    attempt("ros", lockstep_run, work / "lockstep", dur)
    attempt("ros_processes", lockstep_run, work / "lockstep_procs", dur, composed=False)
    attempt("ros_no_recorder", lockstep_run, work / "lockstep_norec", dur, composed=False, record=False)
    attempt("composed", lockstep_run, work / "composed", dur, record=False)
    # the floor again at the end: the machine is shared, so bracket the loop runs with it and
    # take the ratios against the mean of the two
    attempt("bare_after", ping_loop, work / "ping_critical_after", dur, "critical")
    rtf = lambda key: (out.get(key) or {}).get("real_time_factor")
    b0, b1 = rtf("bare"), rtf("bare_after")
    vals = [b for b in (b0, b1) if b]
    bare = sum(vals) / len(vals) if vals else None
    out["bare_mean_real_time_factor"] = bare
    if len(vals) == 2:
        out["bare_spread"] = abs(b0 - b1) / bare
    out["notes"].append("ratio_to_bare: against the mean of the bare ping loop run first and last (bare, "
                        "bare_after); bare_spread = |first - last| / mean, a measure of how much the machine's "
                        "load changed meanwhile")
    br = rtf("bare_recorder")
    for k in ("ros", "ros_processes", "ros_no_recorder", "composed", "bare_full", "bare_recorder"):
        r = rtf(k)
        if r and bare:
            out[k]["ratio_to_bare"] = r / bare
        # what our code costs beyond the transport and a recorder: the recorded runs against the bare recorded loop
        if r and br and k in ("ros", "ros_processes"):
            out[k]["ratio_to_bare_recorder"] = r / br
    return out


def _executor_name() -> str:
    from ..nodes.common import make_executor
    try:
        ex = make_executor()
        name = type(ex).__name__
        ex.shutdown()
        return name
    except Exception as exc:  # pragma: no cover
        return f"unknown ({exc})"


# -------------------------------------------------------------------------------------------------
# realtime

def _period_stats(arrivals, nominal_s: float) -> dict:
    w = np.asarray([a[0] for a in arrivals], float)
    if w.size < 3:
        return {"periods": int(max(w.size - 1, 0))}
    p = np.diff(w) * 1e3
    nom = nominal_s * 1e3
    err = np.abs(p - nom)
    return {"periods": int(p.size), "period_p50_ms": float(np.median(p)), "period_p99_ms": float(np.percentile(p, 99)),
            "period_max_ms": float(p.max()), "error_p50_ms": float(np.median(err)),
            "error_p99_ms": float(np.percentile(err, 99)), "error_max_ms": float(err.max()),
            "missed": int((p > 1.5 * nom).sum())}


def _timer_procs(work: Path, duration: float, rates, start) -> list:
    """Bare steady timers on the nodes' executor, one process per rate (as the two controllers), for
    ``duration`` s or until stopped (they write their marks then too); ``start``: see :func:`_domain`."""
    return [start(f"timers_{r:g}", _py("vtolft_ros.bench.pingloop") + [
        "timers", "--duration", str(duration), "--rate", str(r), "--result", str(work / f"timers_{r:g}.json"),
        "--timeout", str(duration + 60.0)]) for r in rates]


def _timer_figures(work: Path, rates, window=None) -> dict:
    """The period figures per rate of the marks :func:`_timer_procs` wrote (those in ``window`` = (lo, hi)
    perf_counter s, if given)."""
    out = {}
    for r in rates:
        marks = _result(work / f"timers_{r:g}.json").get(f"{float(r):g}", [])
        if window is not None:
            marks = [w for w in marks if window[0] <= w <= window[1]]
        out[f"{float(r):g}"] = _period_stats([(w, 0.0) for w in marks], 1.0 / r)
    return out


def bare_timers(work: Path, duration: float, rates) -> dict:
    """Periods of bare steady timers on the nodes' executor, one process per rate (as the two
    controllers), run together."""
    with _domain(work) as (_domain_id, start):
        for p in _timer_procs(work, duration, rates, start):
            if not _wait_exit(p, 60.0 + duration):
                raise RunError(f"bare timers did not finish: {p.tail()}")
    return _timer_figures(work, rates)


def realtime_run(work: Path, duration: float, env_extra: dict | None = None, timers_s: float = 3.0,
                 beside: bool = False) -> dict:
    """``vtolft run hover --mode realtime --duration D`` (``env_extra`` set in the nodes' environment), then
    bare timers for ``timers_s`` s; ``beside``: bare timers during the run too, in a domain of their own. The
    figures: :func:`bench_realtime`'s notes."""
    from ..analysis.rundata import load_run
    from ..core.scenario import load_scenario
    sc = load_scenario(REALTIME_SCENARIO)
    obs_file = work / "realtime_arrivals.json"
    rates = (sc.params.position.rate_hz, sc.params.attitude.rate_hz)
    with _domain(work) as (domain, start), environ_restored(env_extra or {}), ExitStack() as stack:
        _observer("rt_observer", [f"{NS}/attitude_setpoint:geometry_msgs/msg/QuaternionStamped",
                                  f"{NS}/rotor_thrust_cmd:sensor_msgs/msg/JointState",
                                  f"{NS}/odometry:nav_msgs/msg/Odometry"], obs_file, domain, start)
        if beside:
            _timer_procs(work / "beside", duration + 60.0, rates, stack.enter_context(_domain(work / "beside"))[1])
        os.environ.update(env_extra or {})
        summary = Run(sc, sc.controller, "realtime", work / "run", duration=duration, progress=False,
                      domain_id=domain).execute()
    diags = load_run(Path(summary["bag"])).diagnostics
    arr = _result(obs_file)
    odo = arr.get(f"{NS}/odometry") or []
    lo, hi = (odo[0][0], odo[-1][0]) if odo else (-1e18, 1e18)
    near = _timer_figures(work / "beside", rates, window=(lo, hi)) if beside else {}
    floor = bare_timers(work / "timers", timers_s, rates) if timers_s else {}
    out = {"scenario": REALTIME_SCENARIO, "duration_s": duration, "env": dict(env_extra or {}),
           "end_reason": summary.get("end_reason"), "loops": {}}
    for key, diag_name, topic, rate in (("position_120hz", "vtolft/position_controller", "attitude_setpoint",
                                         sc.params.position.rate_hz),
                                        ("attitude_200hz", "vtolft/attitude_controller", "rotor_thrust_cmd",
                                         sc.params.attitude.rate_hz)):
        nominal = 1.0 / rate
        d = diags.get(diag_name, {})

        def f(k):
            with suppress(KeyError, TypeError, ValueError):
                return float(d[k])
            return None
        ctl = {"error_p50_ms": f("run_error_p50_ms"), "error_p99_ms": f("run_error_p99_ms"),
               "error_max_ms": f("run_error_max_ms"), "missed": f("run_missed_periods"), "periods": f("run_periods"),
               "window_error_p99_ms": f("error_p99_ms"), "window_periods": f("periods"),
               "gc_slack_collections": f("gc_slack_collections"), "gc_slack_pause_max_ms": f("gc_slack_pause_max_ms"),
               "gc_auto_pauses": f("gc_auto_pauses"), "gc_auto_pause_max_ms": f("gc_auto_pause_max_ms"),
               "sched_fifo": d.get("sched_sched_fifo")}
        seen = [a for a in arr.get(f"{NS}/{topic}") or [] if lo <= a[0] <= hi]
        out["loops"][key] = {"nominal_ms": nominal * 1e3, "controller_diagnostics": ctl,
                             "subscriber_arrivals": _period_stats(seen, nominal),
                             "bare_timer": floor.get(f"{float(rate):g}", {}),
                             "bare_timer_beside": near.get(f"{float(rate):g}", {})}
    return out


def bench_realtime(work: Path, quick: bool) -> dict:
    """Realtime hover: 5 s (quick); the full bench adds 60 s, and two 5 s A/B runs in the same bench:
    Python's own collection thresholds instead of collection in the slack (VTOLFT_RT_GC=auto), and
    the optional SCHED_FIFO (VTOLFT_RT_PRIORITY=10; reported, never required)."""
    out = {"runs": {}, "notes": [
        "controller_diagnostics: the controllers' own timer periods over the whole run (the run_* fields of their "
        "last /diagnostics: exact max and missed counts, p50/p99 from a fixed histogram to 5 us); "
        "subscriber_arrivals: arrival periods of their outputs at a subscriber process, counted from its first "
        "odometry to its last; bare_timer: steady timers at the same rates, one process per rate, same executor, "
        "run just after the loop (the floor of this machine now); bare_timer_beside: the same timers running "
        "during the loop, counted over the same window as the subscriber (the machine as loaded by the run, "
        "without the loops' own work and callbacks); missed = periods > 1.5 x nominal"]}

    def attempt(key, *a, **kw):
        _attempt(out["runs"], key, realtime_run, *a, **kw)
    attempt("5s", work / "rt5", 5.0, timers_s=3.0 if quick else 5.0, beside=True)
    if not quick:
        attempt("60s", work / "rt60", 60.0, timers_s=10.0, beside=True)
        attempt("5s_gc_auto", work / "rt5_gc_auto", 5.0, {"VTOLFT_RT_GC": "auto"}, timers_s=0)
        attempt("5s_sched_fifo", work / "rt5_fifo", 5.0, {"VTOLFT_RT_PRIORITY": "10"}, timers_s=0)
    return out


# -------------------------------------------------------------------------------------------------
# recorder throughput

def bench_recorder(work: Path, quick: bool) -> dict:
    from . import flood
    rates = [1000, 2000, 4000, 8000] if quick else [1000, 2000, 4000, 8000, 12000, 16000, 24000]
    secs = 1.0 if quick else 2.0
    steps = [(r, int(r * secs)) for r in rates]
    tops = flood.topics("/bench", len(steps))
    bag = work / "recorder_bag"
    with _domain(work) as (domain, start):
        rec = _recorder(domain, start, write_recorder_params(work / "recorder.yaml", bag, topics=tops,
                                                             use_sim_time=False), stop_timeout=30.0)
        cmd = _py("vtolft_ros.bench.flood") + ["--prefix", "/bench", "--result", str(work / "flood.json")]
        fl = start("flood", cmd + [x for r, c in steps for x in ("--step", f"{r}:{c}")])
        if not _wait_exit(fl, 60.0 + sum(c / r + 1.0 for r, c in steps)):
            raise RunError(f"flood publisher did not finish: {fl.tail()}")
        pub = _result(work / "flood.json")
        if not pub.get("steps"):
            raise RunError(f"flood publisher failed: {fl.tail()}")
        # let the recorder drain: wait until the bag stops growing for 1.5 s (its flush interval is 0.5 s)
        last, since = -1, time.monotonic()
        end = time.monotonic() + 30.0
        while time.monotonic() < end:
            size = sum(f.stat().st_size for f in bag.glob("*") if f.is_file()) if bag.exists() else 0
            if size != last:
                last, since = size, time.monotonic()
            elif time.monotonic() - since > 1.5:
                break
            time.sleep(0.1)
        rec.stop(signal.SIGINT, 30.0)
    counts = _bag_counts(bag)
    out = {"seconds_per_step": secs, "steps": [], "highest_lossless_rate": None}
    for i, s in enumerate(pub["steps"]):
        recorded = sum(counts.get(f"/bench/s{i}/{k}", 0) for k, _ in flood.KINDS)
        sustained = s["rate_achieved"] is not None and s["rate_achieved"] >= 0.9 * s["rate_target"]
        lossless = recorded == s["published"] and s["errors"] == 0
        out["steps"].append({**s, "recorded": recorded, "lost": s["published"] - recorded, "lossless": lossless,
                             "publisher_sustained": sustained})
        if lossless and sustained:
            out["highest_lossless_rate"] = s["rate_target"]
    return out


# -------------------------------------------------------------------------------------------------
# profile a lockstep run (not part of the default bench: --only profile)

class _WrappedRun(Run):
    """vtolft run with some executables under a bench wrapper: ``wrap`` {name: (wrapper module, its output file)}
    starts ``python -m WRAPPER OUT MODULE --ros-args ...`` (:mod:`.cpuprofile`, :mod:`.rttrace`)."""

    def __init__(self, *a, wrap: dict, **kw):
        super().__init__(*a, **kw)
        self.wrap = wrap

    def command(self, name):
        if name not in self.wrap:
            return super().command(name)
        module, out = self.wrap[name]
        return _py(module) + [str(out), MODULES[name]]


def bench_profile(work: Path, quick: bool) -> dict:
    import pstats
    from ..core.scenario import load_scenario
    sc = load_scenario(LOCKSTEP_SCENARIO)
    dur = 5.0 if quick else 20.0
    prof = work / "profile"
    prof.mkdir(parents=True, exist_ok=True)
    summary = _WrappedRun(sc, sc.controller, "lockstep", work / "profiled_run", duration=dur,  # every process
                          wrap={n: ("vtolft_ros.bench.cpuprofile", prof / f"{n}.prof") for n in MODULES}).execute()
    out = {"scenario": LOCKSTEP_SCENARIO, "duration_s": dur, "profile_dir": str(prof),
           "real_time_factor_under_cprofile": summary.get("real_time_factor"), "processes": {}}
    for name in (*NODES, "recorder"):
        f = prof / f"{name}.prof"
        if not f.is_file():
            out["processes"][name] = {"error": "no profile written"}
            continue
        st = pstats.Stats(str(f))
        total = st.total_tt
        rows = sorted(((tt, ct, nc, f"{Path(file).name}:{line}({fn})")
                       for (file, line, fn), (_cc, nc, tt, ct, _callers) in st.stats.items()), reverse=True)
        out["processes"][name] = {"total_s": total, "top_tottime": [
            {"function": r[3], "tottime_s": r[0], "cumtime_s": r[1], "calls": r[2],
             "share": r[0] / total if total else None}
            for r in rows[:15]]}      # the 15 largest self times
    return out


# -------------------------------------------------------------------------------------------------
# where a realtime loop's late ticks come from (not part of the default bench: --only rtcauses)

def bench_rtcauses(work: Path, quick: bool) -> dict:
    """A realtime hover with both controllers traced: every late tick (> 1 ms) given its cause."""
    from ..core.scenario import load_scenario
    from .rttrace import attribute
    sc = load_scenario(REALTIME_SCENARIO)
    dur = 10.0 if quick else 30.0
    tdir = work / "trace"
    tdir.mkdir(parents=True, exist_ok=True)
    summary = _WrappedRun(sc, sc.controller, "realtime", work / "run", duration=dur, wrap={
        n: ("vtolft_ros.bench.rttrace", tdir / f"{n}.json") for n in ("position_controller", "attitude_controller")}
    ).execute()
    out = {"scenario": REALTIME_SCENARIO, "duration_s": dur, "end_reason": summary.get("end_reason"), "loops": {}}
    for name, rate in (("position_controller", sc.params.position.rate_hz),
                       ("attitude_controller", sc.params.attitude.rate_hz)):
        f = tdir / f"{name}.json"
        if not f.is_file():
            out["loops"][name] = {"error": "no trace written"}
            continue
        out["loops"][name] = attribute(json.loads(f.read_text()), 1.0 / rate)
    return out
