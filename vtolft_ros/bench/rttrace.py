# SPDX-License-Identifier: Apache-2.0
"""Run a node module with its callbacks, publishes and garbage collections timed: ``python -m
vtolft_ros.bench.rttrace OUT.json MODULE [args...]``.

Every ``create_timer`` / ``create_subscription`` callback and every publish records its start, end
(``time.perf_counter``) and CPU time, ``gc.callbacks`` every collection pause; the records go to OUT.json
at exit, and :func:`attribute` names the cause of each late loop tick. Measured inside the process, so a
delay from a collection or the process's own callbacks is told apart from one outside it.
"""

from __future__ import annotations

import bisect
import gc
import json
import sys
import time

from .cpuprofile import run_as_main


def _install(rec: dict):
    import rclpy.node as rn
    import rclpy.publisher as rp
    clock, cpu = time.perf_counter, time.thread_time
    calls = rec["calls"]

    def wrap(tag, cb):
        def traced(*a, **kw):
            t0, c0 = clock(), cpu()
            try:
                return cb(*a, **kw)
            finally:
                calls.append((tag, t0, clock(), cpu() - c0))
        return traced

    orig_timer, orig_sub = rn.Node.create_timer, rn.Node.create_subscription

    def create_timer(self, period, callback, *a, **kw):
        name = getattr(callback, "__name__", "timer")
        tag = f"timer:{name}" if name == "on_timer" else f"other_timer:{name}"
        return orig_timer(self, period, wrap(tag, callback), *a, **kw)

    def create_subscription(self, msg_type, topic, callback, *a, **kw):
        return orig_sub(self, msg_type, topic, wrap(f"sub:{topic}", callback), *a, **kw)
    rn.Node.create_timer, rn.Node.create_subscription = create_timer, create_subscription

    # every publish timed too (nested in the callback that made it: what a long tick spent its time on)
    orig_pub = rp.Publisher.publish

    def publish(self, msg):
        t0, c0 = clock(), cpu()
        try:
            return orig_pub(self, msg)
        finally:
            calls.append((f"pub:{self.topic_name}", t0, clock(), cpu() - c0))
    rp.Publisher.publish = publish

    st = {"t0": None}

    def on_gc(phase, info):
        if phase == "start":
            st["t0"], st["c0"] = clock(), cpu()
        elif st["t0"] is not None:
            rec["gc"].append((info.get("generation"), st["t0"], clock(), info.get("collected"), cpu() - st["c0"]))
            st["t0"] = None
    gc.callbacks.append(on_gc)


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    out, module = sys.argv[1], sys.argv[2]
    rec = {"module": module, "calls": [], "gc": []}
    _install(rec)
    try:
        return run_as_main(module, sys.argv[3:])
    finally:
        with open(out, "w") as f:
            json.dump(rec, f)


def attribute(rec: dict, nominal_s: float, late_ms: float = 1.0) -> dict:
    """Late ticks of the ``timer:on_timer`` loop (starting more than ``late_ms`` after the previous
    start + nominal), each given the cause that took most of its delay [due, start]: ``gc (generation
    g)`` (a collection pause), ``own tick overran`` (the previous tick still running), ``callback
    <tag>`` (another of the process's callbacks), or ``outside the process`` when the process's own
    work covers less than half of the delay (it was not running: the OS scheduler, DDS threads,
    other processes)."""
    calls = [c[:3] for c in rec["calls"]]
    ticks = [(a, b) for tag, a, b in calls if tag == "timer:on_timer"]
    busy = sorted([(a, b, f"callback {tag}") for tag, a, b in calls if tag != "timer:on_timer"
                   and not tag.startswith("pub:")] +
                  [(a, b, f"gc (generation {g[0]})") for g in rec["gc"] for a, b in [g[1:3]]] +
                  [(a, b, "own tick overran") for a, b in ticks])
    starts = [x[0] for x in busy]
    causes: dict = {}
    worst = []
    for i in range(1, len(ticks)):
        due = ticks[i - 1][0] + nominal_s
        start = ticks[i][0]
        delay = start - due
        if delay * 1e3 <= late_ms:
            continue
        share: dict = {}
        k = max(0, bisect.bisect_left(starts, due - 0.5) - 1)
        for a, b, tag in busy[k:]:
            if a >= start:
                break
            if a == ticks[i][0]:
                continue
            ov = min(b, start) - max(a, due)
            if ov > 0:
                # gc runs inside a callback: charge its time to gc, not to the callback around it
                share[tag] = share.get(tag, 0.0) + ov
        gc_t = sum(v for t, v in share.items() if t.startswith("gc"))
        for t in list(share):
            if not t.startswith("gc"):
                share[t] = max(0.0, share[t] - gc_t)
        own = min(delay, sum(share.values()))
        cause = max(share, key=share.get) if own >= 0.5 * delay and share else "outside the process"
        c = causes.setdefault(cause, {"ticks": 0, "delay_ms_total": 0.0, "delay_ms_max": 0.0})
        c["ticks"] += 1
        c["delay_ms_total"] += delay * 1e3
        c["delay_ms_max"] = max(c["delay_ms_max"], delay * 1e3)
        worst.append((delay * 1e3, cause, start - ticks[0][0]))
    worst.sort(reverse=True)
    durs: dict = {}
    for tag, a, b in calls:
        durs.setdefault(tag, []).append(b - a)
    # the longest ticks: their wall and CPU time and the publishes inside them
    full = [c for c in rec["calls"] if c[0] == "timer:on_timer"]
    pubs = sorted((c for c in rec["calls"] if c[0].startswith("pub:")), key=lambda c: c[1])
    pstarts = [c[1] for c in pubs]
    longest = []
    t_first = ticks[0][0] if ticks else 0.0
    for c in sorted(full, key=lambda c: c[2] - c[1], reverse=True)[:5]:
        lo, hi = bisect.bisect_left(pstarts, c[1]), bisect.bisect_right(pstarts, c[2])
        longest.append({"at_s": round(c[1] - t_first, 3), "wall_ms": round((c[2] - c[1]) * 1e3, 3),
                        "cpu_ms": round(c[3] * 1e3, 3) if len(c) > 3 else None,
                        "publishes": [(p[0][4:], round((p[2] - p[1]) * 1e3, 3)) for p in pubs[lo:hi]]})
    gcs = rec["gc"]
    by_gen: dict = {}
    for g in gcs:
        d = by_gen.setdefault(str(g[0]), {"pauses": 0, "wall_ms_max": 0.0, "cpu_ms_max": 0.0, "cpu_ms_total": 0.0})
        d["pauses"] += 1
        d["wall_ms_max"] = max(d["wall_ms_max"], (g[2] - g[1]) * 1e3)
        if len(g) > 4:
            d["cpu_ms_max"] = max(d["cpu_ms_max"], g[4] * 1e3)
            d["cpu_ms_total"] += g[4] * 1e3
    return {"gc_by_generation": by_gen, "ticks": len(ticks), "late_ticks": sum(c["ticks"] for c in causes.values()),
            "late_ms": late_ms, "by_cause": causes,
            "worst": [{"delay_ms": round(d, 3), "cause": c, "at_s": round(t, 3)} for d, c, t in worst[:8]],
            "gc_pauses": len(gcs), "gc_pause_max_ms": max(((g[2] - g[1]) * 1e3 for g in gcs), default=0.0),
            "longest_ticks": longest, "callbacks": {tag: {"calls": len(d), "mean_us": sum(d) / len(d) * 1e6,
                                                          "max_ms": max(d) * 1e3} for tag, d in durs.items()}}


if __name__ == "__main__":
    sys.exit(main())
