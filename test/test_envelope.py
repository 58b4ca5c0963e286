# SPDX-License-Identifier: Apache-2.0
"""The flight envelope check (vtolft_ros.core.envelope): one implementation, at every position tick, at any
valid plant rate, and the same end time in the scalar and the batched loop."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core import envelope as E
from vtolft_ros.core.batch import simulate_batch
from vtolft_ros.core.scenario import scenario_from_dict
from vtolft_ros.core.simulation import simulate


def _sinking(plant_rate, v=0.55, t_fault=4.0, duration=8.0, crash_speed=5.0):
    """Hover at 1 m, then every rotor loses 55 %: 4 x 0.45 x 5.4 = 9.72 N < m g = 10.25 N, so the vehicle sinks and
    touches down at ~2.4 m/s, below the crash speed of 5 m/s set here: an unplanned touchdown."""
    return scenario_from_dict({
        "name": "sink", "preset": "paper-experiment", "duration": duration, "steady_state_start": 5.0,
        "trajectory": {"type": "hover", "center": [0.0, 0.0, 0.0], "climb_height": 1.0, "climb_rate": 0.5},
        "faults": [{"t": t_fault, "value": [v, v, v, v]}],
        "params": {"plant": {"rate_hz": plant_rate, "crash_speed": crash_speed}}})


@pytest.mark.parametrize("rate", [600.0, 1200.0, 1800.0, 3000.0])
def test_touchdown_is_reported_within_one_position_period(rate, monkeypatch):
    from vtolft_ros.core.plant import Plant
    sc = _sinking(rate)
    touchdown = []
    orig = Plant.step

    def step(self, *a):
        was = self.airborne
        out = orig(self, *a)
        self.n_steps = getattr(self, "n_steps", 0) + 1
        if was and not self.airborne and not touchdown:
            touchdown.append(self.n_steps * self.dt)      # the end of the step in which it touched down
        return out
    monkeypatch.setattr(Plant, "step", step)
    r = simulate(sc)
    monkeypatch.setattr(Plant, "step", orig)
    assert r.crashed and r.crash_reason.startswith("unplanned touchdown"), r.end_reason
    t_td = touchdown[0]
    period = 1.0 / sc.params.position.rate_hz
    assert 0.0 <= r.duration_s - t_td <= period + 1e-9, (t_td, r.duration_s)
    # the metrics window ends at the event: no sample at or after the end time, none on the ground but the last
    assert r.pos["t"][-1] < r.duration_s
    assert r.pos["t"][-1] >= r.duration_s - period - 1e-9
    # the batch ends the run at the same tick (checked at two rates: the batch costs more per tick)
    if rate > 1200.0:
        return
    b = simulate_batch([sc])[0]
    assert b["crash_code"] == E.TOUCHDOWN and b["end_time"] == pytest.approx(r.duration_s, abs=1e-9)
    assert len(b["t"]) == len(r.pos["t"])


def test_ground_impact_ends_the_run_at_the_plant_step():
    """A hard fall (95 % loss) is the plant's own ground impact: the run ends at that step in both loops."""
    sc = _sinking(600.0, v=0.95, crash_speed=2.0)
    r = simulate(sc)
    assert r.crashed and "impact" in r.crash_reason
    b = simulate_batch([sc])[0]
    assert b["crash_code"] == E.GROUND_IMPACT and b["end_time"] == pytest.approx(r.duration_s, abs=1e-9)
    assert r.pos["t"][-1] < r.duration_s


def _q(tilt):
    return (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(d=st.floats(0.0, 100.0), tilt=st.floats(0.0, math.pi), z0=st.floats(-1.0, 3.0),
       air=st.booleans(), ever=st.booleans())
def test_scalar_and_array_forms_agree_and_match_the_definitions(d, tilt, z0, air, ever):
    p, p0, q = (d, 0.0, 0.0), (0.0, 0.0, z0), _q(tilt)
    code = E.envelope_code(p, p0, q, air, ever)
    dist = math.dist(p, p0)
    want = (E.DIVERGED if dist > E.DIVERGENCE_M else E.FLIPPED if air and math.cos(tilt) < 0 else
            E.TOUCHDOWN if ever and not air and z0 > E.TOUCHDOWN_REF_Z else E.OK)
    assert code == want
    arr = E.envelope_code(np.array([p, p]).T, np.array([p0, p0]).T, np.array([q, q]).T, np.array([air, air]),
                          np.array([ever, ever]))
    assert list(arr) == [want, want]


def test_non_finite_position_counts_as_diverged():
    assert E.envelope_code((math.nan, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), True, True) == E.DIVERGED
