# SPDX-License-Identifier: Apache-2.0
"""Realtime timing of the control loops: bounded period statistics, collection in the slack, pacing.

Nothing here imports rclpy (the statistics are tested in-process).

- :class:`PeriodStats` keeps the wall periods of a loop in bounded memory: a ring buffer of the last
  ``window`` periods (p50 / p99 / max / missed over that window, what ``/diagnostics`` reports) and a
  fixed histogram of the period error |period - nominal| for the whole run (streaming quantiles to
  :data:`ERR_BIN_MS` resolution, exact max and missed counts). Memory and the cost of a summary are
  independent of the run's length.
- :class:`StepTimer` adds the compute time of the control step (us).
- :class:`SlackCollector`: after start-up the heap is frozen (``gc.freeze()``) and automatic collection
  is off; a young-generation collection runs in a tick's slack (after the outputs are published, when
  the next deadline is far enough away), so a collection pause never falls inside a period.
- :class:`DeadlineSleeper`: absolute-deadline sleeps on CLOCK_MONOTONIC (libc's ``clock_nanosleep`` with
  ``TIMER_ABSTIME``), so a late wake-up never shifts the later ticks; :func:`try_realtime_scheduling`:
  optional CPU affinity / SCHED_FIFO where the OS allows (reported, never required).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import os
import time
from array import array
from contextlib import suppress

#: resolution of the whole-run error histogram (ms) and its range (ms; larger errors fall in the last bin,
#: their exact maximum is kept separately)
ERR_BIN_MS = 0.005
ERR_RANGE_MS = 100.0
#: a period longer than this multiple of the nominal one is a missed period
MISSED_FACTOR = 1.5
#: periods in the diagnostics window (about 5 s at 200 Hz)
DEFAULT_WINDOW = 1024


class PeriodStats:
    """Wall periods of a loop with nominal period ``nominal_s``, in bounded memory.

    ``window``: how many of the latest periods the windowed figures cover. The whole-run figures come
    from a fixed histogram of the error |period - nominal| (bins of :data:`ERR_BIN_MS` ms).
    """

    def __init__(self, nominal_s: float | None, window: int = DEFAULT_WINDOW):
        if window < 2:
            raise ValueError(f"window = {window}: must be >= 2 periods")
        self.nominal_s = nominal_s
        self.window = int(window)
        self._ring = array("d", bytes(8 * self.window))
        self._i = 0            # next slot of the ring
        self.count = 0         # periods in the whole run
        self.missed = 0        # whole run
        self.max_s = 0.0       # whole run
        self.max_err_s = 0.0   # whole run
        nb = int(round(ERR_RANGE_MS / ERR_BIN_MS)) + 1
        self._hist = array("q", bytes(8 * nb))
        self._inv_bin = 1e3 / ERR_BIN_MS    # s -> bin index
        self._last_bin = nb - 1
        self._missed_s = MISSED_FACTOR * nominal_s if nominal_s else math.inf

    def add(self, period_s: float):
        """One period (s). O(1), no growth."""
        self._ring[self._i] = period_s
        self._i = (self._i + 1) % self.window
        self.count += 1
        if period_s > self.max_s:
            self.max_s = period_s
        if period_s > self._missed_s:
            self.missed += 1
        if self.nominal_s:
            err = abs(period_s - self.nominal_s)
            if err > self.max_err_s:
                self.max_err_s = err
            b = int(err * self._inv_bin)
            self._hist[b if b < self._last_bin else self._last_bin] += 1

    def recent(self):
        """The windowed periods (s), oldest first (a numpy array; at most ``window`` of them)."""
        import numpy as np
        a = np.frombuffer(self._ring, dtype=np.float64)
        n = min(self.count, self.window)
        return a[:n].copy() if n < self.window else np.concatenate((a[self._i:], a[:self._i]))

    def run_error_quantile_ms(self, q: float) -> float | None:
        """Quantile ``q`` (0..1) of |period - nominal| over the whole run (ms; to ERR_BIN_MS, upper bin edge)."""
        if not self.count or not self.nominal_s:
            return None
        import numpy as np
        c = np.cumsum(np.frombuffer(self._hist, dtype=np.int64))
        k = int(np.searchsorted(c, q * c[-1], side="left"))
        return min((k + 1) * ERR_BIN_MS, self.max_err_s * 1e3)

    def summary(self) -> dict:
        """Windowed period figures (ms) and whole-run ones (``run_*``); {} before the first period."""
        if not self.count:
            return {}
        import numpy as np
        a = self.recent() * 1e3
        out = {"period_mean_ms": float(a.mean()), "period_p50_ms": float(np.percentile(a, 50)),
               "period_p99_ms": float(np.percentile(a, 99)), "period_max_ms": float(a.max()),
               "periods": int(a.size), "run_periods": self.count, "run_period_max_ms": self.max_s * 1e3,
               "run_missed_periods": self.missed}
        if self.nominal_s:
            nom = self.nominal_s * 1e3
            err = np.abs(a - nom)
            out.update(error_p99_ms=float(np.percentile(err, 99)), error_max_ms=float(err.max()),
                       missed_periods=int((a > MISSED_FACTOR * nom).sum()),
                       run_error_p50_ms=self.run_error_quantile_ms(0.50),
                       run_error_p99_ms=self.run_error_quantile_ms(0.99), run_error_max_ms=self.max_err_s * 1e3)
        return out


class StepTimer:
    """Compute-time statistics of a control step (us: count, mean, max) and the loop's wall periods
    (:class:`PeriodStats`, bounded)."""

    def __init__(self, nominal_s: float | None = None, window: int = DEFAULT_WINDOW):
        self.n = 0
        self.total = 0.0
        self.max = 0.0
        self.periods = PeriodStats(nominal_s, window)
        self._last_wall = None
        #: the latest measured wall period (s), None before the second mark
        self.last_period = None

    def add(self, dt_s: float):
        us = dt_s * 1e6
        self.n += 1
        self.total += us
        if us > self.max:
            self.max = us

    def mark_period(self, now: float | None = None):
        """Mark the start of a period (``time.perf_counter()`` if ``now`` is None); returns the period (s)
        since the previous mark, or None for the first."""
        now = time.perf_counter() if now is None else now
        last = self._last_wall
        self._last_wall = now
        if last is None:
            return None
        p = now - last
        self.last_period = p
        self.periods.add(p)
        return p

    def values(self) -> dict:
        return {"steps": self.n, "compute_time_mean_us": f"{self.total / self.n:.3f}" if self.n else "nan",
                "compute_time_max_us": f"{self.max:.3f}",
                **{k: v if isinstance(v, int) else f"{v:.4f}" for k, v in self.periods.summary().items()}}


# ------------------------------------------------------------------------------------------------
# garbage collection in the slack

class SlackCollector:
    """Python's cyclic collector off the periods: ``gc.freeze()`` of everything allocated during start-up,
    automatic collection disabled, and a young collection run by :meth:`in_slack` when enough objects
    have been allocated and the next deadline is at least ``min_slack_s`` away. Every ``full_every``
    young collections, a full one (cheap: the frozen start-up heap is not traversed).

    The pauses are counted and timed (``stats()``), as are the ones gc made on its own (there are
    none after :meth:`start` unless something re-enabled it).
    """

    def __init__(self, young_threshold: int = 700, min_slack_s: float = 0.002, full_every: int = 100):
        self.young_threshold = young_threshold
        self.min_slack_s = min_slack_s
        self.full_every = full_every
        self.active = False
        self.collections = 0
        self.full = 0
        self.pause_max_s = 0.0
        self.auto_pauses = 0           # collections gc started by itself (allocation thresholds)
        self.auto_pause_max_s = 0.0
        self._t0 = None
        self._manual = False
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase, info):
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        if self._t0 is None:
            return
        d = time.perf_counter() - self._t0
        self._t0 = None
        if self.active and not self._manual:
            self.auto_pauses += 1
            if d > self.auto_pause_max_s:
                self.auto_pause_max_s = d

    def _collect(self, generation: int = 2):
        self._manual = True     # not one of gc's own pauses (_on_gc)
        try:
            gc.collect(generation)
        finally:
            self._manual = False

    def start(self):
        """After start-up: freeze the heap, stop automatic collection."""
        self._collect()
        gc.freeze()
        gc.disable()
        self.active = True

    def stop(self):
        if self.active:
            gc.enable()
            self.active = False
        with suppress(ValueError):
            gc.callbacks.remove(self._on_gc)

    def in_slack(self, slack_s: float) -> bool:
        """Collect if there is garbage to collect and ``slack_s`` (s to the next deadline) allows it (or,
        without slack, once garbage piled up to 20 x the threshold: memory stays bounded when overloaded)."""
        if not self.active:
            return False
        n = gc.get_count()[0]
        if n < self.young_threshold or (slack_s < self.min_slack_s and n < 20 * self.young_threshold):
            return False
        full = self.full_every and (self.collections + 1) % self.full_every == 0
        t0 = time.perf_counter()
        self._collect(2 if full else 0)
        d = time.perf_counter() - t0
        self.collections += 1
        self.full += bool(full)
        if d > self.pause_max_s:
            self.pause_max_s = d
        return True

    def stats(self) -> dict:
        return {"gc_slack_collections": self.collections, "gc_slack_full": self.full,
                "gc_slack_pause_max_ms": f"{self.pause_max_s * 1e3:.3f}",
                "gc_auto_pauses": self.auto_pauses, "gc_auto_pause_max_ms": f"{self.auto_pause_max_s * 1e3:.3f}"}


# ------------------------------------------------------------------------------------------------
# absolute-deadline sleeps, scheduling

CLOCK_MONOTONIC = getattr(time, "CLOCK_MONOTONIC", 1)
TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc_clock_nanosleep():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return fn


class DeadlineSleeper:
    """Sleep until an absolute CLOCK_MONOTONIC deadline (``time.monotonic()`` seconds): libc's
    ``clock_nanosleep(TIMER_ABSTIME)`` through ctypes (which releases the GIL during the call), else
    ``time.sleep`` of the remaining time."""

    def __init__(self):
        self._ts = _Timespec()
        self._fn = _libc_clock_nanosleep()
        self._ref = ctypes.byref(self._ts) if self._fn is not None else None

    def until(self, deadline: float):
        if self._fn is not None:
            sec = int(deadline)
            self._ts.tv_sec = sec
            self._ts.tv_nsec = int((deadline - sec) * 1e9)
            while self._fn(CLOCK_MONOTONIC, TIMER_ABSTIME, self._ref, None) == 4:   # EINTR: sleep on
                pass
            return
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def try_realtime_scheduling(cpu: int | None = None, fifo_priority: int | None = None) -> dict:
    """Optional: pin this process to ``cpu`` and / or run it SCHED_FIFO at ``fifo_priority`` (every
    thread it has now: the executor's, DDS's; threads started later inherit from their creator).

    Never required: what the OS refused is reported (``{"affinity": ..., "sched_fifo": ...}``).
    """
    out = {}
    tids = [0]
    with suppress(OSError):
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    if cpu is not None:
        try:
            for t in tids:
                os.sched_setaffinity(t, {int(cpu)})
            out["affinity"] = f"cpu {cpu}"
        except (OSError, AttributeError, ValueError) as exc:
            out["affinity"] = f"refused: {exc}"
    if fifo_priority is not None:
        try:
            for t in tids:
                os.sched_setscheduler(t, os.SCHED_FIFO, os.sched_param(int(fifo_priority)))
            out["sched_fifo"] = f"priority {fifo_priority}, {len(tids)} threads"
        except (OSError, AttributeError, ValueError) as exc:
            out["sched_fifo"] = f"refused: {exc}"
    return out


# ------------------------------------------------------------------------------------------------
# a controller's realtime loop

#: the measured period given to the laws is clamped to this range of multiples of the nominal one (a
#: first tick after a stall would otherwise integrate seconds in one step)
DT_CLAMP = (0.25, 4.0)


def scheduling_from_env() -> dict:
    """Optional scheduling from ``VTOLFT_RT_PRIORITY`` (SCHED_FIFO priority 1-99) and ``VTOLFT_RT_CPU``
    (a CPU to pin the process to); {} when neither is set. Reported, never required."""
    prio, cpu = os.environ.get("VTOLFT_RT_PRIORITY"), os.environ.get("VTOLFT_RT_CPU")
    try:
        return try_realtime_scheduling(int(cpu) if cpu else None, int(prio) if prio else None) \
            if (prio or cpu) else {}
    except ValueError as exc:
        return {"error": f"VTOLFT_RT_PRIORITY / VTOLFT_RT_CPU: {exc}"}


def gc_in_slack_enabled() -> bool:
    """False if ``VTOLFT_RT_GC=auto`` (Python's own collection thresholds: the A/B baseline of the bench)."""
    return os.environ.get("VTOLFT_RT_GC", "slack") != "auto"


class RealtimeLoop:
    """What a controller's realtime timer shares: the period statistics, the measured dt for the laws,
    collection in the slack and the optional scheduling.

    ``wrap(callback)`` gives the timer callback that, after ``callback`` returned, runs a young
    collection if the time left to the next tick allows it. :meth:`start` (once the node is set up)
    freezes the start-up heap and turns automatic collection off.
    """

    def __init__(self, rate_hz: float, time_scale: float, stats: StepTimer, gc_in_slack: bool | None = None):
        self.nominal_wall_s = 1.0 / (rate_hz * time_scale)
        self.nominal_dt = 1.0 / rate_hz
        self.time_scale = time_scale
        self.stats = stats
        gc_in_slack = gc_in_slack_enabled() if gc_in_slack is None else gc_in_slack
        self.collector = SlackCollector() if gc_in_slack else None
        self.scheduling = {}

    def start(self, warm_up=None):
        """Once the node is set up, before the loop timer exists: the first-call costs of the tick's
        paths paid (:meth:`warm_up`; ``warm_up(values)``, optional, builds the diagnostics message of
        ``values`` without publishing it), then the optional scheduling, then the start-up heap
        collected and frozen, so that none of it falls inside a period."""
        vals = self.warm_up()
        if warm_up is not None:
            warm_up(vals)
        self.scheduling = scheduling_from_env()
        if self.collector is not None:
            self.collector.start()

    def warm_up(self) -> dict:
        """The diagnostics figures of a scratch loop with a few periods (the first summary imports
        ``numpy.ma`` for ``np.percentile``: 12-16 ms measured, in the first tick that published
        diagnostics: the one start-up overrun of each loop). The statistics of the run are untouched."""
        scratch = StepTimer(self.stats.periods.nominal_s, window=8)
        for i in range(4):
            scratch.mark_period(i * self.nominal_wall_s)
        scratch.add(1e-6)
        vals = scratch.values()
        if self.collector is not None:
            vals.update(self.collector.stats())
        return vals

    def measured_dt(self) -> float:
        """The last measured period in sim s (clamped to DT_CLAMP x nominal); nominal before the second tick."""
        p = self.stats.last_period
        if p is None:
            return self.nominal_dt
        dt = p * self.time_scale
        lo, hi = DT_CLAMP
        return min(max(dt, lo * self.nominal_dt), hi * self.nominal_dt)

    def wrap(self, callback):
        nominal = self.nominal_wall_s
        clock = time.perf_counter
        collector = self.collector

        def on_timer():
            t0 = clock()
            callback()
            if collector is not None:
                collector.in_slack(nominal - (clock() - t0))
        on_timer.__name__ = getattr(callback, "__name__", "on_timer")
        return on_timer

    def values(self) -> dict:
        out = dict(self.collector.stats()) if self.collector is not None else {}
        return out | {f"sched_{k}": v for k, v in self.scheduling.items()}

    def stop(self):
        if self.collector is not None:
            self.collector.stop()
