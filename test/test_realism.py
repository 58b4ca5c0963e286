# SPDX-License-Identifier: Apache-2.0
"""Realism in the pure core: measured state (noise, latency, rate), gusts, intermittent faults, model error.

All in-process (no DDS); the ROS lockstep agreement of the same options is in test_realism_ros.py.
"""

import dataclasses
import math

import numpy as np
import pytest

from vtolft_ros.core import params as P
from vtolft_ros.core.batch import RowSpec, simulate_batch
from vtolft_ros.core.plant import initial_state
from vtolft_ros.core.scenario import config_dir, load_scenario, scenario_from_dict
from vtolft_ros.core.schedule import Schedule, validate_fault
from vtolft_ros.core.sensors import PROFILES, SensorModel, SensorParams, sensors_from_spec
from vtolft_ros.core.simulation import ClosedLoop, simulate
from vtolft_ros.core.wind import OneCosineGust, SineGust, Turbulence, gust_at
from vtolft_ros.errors import ConfigError


def _scenario(name, **changes):
    data = P.read_yaml(config_dir() / "scenarios" / f"{name}.yaml")
    data.update(changes)
    return scenario_from_dict(data, where=name)


# ------------------------------------------------------------------------------------------------
# measured state

class _Spy:
    """Wraps a controller and keeps the state arguments of every step."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def step(self, *args):
        self.calls.append(tuple(tuple(a) for a in args[:2]))
        return self.inner.step(*args)


@pytest.mark.parametrize("delay,rate", [(0, 600.0), (1, 600.0), (5, 600.0), (7, 200.0), (4, 120.0)])
def test_latency_delays_the_controllers_input_by_exactly_d_steps(delay, rate):
    """Noise-free sensors with latency D and rate R: at every loop tick k the controllers get exactly the true
    state of plant tick j = floor((k - D) / S) S (S = 600 / R), and that j as the sample's stamp."""
    sc = load_scenario("case2").with_sensors(SensorParams(rate_hz=rate, latency_steps=delay))
    loop = ClosedLoop(sc)
    loop.pos, loop.att = _Spy(loop.pos), _Spy(loop.att)
    truth, seen = [], []
    div = int(600 / rate)
    for k in range(900):
        truth.append(tuple(loop.plant.state))
        loop.tick()
        if loop.due.control:
            seen.append((k, loop.meas_tick))
    pos_calls, att_calls = iter(loop.pos.calls), iter(loop.att.calls)
    for k, j in seen:
        expect_j = max(0, (k - delay) // div * div)
        assert j == expect_j, (k, j, expect_j)
        x = truth[j]
        if loop.schedule.due(k).position:
            p, v = next(pos_calls)
            assert p == x[0:3] and v == x[3:6]      # exactly, not approximately
        if loop.schedule.due(k).attitude:
            q, w = next(att_calls)
            assert q == x[6:10] and w == x[10:13]
    # the delay is visible: the input at tick k differs from the truth at k once the vehicle moves
    assert any(truth[k][0:3] != truth[j][0:3] for k, j in seen) or delay == 0


def test_perfect_sensors_equal_sensors_off_bit_for_bit():
    sc = load_scenario("case2")
    a = simulate(sc, duration=3.0)
    b = simulate(sc.with_sensors(SensorParams()), duration=3.0)
    assert np.array_equal(a.pos["p"], b.pos["p"]) and np.array_equal(a.att["q"], b.att["q"])
    assert np.array_equal(b.pos["p_meas"], b.pos["p"])


@pytest.mark.parametrize("sens", [PROFILES["mocap"], dataclasses.replace(PROFILES["onboard"], rate_hz=120.0,
                                                                         latency_steps=7, seed=4)])
def test_recorded_measured_series_are_what_the_controllers_got_at_each_tick(sens):
    """simulate() rebuilds p/v/q/w_meas and t_sample from the sensor model's deliveries: at each recorded tick
    they equal (bit for bit) the measured state and stamp the loop handed the controllers at that tick, also
    with samples slower than the loops (ticks that hold a sample) and a latency longer than a sample."""
    sc = load_scenario("case2").with_sensors(sens)
    res = simulate(sc, duration=1.5)
    loop = ClosedLoop(sc)
    got = {"pos": [], "att": []}
    while loop.k < len(res.pos["t"]) * 5:
        loop.tick()
        for key, due in (("pos", loop.due.position), ("att", loop.due.attitude)):
            if due:
                got[key].append((loop.meas_tick * loop.dt, *loop.meas))
    for key, series in (("pos", res.pos), ("att", res.att)):
        n = len(series["t"])
        want = np.asarray(got[key][:n], float)
        rec = np.column_stack([series["t_sample"], series["p_meas"], series["v_meas"], series["q_meas"],
                               series["w_meas"]])
        assert n > 100 and rec.shape == (n, 14) and np.array_equal(rec, want), key


def test_float_array_equals_numpy_asarray():
    from vtolft_ros.core.simulation import _float_array
    for v in ([], [1.0, -0.0, math.nan], [(1.0, 2.0), (3.0, -0.0)], [(1.0,)], [1, 2.5], [(1, True)],
              [(np.float64(1.5), 2.0)], [(math.inf, 1e-310, -1e308)]):
        a, b = _float_array(list(v)), np.asarray(v, float)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True), v
    with pytest.raises(ValueError):     # ragged rows: numpy's own error, not a silent misalignment
        _float_array([(1.0, 2.0), (3.0,)])


