"""The realtime loops' timing statistics are bounded and exact over their window (issue 15 defect 6).

Before: ``StepTimer.periods`` kept every period (+12 kB/s at 200 Hz) and ``np.percentile`` ran over the
whole history every second in the control callback.
"""

import gc
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.nodes.realtime import (ERR_BIN_MS, MISSED_FACTOR, DeadlineSleeper, PeriodStats, SlackCollector,
                                       StepTimer)

NOM = 0.005


def _feed(stats, periods):
    for p in periods:
        stats.add(p)


def test_memory_stays_flat_over_a_long_run():
    """10x more periods (2e4 -> 2e5, ~17 min at 200 Hz) allocate nothing that stays."""
    t = StepTimer(NOM, window=512)
    rng = np.random.default_rng(1)
    periods = (NOM + rng.normal(0, 2e-4, 200_000)).tolist()
    clock = [0.0]

    def mark(p):
        clock[0] += p
        t.mark_period(clock[0])
    for p in periods[:20_000]:
        mark(p)
    t.values()
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for p in periods[20_000:]:
        mark(p)
    t.values()
    gc.collect()
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename")
                if "realtime.py" in s.traceback[0].filename)
    assert grown < 4096, f"the statistics grew by {grown} B over 180000 periods"
    assert t.periods.count == 200_000 - 1 and len(t.periods.recent()) == 512


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 0.05, allow_nan=False), min_size=2, max_size=400), st.integers(2, 64))
def test_window_figures_equal_numpy_over_the_latest_periods(periods, window):
    s = PeriodStats(NOM, window)
    _feed(s, periods)
    last = np.asarray(periods[-window:]) * 1e3
    out = s.summary()
    np.testing.assert_allclose(s.recent(), periods[-window:])
    assert out["periods"] == len(last)
    assert out["period_p99_ms"] == pytest.approx(np.percentile(last, 99))
    assert out["period_max_ms"] == pytest.approx(last.max())
    assert out["missed_periods"] == int((last > MISSED_FACTOR * NOM * 1e3).sum())
    # the whole run: exact counts and max, quantiles to one histogram bin
    allp = np.asarray(periods)
    assert out["run_periods"] == len(periods)
    assert out["run_missed_periods"] == int((allp > MISSED_FACTOR * NOM).sum())
    err = np.abs(allp - NOM) * 1e3
    assert out["run_error_max_ms"] == pytest.approx(err.max())
    for q, key in ((0.5, "run_error_p50_ms"), (0.99, "run_error_p99_ms")):
        exact = np.quantile(err, q, method="inverted_cdf")
        assert exact - 1e-9 <= out[key] + 1e-12 and out[key] <= exact + ERR_BIN_MS + 1e-9


def test_step_timer_reports_the_window_and_the_run():
    t = StepTimer(NOM, window=4)
    assert t.mark_period(0.0) is None
    for k, p in enumerate([NOM, NOM, 0.02, NOM, NOM, NOM, NOM]):
        t.mark_period(sum([NOM, NOM, 0.02, NOM, NOM, NOM, NOM][:k + 1]))
    v = t.values()
    assert v["periods"] == 4 and v["missed_periods"] == 0      # the 20 ms one left the window
    assert v["run_periods"] == 7 and v["run_missed_periods"] == 1
    assert float(v["run_period_max_ms"]) == pytest.approx(20.0)
    assert t.last_period == pytest.approx(NOM)


def test_slack_collector_collects_only_in_the_slack():
    c = SlackCollector(young_threshold=10, min_slack_s=0.002)
    try:
        c.start()
        assert not gc.isenabled()
        junk = [[i] for i in range(100)]
        del junk
        assert not c.in_slack(0.001)          # not enough slack: no pause
        assert c.in_slack(0.004) and c.collections == 1
        assert c.stats()["gc_auto_pauses"] == 0
    finally:
        c.stop()
        gc.unfreeze()
        gc.enable()


def test_deadline_sleeper_wakes_at_the_absolute_deadline_not_before():
    s = DeadlineSleeper()
    d = time.monotonic() + 0.01
    s.until(d)
    assert time.monotonic() >= d
    s.until(time.monotonic() - 1.0)           # a deadline in the past returns at once
