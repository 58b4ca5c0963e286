# SPDX-License-Identifier: Apache-2.0
"""Bundled scenarios carry the paper's numbers (Section 5, Tables 1, 3, 5); trajectories are analytic."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core.scenario import list_scenarios, load_scenario, scenario_from_dict
from vtolft_ros.core.trajectory import make_trajectory
from vtolft_ros.errors import ConfigError

BUNDLED = ["paper-sim", "case1", "case2", "case3-ex1", "case3-ex2", "hover", "figure-eight"]
G = 9.81


def test_every_bundled_scenario_loads():
    names = list_scenarios()
    for n in BUNDLED:
        assert n in names
    for n in names:
        s = load_scenario(n)
        assert s.name == n
        assert 0 <= s.steady_state_start < s.duration
        assert s.a0_bar() < G
        for t, v in s.fault_events():
            assert 0 <= t <= s.duration and len(v) == 4 and all(0 <= x < 1 for x in v)


def _faults_at(s, t):
    return tuple(s.fault_schedule.value_at(t))


def test_paper_sim_is_section5_with_table1_faults():
    s = load_scenario("paper-sim")
    assert s.preset == "paper-sim"
    assert s.initial_position == (0.0, -2.0, 0.0)
    assert s.initial_euler_deg == (20.0, 0.0, 0.0)
    assert s.steady_state_start == 10.0
    # Table 1
    assert _faults_at(s, 0.0) == (0, 0, 0, 0)
    assert _faults_at(s, 39.99) == (0, 0, 0, 0)
    assert _faults_at(s, 40.0) == (0, 0, 0.35, 0)
    assert _faults_at(s, 99.99) == (0, 0, 0.35, 0)
    assert _faults_at(s, 100.0) == (0, 0, 0.10, 0.30)
    assert _faults_at(s, s.duration) == (0, 0, 0.10, 0.30)
    # p0 = [5 cos 0.2t, 5 sin 0.2t, 5 (1 - e^-0.1t)]
    traj = s.trajectory()
    for t in (0.0, 3.3, 40.0, 149.0):
        np.testing.assert_allclose(traj(t)[0], [5 * math.cos(0.2 * t), 5 * math.sin(0.2 * t),
                                                5 * (1 - math.exp(-0.1 * t))], atol=1e-12)


def test_paper_sim_a0_bar_is_analytic():
    s = load_scenario("paper-sim")
    assert s.a0_bar() == pytest.approx(math.sqrt((5 * 0.2 ** 2) ** 2 + (5 * 0.1 ** 2) ** 2), abs=1e-6)


@pytest.mark.parametrize("name", ["case1", "case2", "case3-ex1", "case3-ex2"])
def test_experiment_cases_fly_the_experiment_circle_with_the_experiment_preset(name):
    s = load_scenario(name)
    assert s.preset == "paper-experiment"
    traj = s.trajectory()
    for t in (0.0, 1.7, 25.0):
        np.testing.assert_allclose(traj(t)[0], [0.5 * math.cos(0.5 * t), 0.5 * math.sin(0.5 * t),
                                                1 - math.exp(-0.5 * t)], atol=1e-12)
    assert s.a0_bar() == pytest.approx(math.hypot(0.5 * 0.5 ** 2, 0.5 ** 2), abs=1e-6)
    # first two columns of Tables 3 and 5 are the same
    assert _faults_at(s, 9.99) == (0, 0, 0, 0)
    assert _faults_at(s, 10.0) == (0, 0, 0.10, 0.15)
    assert _faults_at(s, 19.99) == (0, 0, 0.10, 0.15)


def test_case1_is_table3_without_wind():
    s = load_scenario("case1")
    assert _faults_at(s, 20.0) == (0.30, 0, 0, 0)
    assert all(v == (0, 0, 0) for _, v in s.wind_events())
    assert not s.turbulence.enabled


def test_case2_is_table3_with_4_m_s_wind():
    s = load_scenario("case2")
    assert _faults_at(s, 20.0) == (0.30, 0, 0, 0)
    assert np.linalg.norm(s.wind_schedule.value_at(0.0)) == pytest.approx(4.0)


def test_case3_examples_are_table5():
    e1, e2 = load_scenario("case3-ex1"), load_scenario("case3-ex2")
    assert _faults_at(e1, 20.0) == (0.35, 0, 0, 0)
    assert _faults_at(e1, 40.0) == (0.35, 0, 0, 0)
    assert _faults_at(e2, 20.0) == (0.30, 0.15, 0, 0)
    for s in (e1, e2):
        assert np.linalg.norm(s.wind_schedule.value_at(0.0)) == pytest.approx(4.0)


def test_experiment_preset_gains_are_section6_except_the_documented_two():
    p = load_scenario("case1").params
    assert p.position.k1 == (4.0, 4.0, 4.0) and p.position.k2 == (0.1, 0.1, 0.15)
    assert p.attitude.k3 == 7.0 and p.attitude.alpha_a == 0.2
    assert p.position.u_bar == 5.0 and p.position.delta_u_bar == 0.1


# ----------------------------------------------------------------------------------------------
# trajectories: analytic derivatives

SPECS = [
    {"type": "circle", "radius": 5.0, "omega": 0.2, "climb_height": 5.0, "climb_rate": 0.1},
    {"type": "circle", "radius": 0.5, "omega": 0.5, "phase": 0.3, "climb_height": 1.0, "climb_rate": 0.5,
     "center": [1.0, -2.0, 0.5]},
    {"type": "hover", "climb_height": 1.0, "climb_rate": 0.5},
    {"type": "hover", "center": [0.0, 0.0, 2.0]},
    {"type": "figure_eight", "amplitude": 1.0, "omega": 0.4, "climb_height": 1.0, "climb_rate": 0.5},
]


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(SPECS), st.floats(0.01, 100.0))
def test_trajectory_derivatives_match_finite_differences(spec, t):
    traj = make_trajectory(spec)
    h = 1e-5
    p_m, v_m, _ = traj(t - h)
    p_p, v_p, _ = traj(t + h)
    _, v, a = traj(t)
    np.testing.assert_allclose(v, (np.asarray(p_p) - p_m) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(a, (np.asarray(v_p) - v_m) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("spec", SPECS)
def test_a0_bar_bounds_the_sampled_acceleration(spec):
    traj = make_trajectory(spec)
    a0 = traj.a0_bar(40.0)
    ts = np.random.default_rng(0).uniform(0, 40.0, 2000)
    assert max(np.linalg.norm(traj(t)[2]) for t in ts) <= a0 * (1 + 1e-4) + 1e-12


def test_bad_trajectory_specs():
    with pytest.raises(ConfigError, match="radus"):
        make_trajectory({"type": "circle", "radus": 1.0})
    with pytest.raises(ConfigError, match="spiral"):
        make_trajectory({"type": "spiral"})
    with pytest.raises(ConfigError, match="climb_rate"):
        make_trajectory({"type": "hover", "climb_rate": -1.0})


# ----------------------------------------------------------------------------------------------
# scenario files

BASE = {"name": "t", "duration": 20.0, "steady_state_start": 5.0, "trajectory": {"type": "hover", "climb_height": 1.0}}


def test_scenario_errors_name_the_field():
    with pytest.raises(ConfigError, match="colour"):
        scenario_from_dict({**BASE, "colour": "red"})
    with pytest.raises(ConfigError, match="controller"):
        scenario_from_dict({**BASE, "controller": "lqr"})
    with pytest.raises(ConfigError, match="steady_state_start"):
        scenario_from_dict({**BASE, "steady_state_start": 20.0})
    with pytest.raises(ConfigError, match=r"faults\[0\]\.value\[0\]"):
        scenario_from_dict({**BASE, "faults": [{"t": 1.0, "value": [1.0, 0, 0, 0]}]})
    with pytest.raises(ConfigError, match="alpha_p"):
        scenario_from_dict({**BASE, "params": {"position": {"alpha_p": -1}}})
    with pytest.raises(ConfigError, match="nosuch"):
        load_scenario("nosuch")


def test_scenario_file_with_overrides(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text(yaml.safe_dump({**BASE, "preset": "paper-experiment", "params": {"position": {"alpha_p": 0.3}},
                                 "faults": [{"t": 3.0, "value": [0, 0.2, 0, 0], "ramp": 1.0}]}))
    s = load_scenario(str(f))
    assert s.params.position.alpha_p == 0.3
    assert s.params.attitude.k3 == 7.0               # the rest from the preset
    assert s.fault_schedule.value_at(4.0) == pytest.approx((0, 0.2, 0, 0))
    assert s.fault_schedule.value_at(2.9) == (0, 0, 0, 0)