def _rotvec(q):
    q = np.asarray(q)
    s = np.linalg.norm(q[:, 1:], axis=1)
    ang = 2.0 * np.arctan2(s, q[:, 0])
    with np.errstate(invalid="ignore"):
        return np.where(s[:, None] > 0, q[:, 1:] * (ang / np.where(s > 0, s, 1.0))[:, None], 0.0)


def test_noise_statistics_match_the_parameters():
    """A vehicle at rest: mean ~ 0 (within 5 standard errors), std within 3 % of sigma, attitude noise as a
    rotation vector of std sigma_q per body axis, rate bias a random walk with increments of std
    sigma_b sqrt(T_s) and a variance growing linearly in time."""
    prm = SensorParams(rate_hz=200.0, position_std=0.002, velocity_std=0.03, attitude_std=math.radians(0.4),
                       rate_std=0.0, rate_bias_walk=0.0, seed=11)
    sm = SensorModel(prm, 600.0)
    x = initial_state((1.0, -2.0, 3.0), (0.0, 0.0, 0.0))
    n = 20000
    out = []
    for i in range(n):
        k = 3 * i
        sm.record(k, x)
        out.append(sm.measured(k)[1])
    m = np.asarray(out)
    for cols, sigma, centre in ((slice(0, 3), prm.position_std, x[0:3]), (slice(3, 6), prm.velocity_std, x[3:6])):
        err = m[:, cols] - np.asarray(centre)
        assert np.all(np.abs(err.mean(axis=0)) < 5 * sigma / math.sqrt(n))
        assert np.allclose(err.std(axis=0), sigma, rtol=0.03)
    rv = _rotvec(m[:, 6:10])
    assert np.allclose(np.linalg.norm(m[:, 6:10], axis=1), 1.0, atol=1e-12)
    assert np.all(np.abs(rv.mean(axis=0)) < 5 * prm.attitude_std / math.sqrt(n))
    assert np.allclose(rv.std(axis=0), prm.attitude_std, rtol=0.03)
    # rate: a bias random walk (rate_std = 0: the measured rate of a vehicle at rest is the bias itself)
    sb, ts = 0.01, 1.0 / 200.0
    sm = SensorModel(SensorParams(rate_hz=200.0, rate_bias_walk=sb, seed=5), 600.0)
    b = []
    for i in range(n):
        sm.record(3 * i, x)
        b.append(sm.measured(3 * i)[1][10:13])
    b = np.asarray(b)
    inc = np.diff(b, axis=0)
    assert np.allclose(inc.std(axis=0), sb * math.sqrt(ts), rtol=0.03)
    assert np.all(np.abs(inc.mean(axis=0)) < 5 * sb * math.sqrt(ts) / math.sqrt(len(inc)))
    # a random walk: the variance of the change over m samples grows as m sigma_b^2 T_s (m = 1, 10, 100)
    for m_ in (10, 100):
        d = b[m_::m_] - b[:-m_:m_]
        assert np.allclose(d.var(axis=0), m_ * sb ** 2 * ts, rtol=0.3 if m_ == 100 else 0.1)
    # white rate noise on top
    sm = SensorModel(SensorParams(rate_hz=600.0, rate_std=0.02, seed=3), 600.0)
    w = []
    for k in range(n):
        sm.record(k, x)
        w.append(sm.measured(k)[1][10:13])
    assert np.allclose(np.asarray(w).std(axis=0), 0.02, rtol=0.03)


