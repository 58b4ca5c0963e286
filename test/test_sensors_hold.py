# SPDX-License-Identifier: Apache-2.0
"""SensorModel's hold fast path and packed history against the straightforward model it replaced.

The reference below is the earlier implementation (the delivered sample kept at the front of the buffer, every
call scanning it, each delivery appended to three lists): for any rate, latency, noise and pattern of calls the
model must return the same (j, measured state), bit for bit, the same tuple object on every tick of a hold, and
record the same deliveries.
"""

import dataclasses
import struct
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from vtolft_ros.core import sensors as S
from vtolft_ros.core.sensors import PROFILES, SensorModel, SensorParams


class _Reference:
    """The model before the hold fast path: its noise rows come from a SensorModel with the same parameters."""

    def __init__(self, params, plant_hz):
        self.rows_from = SensorModel(params, plant_hz)
        self.delay, self.exact = self.rows_from.delay, self.rows_from.exact
        self.rows, self.ri = [], 0
        self.buf = deque()
        self.last = self.last_out = None
        self.history = ([], [], [])

    def record(self, k, x):
        if self.ri == len(self.rows):
            self.rows, self.ri = list(self.rows_from._noise_block()), 0
        self.buf.append((k, x, self.rows[self.ri]))
        self.ri += 1

    def measured(self, k):
        buf = self.buf
        while len(buf) > 1 and buf[1][0] <= k - self.delay:
            buf.popleft()
        e = buf[0]
        if e is self.last:
            return self.last_out
        j, x, r = e
        if self.exact:
            m = x
        else:
            px, py, pz, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = x
            ex, ey, ez, eu, ev, ew, d0, d1, d2, d3, ep, eq, er = r
            m = (px + ex, py + ey, pz + ez, vx + eu, vy + ev, vz + ew,
                 q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3, q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2,
                 q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1, q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0,
                 wx + ep, wy + eq, wz + er)
        self.last, self.last_out = e, (j, m)
        for h, v in zip(self.history, (k, j, m)):
            h.append(v)
        return self.last_out


def _bits(m):
    return struct.pack(f"{len(m)}d", *m)


def _state(rng):
    q = rng.normal(size=4)
    return tuple(float(v) for v in (*rng.normal(size=6), *(q / np.linalg.norm(q)), *rng.normal(size=3)))


@st.composite
def _cases(draw):
    div = draw(st.sampled_from([1, 2, 3, 4, 5, 6, 10]))
    params = SensorParams(rate_hz=600.0 / div, latency_steps=draw(st.integers(0, 12)), seed=draw(st.integers(0, 99)))
    if draw(st.booleans()):
        params = dataclasses.replace(PROFILES[draw(st.sampled_from(["mocap", "onboard"]))], rate_hz=params.rate_hz,
                                     latency_steps=params.latency_steps, seed=params.seed)
    n = draw(st.integers(1, 400))
    # the ticks with a measured() call: a loop pattern (every a-th or b-th tick) or any set of ticks
    if draw(st.booleans()):
        a, b = draw(st.integers(1, 7)), draw(st.integers(1, 7))
        calls = [k % a == 0 or k % b == 0 for k in range(n)]
    else:
        calls = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    repeat = draw(st.lists(st.integers(1, 3), min_size=n, max_size=n))   # calls per tick (repeated calls: a hold)
    block = draw(st.sampled_from([2048, 1, 3, 7]))      # small noise blocks: the block boundary inside the run
    return params, div, calls, repeat, block


@settings(max_examples=300, deadline=None)
@given(_cases(), st.integers(0, 2**32 - 1))
def test_hold_fast_path_returns_what_the_reference_model_returns(case, seed):
    params, div, calls, repeat, block = case
    old_block = S._BLOCK
    S._BLOCK = block
    try:
        rng = np.random.default_rng(seed)
        new, ref = SensorModel(params, 600.0), _Reference(params, 600.0)
        new.keep_history()
        prev = ref_prev = None
        for k, (call, rep) in enumerate(zip(calls, repeat)):
            if k % div == 0:
                x = _state(rng)
                new.record(k, x)
                ref.record(k, x)
            for _ in range(rep if call else 0):
                got, want = new.measured(k), ref.measured(k)
                assert got[0] == want[0] and _bits(got[1]) == _bits(want[1]), k
                assert (got is prev) == (want is ref_prev), k      # a hold hands out the very same tuple, as before
                prev, ref_prev = got, want
        hk, hj, hx = new.deliveries()
        assert hj.tolist() == ref.history[1] and (hk == hj + params.latency_steps).all()
        assert hx.tobytes() == np.asarray(ref.history[2], float).reshape(-1, 13).tobytes()
    finally:
        S._BLOCK = old_block


def test_hold_is_one_comparison_and_history_only_grows_on_deliveries():
    m = SensorModel(PROFILES["mocap"], 600.0)      # 200 Hz (every 3rd tick), latency 3 ticks
    m.keep_history()
    x = tuple(float(i) for i in range(13))
    m.record(0, x)
    first = m.measured(0)                           # before the first sample is available: the first sample
    assert first[0] == 0 and m.next_change == S._NEVER
    assert m.measured(1) is first and m.measured(2) is first
    m.record(3, x)
    assert m.next_change == 6
    assert m.measured(3) is first and m.measured(5) is first
    assert m.measured(6)[0] == 3 and m.measured(6) is m.measured(7)
    assert len(m.history) == 2 and m.deliveries()[1].tolist() == [0, 3]


def test_measured_before_any_sample_is_an_error():
    with pytest.raises(IndexError):
        SensorModel(PROFILES["mocap"], 600.0).measured(0)
