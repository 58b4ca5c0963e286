# SPDX-License-Identifier: Apache-2.0
"""CPU time of the bench's child processes over a wall window (Linux /proc; elsewhere: nothing).

A background thread samples, every ``interval`` s, the user+system CPU time of this process and
of all its descendants and the machine's busy CPU time (/proc/stat). :meth:`CpuSampler.window`
interpolates them at two ``time.perf_counter()`` instants (CLOCK_MONOTONIC, the same clock in
every process on Linux), so a loop's CPU cost per sim second can be read off even though the
window's ends are measured in another process.
"""

from __future__ import annotations

import os
import threading
import time
from bisect import bisect_left
from contextlib import suppress
from pathlib import Path

_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def process_tree(pid: int) -> list:
    """``pid`` and all its descendants (children of any of its threads), parents first."""
    seen, todo = [], [pid]
    while todo:
        p = todo.pop()
        seen.append(p)
        with suppress(OSError):
            for task in Path(f"/proc/{p}/task").iterdir():
                with suppress(OSError):
                    todo += [int(x) for x in (task / "children").read_text().split()]
    return seen


def _cpu_s(pid: int):
    try:
        s = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    f = s[s.rindex(")") + 2:].split()
    return (int(f[11]) + int(f[12])) / _TCK          # utime + stime


def _machine():
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError):
        return None
    total = sum(f[:8])
    idle = f[3] + (f[4] if len(f) > 4 else 0)
    return (total - idle) / _TCK


def label(pid: int) -> str | None:
    """A short role name from the command line (node, pingloop role, recorder, ...); None if unknown
    (the process is gone or a zombie)."""
    argv = []
    with suppress(OSError):
        argv = [a.decode(errors="replace") for a in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") if a]
    if not argv:
        return None
    if pid == os.getpid():
        return "bench (orchestrator)"
    # by the program (the executable or ``-m`` module), not by words in the arguments: a node's
    # ``recorder_pid:=`` or a ping role's ``--recorder`` once made them count as the recorder
    if "vtolft_ros.bench.pingloop" in argv[:3]:
        i = argv.index("vtolft_ros.bench.pingloop")
        return f"ping_{argv[i + 1]}" if i + 1 < len(argv) else "pingloop"
    if "vtolft_ros.bench.flood" in argv[:3]:
        return "flood"
    from ..orchestrate import MODULES
    for name, module in MODULES.items():
        if module in argv[:3] or any(os.path.basename(a) == name for a in argv[:2]):
            return name
    return os.path.basename(argv[0])


class CpuSampler:
    def __init__(self, interval: float = 0.05):
        self.interval = interval
        self.samples = []        # (t, {pid: cpu_s}, machine_busy_s)
        self.labels = {}
        self._stop = threading.Event()
        self._thread = None
        self.available = Path("/proc/self/stat").exists()

    def __enter__(self):
        if self.available:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        return False

    def _run(self):
        while not self._stop.is_set():
            t = time.perf_counter()
            cpu = {}
            for p in process_tree(os.getpid()):
                c = _cpu_s(p)
                if c is not None:
                    cpu[p] = c
                    # every time: a child seen between fork and exec still shows its parent's command line
                    name = label(p)
                    if name is not None:
                        self.labels[p] = name
            self.samples.append((t, cpu, _machine()))
            self._stop.wait(self.interval)

    def window(self, t0: float, t1: float, sim_s: float | None = None) -> dict:
        """CPU seconds per process (by role) between perf_counter instants t0 < t1.

        A process first seen after the sampling began started then (its CPU before t counts as 0
        if t is earlier); after its last sample (it exited) its CPU stays at the last value.
        """
        s = self.samples
        if not self.available or len(s) < 2 or t1 <= t0 or t0 < s[0][0] or t1 > s[-1][0]:
            return {"available": False}
        series = {}
        for t, cpu, _m in s:
            for p, c in cpu.items():
                series.setdefault(p, []).append((t, c))
        start = s[0][0]

        def value(ser, t):
            if t <= ser[0][0]:
                return ser[0][1] if ser[0][0] <= start else 0.0
            if t >= ser[-1][0]:
                return ser[-1][1]
            i = bisect_left([x[0] for x in ser], t)
            (ta, a), (tb, b) = ser[i - 1], ser[i]
            return a + (b - a) * (t - ta) / (tb - ta) if tb > ta else b
        per = {}
        for p, ser in series.items():
            name = self.labels.get(p, f"pid {p}")
            per[name] = per.get(name, 0.0) + max(value(ser, t1) - value(ser, t0), 0.0)
        per = {k: v for k, v in per.items() if v > 0}
        machine = [(t, m) for t, _c, m in s if m is not None]
        m_d = value(machine, t1) - value(machine, t0) if len(machine) >= 2 else None
        wall = t1 - t0
        ours = sum(per.values())
        ncpu = os.cpu_count() or 1
        out = {"available": True, "wall_s": wall, "cpu_s": {k: round(v, 4) for k, v in sorted(per.items())},
               "ours_cpu_s": ours, "ours_cores": ours / wall,
               "machine_busy_cores": m_d / wall if m_d is not None else None,
               "others_cores": max(m_d - ours, 0.0) / wall if m_d is not None else None, "cpu_count": ncpu,
               "resolution_s": 1.0 / _TCK}
        if sim_s:
            out["ours_cpu_ms_per_sim_s"] = 1e3 * ours / sim_s
            out["cpu_ms_per_sim_s"] = {k: round(1e3 * v / sim_s, 2) for k, v in sorted(per.items())}
        return out