def test_noise_is_seeded():
    x = initial_state((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))

    def run(seed):
        sm = SensorModel(dataclasses.replace(PROFILES["onboard"], seed=seed), 600.0)
        out = []
        for k in range(0, 300, 3):
            sm.record(k, x)
            out.append(sm.measured(k)[1])
        return out
    assert run(1) == run(1) and run(1) != run(2)


def test_sensor_spec_validation_and_profiles():
    assert sensors_from_spec("off") is None and sensors_from_spec(None) is None
    assert sensors_from_spec("mocap") == PROFILES["mocap"]
    s = sensors_from_spec({"profile": "mocap", "latency_steps": 6})
    assert s.latency_steps == 6 and s.position_std == PROFILES["mocap"].position_std and s.profile == "mocap*"
    for bad, msg in (("gps", "not one of"), ({"latency": 3}, "unknown key"), ({"position_std": -1}, ">= 0"),
                     ({"latency_steps": 1.5}, "integer")):
        with pytest.raises(ConfigError, match=msg):
            sensors_from_spec(bad)
    with pytest.raises(ConfigError, match="must divide the plant rate"):
        _scenario("case2", sensors={"profile": "mocap", "rate_hz": 240.0})


def test_the_analysis_of_a_sensors_bag_uses_the_true_state(tmp_path):
    from vtolft_ros.analysis import analyze_bag
    from vtolft_ros.bag.sim_bag import write_sim_bag
    sc = load_scenario("case2").with_sensors(PROFILES["onboard"])
    res = simulate(sc, duration=10.5)
    write_sim_bag(res, sc, tmp_path / "bag")
    a, rd = analyze_bag(tmp_path / "bag")
    assert np.array_equal(rd.pos["p"], res.pos["p"]) and np.array_equal(rd.pos["p_meas"], res.pos["p_meas"])
    assert a["rmse_m"] == pytest.approx(res.metrics["rmse_m"], rel=1e-12)
    rz = a["realism"]
    assert rz["state_source"] == "ground_truth/odometry" and "onboard" in rz["sensors"]
    # the measurement error the report shows is the onboard profile's (2 cm position noise, plus the delay)
    assert 0.02 * math.sqrt(3) * 0.9 < rz["measurement_error"]["position_rms_m"] < 0.06
    assert rz["rmse_measured_m"] != a["rmse_m"]


# ------------------------------------------------------------------------------------------------
# gusts

def test_one_cosine_gust_closed_form():
    g = OneCosineGust(amplitude=(3.0, -1.0, 0.5), length=20.0, speed=4.0, start=2.0)
    assert g.duration == 5.0
    assert g(1.999) == (0.0, 0.0, 0.0) and g(7.001) == (0.0, 0.0, 0.0)
    assert g(4.5) == pytest.approx((3.0, -1.0, 0.5))                  # the peak, half-way
    assert g(3.25) == pytest.approx(tuple(a * 0.5 for a in (3.0, -1.0, 0.5)))   # a quarter: (1 - cos(pi/2))/2
    ts = np.linspace(2.0, 7.0, 501)
    vals = np.array([g(t) for t in ts])
    assert np.all(np.abs(vals[:, 0]) <= 3.0 + 1e-12) and np.allclose(vals[:, 0], vals[::-1, 0], atol=1e-12)


