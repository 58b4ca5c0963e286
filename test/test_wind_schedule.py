# SPDX-License-Identifier: Apache-2.0
"""Seeded Dryden turbulence, mean wind, and the fault/wind schedules (Tables 1, 3, 5) with their validation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core.schedule import Schedule, validate_fault, validate_wind
from vtolft_ros.core.scenario import scenario_from_dict
from vtolft_ros.core.wind import Turbulence, TurbulenceParams, WindField
from vtolft_ros.errors import ConfigError


def samples(params, dt, n):
    tb = Turbulence(params, dt)
    return np.array([tb.sample() for _ in range(n)])


# ----------------------------------------------------------------------------------------------
# turbulence

def test_turbulence_with_a_seed_is_reproducible():
    p = TurbulenceParams(sigma=(0.3, 0.3, 0.15), length_scale=(50.0, 50.0, 20.0), airspeed=4.0, seed=7)
    a = samples(p, 1 / 600, 20000)      # crosses the generator's internal block boundary
    b = samples(p, 1 / 600, 20000)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a).max() > 0


def test_turbulence_different_seeds_differ():
    p1 = TurbulenceParams(sigma=(0.3, 0.3, 0.15), seed=1)
    p2 = TurbulenceParams(sigma=(0.3, 0.3, 0.15), seed=2)
    a, b = samples(p1, 1 / 600, 2000), samples(p2, 1 / 600, 2000)
    assert np.abs(a - b).max() > 1e-3


def test_zero_sigma_gives_zero_turbulence():
    p = TurbulenceParams(sigma=(0.0, 0.0, 0.0), seed=3)
    assert not p.enabled
    assert np.all(samples(p, 1 / 600, 1000) == 0.0)


@pytest.mark.parametrize("sigma,L,V", [((0.3, 0.5, 0.15), (1.0, 2.0, 0.5), 10.0), ((1.0, 1.0, 1.0), (4.0, 4.0, 4.0), 4.0)])
def test_turbulence_is_stationary_with_std_sigma_and_correlation_exp_minus_V_dt_over_L(sigma, L, V):
    dt, n = 0.01, 200_000
    x = samples(TurbulenceParams(sigma=sigma, length_scale=L, airspeed=V, seed=11), dt, n)
    for i in range(3):
        a = math.exp(-V * dt / L[i])
        n_eff = n * (1 - a) / (1 + a)                  # effective number of independent samples of an AR(1)
        assert x[:, i].std() == pytest.approx(sigma[i], rel=5 / math.sqrt(2 * n_eff))
        assert abs(x[:, i].mean()) < 5 * sigma[i] / math.sqrt(n_eff)
        r1 = np.corrcoef(x[:-1, i], x[1:, i])[0, 1]
        assert r1 == pytest.approx(a, abs=5 * (1 - a * a) / math.sqrt(n) + 1e-3)
    # starts in the stationary distribution: the first samples are not pinned at zero
    assert np.abs(x[0]).max() > 0


def test_wind_field_adds_the_mean_wind():
    p = TurbulenceParams(sigma=(0.2, 0.2, 0.1), length_scale=(5.0, 5.0, 5.0), seed=5)
    wf = WindField(p, 0.01, mean=(4.0, 0.0, 0.0))
    ref = Turbulence(p, 0.01)
    for k in range(200):
        if k == 100:
            wf.set_mean((1.0, -2.0, 0.5))
        mean = np.array((4.0, 0.0, 0.0) if k < 100 else (1.0, -2.0, 0.5))
        np.testing.assert_allclose(wf.step(), mean + np.asarray(ref.sample()), atol=1e-15)


# ----------------------------------------------------------------------------------------------
# schedules

fault_val = st.tuples(*[st.floats(0.0, 0.99)] * 4)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10000).map(lambda k: k / 100), fault_val), min_size=1, max_size=5,
                unique_by=lambda e: e[0]))
def test_step_schedule_events_and_value_at(entries):
    entries = sorted(entries, key=lambda e: e[0])
    s = Schedule([{"t": t, "value": list(v)} for t, v in entries], (0, 0, 0, 0), validate_fault, "faults")
    ev = s.events()
    expect = [(0.0, (0.0,) * 4)] + [(t, tuple(v)) for t, v in entries]
    if entries[0][0] == 0.0:               # an entry at t = 0 replaces the initial value
        expect = expect[1:]
    assert [(t, tuple(v)) for t, v in ev] == expect
    for i, (t, v) in enumerate(entries):
        assert s.value_at(t) == tuple(v)
        nxt = entries[i + 1][0] if i + 1 < len(entries) else t + 10.0
        assert s.value_at((t + nxt) / 2) == tuple(v)
        if t > 1e-6:
            prev = entries[i - 1][1] if i > 0 else (0.0,) * 4
            assert s.value_at(t - 1e-6) == tuple(prev)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 50.0), st.floats(0.01, 10.0), fault_val, fault_val, st.floats(0.01, 1.0))
def test_ramp_schedule_moves_linearly_to_the_target(t0, ramp, v0, v1, step):
    s = Schedule([{"t": 0.0, "value": list(v0)}, {"t": t0 + 1.0, "value": list(v1), "ramp": ramp}],
                 (0, 0, 0, 0), validate_fault, "faults", ramp_step=step)
    ts = t0 + 1.0
    n = max(1, math.ceil(ramp / step))
    ev = s.events()
    assert all(b[0] > a[0] for a, b in zip(ev, ev[1:]))          # strictly time ordered
    assert len(ev) == 1 + n
    assert s.value_at(ts - 1e-6) == tuple(v0)
    assert s.value_at(ts + ramp) == pytest.approx(v1, abs=1e-12)
    assert s.value_at(ts + ramp + 100.0) == pytest.approx(v1, abs=1e-12)
    d = np.asarray(v1) - np.asarray(v0)
    prev = np.asarray(v0)
    for k in range(0, 41):
        t = ts + ramp * k / 40
        val = np.asarray(s.value_at(t))
        lin = np.asarray(v0) + d * min(1.0, (t - ts) / ramp)
        # piecewise-constant samples of the linear ramp, one ramp step apart
        assert np.all(np.abs(val - lin) <= np.abs(d) / n + 1e-12)
        assert np.all((val - prev) * d >= -1e-12)                 # monotone towards the target
        prev = val


def test_an_entry_that_starts_during_a_ramp_takes_over_at_its_time():
    s = Schedule([{"t": 10.0, "value": [0.2, 0, 0, 0], "ramp": 10.0}, {"t": 12.0, "value": [0.05, 0, 0, 0]}],
                 (0, 0, 0, 0), validate_fault, "faults")
    ev = s.events()
    assert all(b[0] >= a[0] for a, b in zip(ev, ev[1:]))
    assert s.value_at(15.0) == (0.05, 0.0, 0.0, 0.0)


def test_schedule_rejects_unordered_times_unknown_keys_and_missing_fields():
    with pytest.raises(ConfigError, match=r"faults\[1\]\.t"):
        Schedule([{"t": 5, "value": [0, 0, 0, 0]}, {"t": 1, "value": [0, 0, 0, 0]}], (0, 0, 0, 0), validate_fault,
                 "faults")
    with pytest.raises(ConfigError, match=r"faults\[0\].*rmp"):
        Schedule([{"t": 5, "value": [0, 0, 0, 0], "rmp": 1}], (0, 0, 0, 0), validate_fault, "faults")
    with pytest.raises(ConfigError, match=r"faults\[0\]"):
        Schedule([{"value": [0, 0, 0, 0]}], (0, 0, 0, 0), validate_fault, "faults")
    with pytest.raises(ConfigError, match=r"faults\[0\]\.ramp"):
        Schedule([{"t": 1, "value": [0, 0, 0, 0], "ramp": -1}], (0, 0, 0, 0), validate_fault, "faults")


@pytest.mark.parametrize("bad,field", [
    ([0.0, 0.0, 1.0, 0.0], "[2]"),              # a dead rotor: v = 1 is outside 0 <= v < 1
    ([0.0, -0.1, 0.0, 0.0], "[1]"),
    ([float("nan"), 0.0, 0.0, 0.0], "[0]"),
    ([0.0, 0.0, 0.0, float("inf")], "[3]"),
    ([0.0, 0.0, 0.0, 1.5], "[3]"),
    ([0.0, "x", 0.0, 0.0], "[1]"),
    ([0.0, True, 0.0, 0.0], "[1]"),
    ([0.0, 0.0, 0.0], ""),                      # wrong length
    ([0.0, 0.0, 0.0, 0.0, 0.0], ""),
    (0.3, ""),
])
def test_invalid_fault_values_raise_config_error_naming_the_field(bad, field):
    with pytest.raises(ConfigError) as exc:
        validate_fault(bad, "fault")
    assert f"fault{field}" in str(exc.value)
    # through a scenario file: the message names the entry and the component
    data = {"name": "x", "duration": 10.0, "steady_state_start": 1.0,
            "trajectory": {"type": "hover", "climb_height": 1.0},
            "faults": [{"t": 1.0, "value": [0, 0, 0, 0]}, {"t": 2.0, "value": bad}]}
    with pytest.raises(ConfigError) as exc:
        scenario_from_dict(data, where="scn")
    assert f"scn.faults[1].value{field}" in str(exc.value)


@settings(max_examples=100, deadline=None)
@given(fault_val)
def test_valid_faults_pass_through_as_floats(v):
    out = validate_fault(list(v))
    assert out == tuple(float(x) for x in v)
    assert all(isinstance(x, float) for x in out)


@pytest.mark.parametrize("bad,field", [([0.0, 0.0], ""), ([0.0, float("nan"), 0.0], "[1]"), ([51.0, 0.0, 0.0], "[0]"),
                                       ([0.0, 0.0, "w"], "[2]")])
def test_invalid_wind_values_raise_config_error_naming_the_field(bad, field):
    with pytest.raises(ConfigError) as exc:
        validate_wind(bad, "wind")
    assert f"wind{field}" in str(exc.value)
