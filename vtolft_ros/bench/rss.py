# SPDX-License-Identifier: Apache-2.0
"""Resident memory of a command's process tree over time (a soak test of a long run).

``python -m vtolft_ros.bench.rss --out rss.json --interval 10 -- vtolft run hover --mode realtime --duration 600``

Samples VmRSS of the command and every descendant every ``interval`` s and writes, per process (named by
its command line), the samples and the growth from the first sample after ``settle`` s to the last one,
also split into anonymous memory (the heaps), file pages and shared memory (``parts``). Where the growth
comes from inside a process: :mod:`vtolft_ros.memtrace`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from ..memtrace import process_name, rss_figures
from .cpu import process_tree


def rss_parts(pid: int):
    """(VmRSS, RssAnon, RssFile, RssShmem) in kB, or None if the process is gone."""
    f = rss_figures(pid)
    return [f.get(k) for k in ("rss_kb", "anon_kb", "file_kb", "shmem_kb")] if "rss_kb" in f else None


def growth(samples: dict, settle: float) -> dict:
    """{process: {first_kb, last_kb, growth_kb, span_s}} from samples {process: [[t, kb], ...]}, from
    ``settle`` s to the last sample at which every process was alive (the loop proper: the
    orchestrator's analysis after the run is not counted)."""
    out = {}
    ends = [s[-1][0] for s in samples.values() if len(s) >= 3]     # (a process seen once: the exec of the command)
    loop_end = min(ends) if ends else 0.0
    for proc, s in samples.items():
        s = [x for x in s if settle <= x[0] <= loop_end]
        if len(s) >= 2:
            out[proc] = {"first_kb": s[0][1], "last_kb": s[-1][1], "growth_kb": s[-1][1] - s[0][1],
                         "max_kb": max(x[1] for x in s), "span_s": round(s[-1][0] - s[0][0], 1)}
    return out


def growth_parts(parts: dict, samples: dict, settle: float) -> dict:
    """{process: {anon_kb, file_kb, shmem_kb}}: the growth of each part of the RSS over the span of
    :func:`growth`."""
    spans = growth(samples, settle)
    out = {}
    for proc, g in spans.items():
        rows = [r for r in parts.get(proc, []) if r[0] >= settle and None not in r]
        end = rows[0][0] + g["span_s"] if rows else 0
        rows = [r for r in rows if r[0] <= end + 1e-6]
        if len(rows) >= 2:
            out[proc] = {k: rows[-1][i] - rows[0][i] for i, k in enumerate(("anon_kb", "file_kb", "shmem_kb"), 1)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--interval", type=float, default=10.0)
    ap.add_argument("--settle", type=float, default=30.0, help="s after the start before the growth is counted")
    ap.add_argument("cmd", nargs=argparse.REMAINDER)
    a = ap.parse_args(argv)
    cmd = a.cmd[1:] if a.cmd and a.cmd[0] == "--" else a.cmd
    t0 = time.monotonic()
    p = subprocess.Popen(cmd)
    samples: dict = {}
    parts: dict = {}
    try:
        while p.poll() is None:
            t = time.monotonic() - t0
            for pid in process_tree(p.pid):
                kb = rss_parts(pid)
                if kb is not None:
                    key = f"{process_name(pid)}[{pid}]"
                    samples.setdefault(key, []).append([round(t, 1), kb[0]])
                    parts.setdefault(key, []).append([round(t, 1)] + kb[1:])
            Path(a.out).write_text(json.dumps({"cmd": cmd, "samples": samples, "parts": parts,
                                               "growth": growth(samples, a.settle)}, indent=1))
            end = time.monotonic() + a.interval
            while p.poll() is None and time.monotonic() < end:
                time.sleep(0.2)
    finally:
        if p.poll() is None:
            p.terminate()
        rc = p.wait()
    doc = {"cmd": cmd, "exit_status": rc, "samples": samples, "parts": parts, "growth": growth(samples, a.settle),
           "growth_parts": growth_parts(parts, samples, a.settle)}
    Path(a.out).write_text(json.dumps(doc, indent=1))
    for proc, g in doc["growth"].items():
        p = doc["growth_parts"].get(proc)
        split = (f"; anon {p['anon_kb']:+d}, file {p['file_kb']:+d}, shmem {p['shmem_kb']:+d} kB" if p else "")
        print(f"{proc}: {g['first_kb']} -> {g['last_kb']} kB ({g['growth_kb']:+d} kB over {g['span_s']} s{split})",
              file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