def test_sine_gust_closed_form():
    g = SineGust(amplitude=(1.0, 0.0, 2.0), period=(4.0, 1.0, 2.0), phase=(0.0, 0.0, math.pi / 2),
                 offset=(0.5, 0.0, 0.0), start=10.0, end=20.0)
    assert g(9.99) == (0.0, 0.0, 0.0) and g(20.0) == (0.0, 0.0, 0.0)
    assert g(11.0) == pytest.approx((1.5, 0.0, 2.0 * math.cos(2 * math.pi * 1.0 / 2.0)))
    assert gust_at((g, g), 11.0) == pytest.approx(tuple(2 * x for x in g(11.0)))


def expected_wind(sc, times):
    """The scheduled mean + the seeded Dryden sequence + the gusts at plant ticks ``times`` (s)."""
    dt = 1.0 / sc.params.plant.rate_hz
    ks = [int(round(t / dt)) for t in times]
    turb = Turbulence(sc.turbulence, dt)
    seq = [turb.sample() for _ in range(max(ks) + 1)]
    out = []
    for t, k in zip(times, ks):
        mean, g = sc.wind_schedule.value_at(t), gust_at(sc.gusts, k * dt)
        out.append([mean[i] + seq[k][i] + g[i] for i in range(3)])
    return np.asarray(out)


def test_gust_scenario_runs_and_its_wind_equals_mean_plus_turbulence_plus_gusts():
    """The bundled case2-gusts: the wind acting at every position tick = the scheduled mean + the seeded Dryden
    sequence + the two gusts (what the bag's wind_active holds: the ROS test checks the bag)."""
    sc = load_scenario("case2-gusts")
    assert [type(g).__name__ for g in sc.gusts] == ["OneCosineGust", "SineGust"]
    res = simulate(sc)
    assert not res.crashed
    assert np.abs(res.pos["wind"] - expected_wind(sc, res.pos["t"])).max() < 1e-12
    assert np.abs(res.pos["wind"][:, 1]).max() > 2.9        # the 3 m/s 1-cosine gust is in it


# ------------------------------------------------------------------------------------------------
# intermittent faults

def test_intermittent_and_periodic_schedule_events():
    s = Schedule([{"t": 5, "value": [0.1, 0, 0, 0]},
                  {"windows": [[10, 11], [12, 12.5]], "value": [0.3, 0, 0, 0]},
                  {"t": 20, "value": [0, 0.2, 0, 0], "period": 1.0, "duty": 0.25, "until": 22}],
                 (0, 0, 0, 0), validate_fault, "f", horizon=30)
    ev = s.events()
    assert ev == [(0.0, (0, 0, 0, 0)), (5.0, (0.1, 0, 0, 0)), (10.0, (0.3, 0, 0, 0)), (11.0, (0.1, 0, 0, 0)),
                  (12.0, (0.3, 0, 0, 0)), (12.5, (0.1, 0, 0, 0)), (20.0, (0, 0.2, 0, 0)), (20.25, (0.1, 0, 0, 0)),
                  (21.0, (0, 0.2, 0, 0)), (21.25, (0.1, 0, 0, 0))]
    # duty cycle: the fraction of time on over whole periods is the duty
    p = Schedule([{"t": 1.0, "value": [0.2, 0, 0, 0], "period": 0.3, "duty": 0.4}], (0, 0, 0, 0), validate_fault,
                 "f", horizon=7.0)
    ev = p.events() + [(7.0, None)]
    on = sum(t1 - t0 for (t0, v), (t1, _) in zip(ev, ev[1:]) if v and v[0] > 0)
    assert on == pytest.approx(0.4 * 6.0, abs=1e-9)


