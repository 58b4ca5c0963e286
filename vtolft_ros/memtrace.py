# SPDX-License-Identifier: Apache-2.0
"""Where a long run's memory goes: a probe every vtolft process starts when ``VTOLFT_MEMTRACE`` is set.

``VTOLFT_MEMTRACE=DIR vtolft run ...``: every process of the run (the variable is inherited) writes, every
``VTOLFT_MEMTRACE_INTERVAL`` s (30), one JSON line to ``DIR/<process>-<pid>.jsonl``: ``rss_kb`` and its parts
``anon_kb`` (the heap) / ``file_kb`` (code and mapped files touched) / ``shmem_kb`` (the middleware's shared
memory), glibc's ``heap_in_use_kb`` / ``heap_free_kb`` / ``heap_mmap_kb`` (``mallinfo2``, all arenas),
``py_blocks``, and ``py_traced_kb`` with a ``tracemalloc`` snapshot (``DIR/<process>-<pid>-<n>.snap``, named
in the line; tracing starts ``VTOLFT_MEMTRACE_START`` s (45) after the process, so it holds the growth
itself). ``VTOLFT_MEMTRACE_TRIM=1`` adds ``rss_after_trim_kb``, after ``malloc_trim(0)`` (fragmentation is
given back, a leak is not); ``VTOLFT_MEMTRACE_TRACE=recorder,vtolft`` traces only the processes named
(``none``: none; the others write their lines without the traced figure and snapshots).

``python -m vtolft_ros.memtrace DIR [--since 60]`` prints, per process, the growth of each figure from the
first sample at or after ``--since`` s to the last one, and the Python allocations that grew most between
those snapshots, by traceback (``VTOLFT_MEMTRACE_FRAMES`` frames, 6). tracemalloc slows every allocation
~2x: use the probe to find a growth, not to time (docs/performance.md). Nothing happens without the variable.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import json
import os
import sys
import threading
import time
from contextlib import suppress
from pathlib import Path

ENV = "VTOLFT_MEMTRACE"


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


_LIBC: ctypes.CDLL | None = None
with suppress(OSError):
    _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")


def heap_figures() -> dict:
    """glibc's allocator, all arenas (kB): in use, free but kept, mmapped; {} without mallinfo2 (glibc < 2.33)."""
    fn = getattr(_LIBC, "mallinfo2", None)
    if fn is None:
        return {}
    fn.restype = _Mallinfo2
    m = fn()
    return {"heap_in_use_kb": m.uordblks // 1024, "heap_free_kb": m.fordblks // 1024,
            "heap_mmap_kb": m.hblkhd // 1024, "heap_arena_kb": m.arena // 1024}


def malloc_trim() -> bool:
    fn = getattr(_LIBC, "malloc_trim", None)
    return fn is not None and bool(fn(ctypes.c_size_t(0)))


#: glibc ``mallopt`` parameter number of M_MMAP_THRESHOLD (malloc.h)
_M_MMAP_THRESHOLD = -3


def fixed_mmap_threshold(nbytes: int = 128 * 1024) -> bool:
    """Serve every ``malloc`` of ``nbytes`` or more by a mapping of its own, unmapped on ``free`` (glibc).

    Setting the threshold turns off glibc's dynamic one, which rises to the largest block freed, after
    which the heap keeps the largest set of such blocks ever live (the recorder's MCAP chunks: RSS steps
    of ~0.4 MB; docs/performance.md). Returns False where there is no glibc ``mallopt``.
    """
    fn = getattr(_LIBC, "mallopt", None)
    return fn is not None and bool(fn(ctypes.c_int(_M_MMAP_THRESHOLD), ctypes.c_int(int(nbytes))))


def rss_figures(pid="self") -> dict:
    """VmRSS and its anonymous / file / shmem parts (kB) from /proc/PID/status; {} if it is gone."""
    keys = {"VmRSS:": "rss_kb", "RssAnon:": "anon_kb", "RssFile:": "file_kb", "RssShmem:": "shmem_kb"}
    out = {}
    with suppress(OSError):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            k = line.split(None, 1)[0] if line else ""
            if k in keys:
                out[keys[k]] = int(line.split()[1])
        return out
    return {}


def process_name(pid="self") -> str:
    """The program of process ``pid``: the node's executable (``python3 .../lib/vtolft_ros/plant_simulator``), or
    the module of ``python -m`` (its last part); for another process that is gone, its pid."""
    words = list(sys.argv) if pid == "self" else []
    with suppress(OSError):
        words = [w.decode(errors="replace") for w in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") if w]
    if len(words) > 1 and Path(words[0]).name.startswith("python") and not words[1].startswith("-"):
        words = words[1:]
    for i, w in enumerate(words):
        if w == "-m" and i + 1 < len(words):
            return words[i + 1].rsplit(".", 1)[-1]
    return Path(words[0]).name if words else ("python" if pid == "self" else str(pid))


class Probe:
    def __init__(self, out: Path, interval: float, frames: int, trim: bool, start_after: float, trace: bool = True):
        import tracemalloc
        self.tm = tracemalloc if trace else None
        self.out = out
        self.interval = interval
        self.trim = trim
        self.frames = frames
        self.start_after = start_after
        self.t0 = time.monotonic()
        self.stem = f"{process_name()}-{os.getpid()}"
        out.mkdir(parents=True, exist_ok=True)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="vtolft-memtrace", daemon=True)

    def sample(self):
        t = round(time.monotonic() - self.t0, 1)
        row = {"t": t, "pid": os.getpid(), "threads": threading.active_count(), **rss_figures(), **heap_figures()}
        row["py_blocks"] = sys.getallocatedblocks()
        self.n = getattr(self, "n", 0) + 1
        if self.tm is not None:
            cur, _peak = self.tm.get_traced_memory()
            row["py_traced_kb"] = cur // 1024
            snap = self.out / f"{self.stem}-{self.n:05d}.snap"
            row["snap"] = snap.name
            self.tm.take_snapshot().dump(str(snap))
        if self.trim:
            malloc_trim()
            row["rss_after_trim_kb"] = rss_figures().get("rss_kb")
        with open(self.out / f"{self.stem}.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")

    def _run(self):
        # tracing starts late: the snapshots then hold only what was allocated after start-up and is
        # still alive (the growth itself), and stay small and quick to take
        if self._stop.wait(self.start_after):
            return
        if self.tm is not None and not self.tm.is_tracing():
            self.tm.start(self.frames)
        self.sample()
        while not self._stop.wait(self.interval):
            try:
                self.sample()
            except Exception as exc:  # a probe must never take its process down
                print(f"[vtolft memtrace] {exc}", file=sys.stderr, flush=True)
                return


def start_from_env(env=None):
    """Start the probe if ``VTOLFT_MEMTRACE`` names a directory (called on import of vtolft_ros)."""
    env = os.environ if env is None else env
    d = env.get(ENV)
    if not d:
        return None
    traced = env.get("VTOLFT_MEMTRACE_TRACE")
    trace = traced is None or process_name() in {w.strip() for w in traced.split(",")}
    try:
        probe = Probe(Path(d), float(env.get("VTOLFT_MEMTRACE_INTERVAL", "30")),
                      int(env.get("VTOLFT_MEMTRACE_FRAMES", "6")), env.get("VTOLFT_MEMTRACE_TRIM") == "1",
                      float(env.get("VTOLFT_MEMTRACE_START", "45")), trace=trace)
    except (OSError, ValueError) as exc:
        print(f"[vtolft memtrace] not started: {exc}", file=sys.stderr, flush=True)
        return None
    probe.thread.start()
    return probe


# ------------------------------------------------------------------------------------------------
# the report

def report(d: Path, since: float = 60.0, top: int = 12) -> str:
    import tracemalloc
    lines = []
    for jl in sorted(d.glob("*.jsonl")):
        rows_in = [r for r in map(json.loads, filter(str.strip, jl.read_text().splitlines())) if r["t"] >= since]
        if len(rows_in) < 2:
            continue
        a, b = rows_in[0], rows_in[-1]
        span = b["t"] - a["t"]
        lines.append(f"== {jl.stem}: {a['t']:.0f} s -> {b['t']:.0f} s ({span:.0f} s)")
        for k in ("rss_kb", "anon_kb", "file_kb", "shmem_kb", "heap_in_use_kb", "heap_free_kb", "heap_mmap_kb",
                  "py_traced_kb", "rss_after_trim_kb", "py_blocks", "threads"):
            if k in a and k in b and a[k] is not None and b[k] is not None:
                g = b[k] - a[k]
                rate = f" ({g / span:+.2f} kB/s)" if span and k.endswith("_kb") else ""
                lines.append(f"   {k:18s} {a[k]:>8} -> {b[k]:>8}  {g:+8d}{rate}")
        sa = d / a.get("snap", "")
        sb = d / b.get("snap", "")
        if sa.is_file() and sb.is_file():
            diff = tracemalloc.Snapshot.load(str(sb)).compare_to(tracemalloc.Snapshot.load(str(sa)), "traceback")
            grew = sorted((st for st in diff if st.size_diff > 0), key=lambda st: -st.size_diff)
            lines.append(f"   python allocations that grew most ({sa.name} -> {sb.name}; "
                         f"{sum(st.size_diff for st in grew) / 1024:+.1f} kB in all that grew):")
            for st in grew[:top]:
                lines.append(f"   {st.size_diff / 1024:+9.1f} kB {st.count_diff:+7d} blocks")
                lines += [f"        {fr.strip()}" for fr in st.traceback.format()[-2 * 4:]]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="growth report of a VTOLFT_MEMTRACE directory")
    ap.add_argument("dir")
    ap.add_argument("--since", type=float, default=60.0, help="s after each process started (default 60)")
    ap.add_argument("--top", type=int, default=12)
    a = ap.parse_args(argv)
    print(report(Path(a.dir), a.since, a.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