@pytest.mark.parametrize("entry,msg", [
    ({"windows": [[3, 2]], "value": [0.1, 0, 0, 0]}, "on < off"),
    ({"windows": [[1, 3], [2, 4]], "value": [0.1, 0, 0, 0]}, "overlap"),
    ({"windows": [], "value": [0.1, 0, 0, 0]}, "non-empty"),
    ({"t": 1, "value": [0.1, 0, 0, 0], "period": 1.0, "duty": 1.0}, r"in \(0, 1\)"),
    ({"t": 1, "value": [0.1, 0, 0, 0], "period": 0.0, "duty": 0.5}, "> 0"),
    ({"t": 1, "value": [0.1, 0, 0, 0], "period": 1e-7, "duty": 0.5}, "on/off events"),
    ({"t": 1, "value": [0.1, 0, 0, 0], "duty": 0.5}, "needs 't', 'period'"),
    ({"windows": [[1, 2]], "t": 1, "value": [0.1, 0, 0, 0]}, "takes only 'value'"),
])
def test_bad_intermittent_entries_are_refused(entry, msg):
    with pytest.raises(ConfigError, match=msg):
        _scenario("case2", faults=[entry])


def test_intermittent_scenario_runs_and_applies_its_schedule():
    """The faults the plant applied (recorded at the tick they took effect) are the schedule's events."""
    sc = load_scenario("case2-intermittent")
    res = simulate(sc)
    assert not res.crashed
    ev = sc.fault_events()
    assert len(ev) == 2 + 4 + 8
    dt = 1.0 / 600.0
    assert [(round(t, 9), v) for t, v in res.faults] == [(round(math.ceil(t / dt - 1e-6) * dt, 9), v) for t, v in ev]


def test_batch_supports_intermittent_faults_and_refuses_what_it_does_not_model():
    sc = dataclasses.replace(load_scenario("case2-intermittent"), duration=22.5)
    row = simulate_batch([sc], "proposed", duration=22.5)[0]
    ref = simulate(sc)
    np.testing.assert_allclose(row["p"], ref.pos["p"], atol=1e-9, rtol=0)
    for bad in (load_scenario("case2-gusts"), load_scenario("case2-mass-error"),
                load_scenario("case2").with_sensors(PROFILES["mocap"])):
        with pytest.raises(ConfigError, match="does not model"):
            RowSpec.from_scenario(bad)
    from vtolft_ros.studies.sweep import LossCriterion, make_specs
    with pytest.raises(ConfigError, match="does not model wind gusts"):
        make_specs(["proposed"], ["1"], [0.0], [5.0], 1, 1, LossCriterion(), scenario="case2-gusts")


# ------------------------------------------------------------------------------------------------
# controller model vs vehicle

def test_model_error_scales_only_the_controllers_model():
    sc = load_scenario("case2-mass-error")
    assert sc.model_error == {"mass": 1.2} and sc.describe_model_error() == "mass x1.2 (+20 %)"
    loop = ClosedLoop(sc)
    assert loop.plant.m == sc.params.vehicle.mass == 1.045
    assert loop.model_params.vehicle.mass == pytest.approx(1.254)
    assert loop.pos.m == pytest.approx(1.254)
    res = simulate(sc, duration=12.0)
    assert not res.crashed
    # a 20 % heavier model asks for 20 % more thrust at the same commanded acceleration; the estimator takes the
    # rest, so the run flies but differs from the exact-model run
    exact = simulate(load_scenario("case2"), duration=12.0)
    assert not np.array_equal(res.pos["p"], exact.pos["p"])
    full = sc.with_model_error({"mass": 1.1, "inertia": [1.1, 1.1, 1.0], "arm_length": 0.95, "yaw_coefficient": 1.0})
    mv = full.model_params().vehicle
    assert mv.inertia == pytest.approx((0.00704, 0.00704, 0.0128)) and mv.arm_length == pytest.approx(0.21375)
    with pytest.raises(ConfigError, match="unknown key"):
        _scenario("case2", model_error={"masss": 1.2})
    with pytest.raises(ConfigError, match=r"\[0.1, 10\]"):
        _scenario("case2", model_error={"mass": 0.0})


def test_mass_error_report_says_so(tmp_path):
    from vtolft_ros.analysis import write_report
    from vtolft_ros.bag.sim_bag import write_sim_bag
    sc = load_scenario("case2-mass-error")
    res = simulate(sc, duration=10.5)
    write_sim_bag(res, sc, tmp_path / "bag")
    text = (write_report(tmp_path / "bag", tmp_path / "rep", figures=False)).read_text()
    assert "mass x1.2 (+20 %)" in text and "controllers' model mass 1.254 kg" in text
    import json
    info = json.loads((tmp_path / "bag" / "vtolft_run.json").read_text())
    assert info["model_error"] == {"mass": 1.2} and info["vehicle_model"]["mass"] == pytest.approx(1.254)
    assert info["vehicle_truth"]["mass"] == 1.045


# ------------------------------------------------------------------------------------------------
# the robustness study (its pieces; the full study is `vtolft robustness`)

def test_robustness_study_points_are_the_named_variants():
    from vtolft_ros.studies.robustness import GRID, jobs_for, scenario_for
    mocap = PROFILES["mocap"]
    s = scenario_for("noise", 10.0, 1)
    assert s.sensors.position_std == pytest.approx(10 * mocap.position_std) and s.sensors.latency_steps == 0
    assert s.sensors.seed == 1 and s.turbulence.seed == load_scenario("case2").turbulence.seed + 1
    s = scenario_for("latency", 6, 0)
    assert s.sensors.latency_steps == 6 and s.sensors.position_std == 0 and s.sensors.rate_hz == 600.0
    assert scenario_for("mass", 1.3, 0).model_params().vehicle.mass == pytest.approx(1.3 * 1.045)
    assert scenario_for("inertia", 2.0, 0).model_params().vehicle.inertia == pytest.approx((0.0128, 0.0128, 0.0256))
    s = scenario_for("bandwidth", (3.0, 0.1), 0)
    assert s.params.position.alpha_p == 0.1 == s.params.attitude.alpha_a
    assert s.sensors.velocity_std == pytest.approx(3 * mocap.velocity_std)
    jobs = jobs_for(GRID, 2, 40.0)
    assert len(jobs) == 2 * (4 * 4 * 5 + 15 + 12)
    s = scenario_for("bandwidth_latency", (6, 0.1), 1)
    assert s.sensors.latency_steps == 6 and s.params.attitude.alpha_a == 0.1 and s.sensors.position_std == 0
    assert {j[0] for j in jobs if j[1].startswith("bandwidth")} == {"proposed"}


def test_robustness_aggregate_and_report_from_runs(tmp_path):
    from vtolft_ros.studies.robustness import aggregate, figures, render, run_point
    grid = {"latency": (0, 6)}
    rows = [run_point(("proposed", "latency", d, s, 10.5)) for d, s in ((0, 0), (0, 1), (6, 0))]
    assert all(r["rmse_m"] is not None for r in rows)
    agg = aggregate(rows)
    a0 = agg[("latency", "0", "proposed")]
    assert a0["n"] == 2 and a0["mean"] == pytest.approx((rows[0]["rmse_m"] + rows[1]["rmse_m"]) / 2)
    assert a0["spread"] == pytest.approx(abs(rows[0]["rmse_m"] - rows[1]["rmse_m"]))
    md = render(agg, grid, {"command": "test", "date": "now", "runs": 3, "duration_s": 10.5, "seeds": 2,
                            "wall_s": 1.0, "jobs": 1})
    assert "| 6 (10 ms) |" in md and f"{a0['mean']:.3f}" in md
    assert [p.name for p in figures(agg, grid, tmp_path)] == ["robustness.png"]


def test_turbulence_sequence_cache_returns_the_length_asked_for():
    """Defect found by running the batch on a longer horizon first: the cache handed back its longer
    sequence, and a batch mixing it with another turbulence failed to stack (test_studies after this file)."""
    from vtolft_ros.core.batch import turbulence_sequence
    tp = load_scenario("case2").turbulence
    long = turbulence_sequence(tp, 1.0 / 600.0, 500)
    short = turbulence_sequence(tp, 1.0 / 600.0, 200)
    assert short.shape == (200, 3) and np.array_equal(short, long[:200])
