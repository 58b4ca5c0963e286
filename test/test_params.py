# SPDX-License-Identifier: Apache-2.0
"""Parameters: defaults, presets, validation messages, the paper's conditions, file round trips."""

import dataclasses
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from vtolft_ros.core import params as P
from vtolft_ros.core.controllers import make_attitude_controller
from vtolft_ros.core.scenario import list_presets, load_preset, load_scenario
from vtolft_ros.errors import ConditionError, ConfigError

PAPER_SIM_A0 = math.sqrt((5 * 0.2 ** 2) ** 2 + (5 * 0.1 ** 2) ** 2)
EXPERIMENT_A0 = math.sqrt((0.5 * 0.5 ** 2) ** 2 + (1.0 * 0.5 ** 2) ** 2)


# ----------------------------------------------------------------------------------------------
# defaults and metadata

def test_defaults_are_valid_and_pass_the_conditions():
    p = P.Params()
    assert P.params_from_dict({}) == p
    rep = P.check_conditions(p, PAPER_SIM_A0)
    assert rep.ok, rep.violations
    rep.raise_if_violated()


def test_every_field_is_described_and_its_default_is_in_range():
    d = P.describe()
    assert "position.k1" in d and "attitude.k4" in d and "vehicle.mass" in d
    for name, meta in d.items():
        assert meta["description"], name
        vals = meta["default"] if isinstance(meta["default"], tuple) else (meta["default"],)
        for v in vals:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if meta["min"] is not None:
                assert v > meta["min"] if meta["lo_open"] else v >= meta["min"], name
            if meta["max"] is not None:
                assert v <= meta["max"], name
    # the describe() names are exactly the flatten() names
    assert set(d) == set(P.flatten(P.Params()))


# ----------------------------------------------------------------------------------------------
# presets

def test_bundled_presets_load():
    names = list_presets()
    for n in ("paper-sim", "paper-experiment", "paper-experiment-printed"):
        assert n in names
    for n in names:
        assert isinstance(load_preset(n), P.Params)


def test_paper_sim_preset_has_the_papers_section5_gains():
    p = load_preset("paper-sim")
    assert p.position.k1 == (0.8, 0.8, 0.8) and p.position.k2 == (0.8, 0.8, 0.8)
    assert p.attitude.k3 == 0.4 and p.attitude.k4 == 0.4
    assert p.position.alpha_p == 0.25 and p.attitude.alpha_a == 0.25
    assert p.observer.l_p == 0.6 and p.observer.l_a == 2.0
    assert p.vehicle.mass == 1.045 and p.vehicle.inertia == (0.0064, 0.0064, 0.0128)


def test_printed_experiment_preset_is_the_papers_section6_values_and_fails_discrete_stability():
    p = load_preset("paper-experiment-printed")
    assert p.position.k1 == (4.0, 4.0, 4.0) and p.position.k2 == (0.1, 0.1, 0.15)
    assert (p.attitude.k3, p.attitude.k4, p.position.alpha_p, p.attitude.alpha_a) == (7.0, 5.0, 4.0, 0.2)
    assert (p.position.u_bar, p.position.delta_u_bar) == (5.0, 0.1)
    rep = P.check_conditions(p, EXPERIMENT_A0)
    assert not rep.ok
    disc = [v for v in rep.violations if "discrete stability" in v and "attitude" in v]
    assert disc and all("attitude.k4" in v for v in disc)
    # the paper's continuous conditions (Prop. 1, (43), (45)) do hold for the printed values
    assert not any("Proposition 1" in v or "Hurwitz" in v for v in rep.violations)
    with pytest.raises(ConditionError, match="attitude.k4"):
        rep.raise_if_violated("paper-experiment-printed")
    # k4 Ts / J = 5 * 0.005 / 0.0064 = 3.9 > 2
    assert rep.details["rho_attitude_x"] > 1.0


@pytest.mark.parametrize("scenario", ["paper-sim", "case1", "case2", "case3-ex1", "case3-ex2", "hover",
                                      "figure-eight"])
def test_working_presets_pass_for_their_scenarios(scenario):
    s = load_scenario(scenario)
    rep = P.check_conditions(s.params, s.a0_bar(), s.controller)
    assert rep.ok, rep.violations


def test_paper_experiment_differs_from_printed_only_in_the_documented_values():
    a, b = P.flatten(load_preset("paper-experiment")), P.flatten(load_preset("paper-experiment-printed"))
    diff = {k for k in a if a[k] != b[k]}
    assert diff == {"attitude.k4", "position.alpha_p"}


# ----------------------------------------------------------------------------------------------
# the discrete-stability check predicts the real attitude loop

@pytest.mark.parametrize("preset", ["paper-experiment-printed", "paper-experiment", "paper-sim"])
def test_discrete_attitude_spectral_radius_predicts_the_real_controller(preset):
    """Run the actual attitude controller (with its estimator) on the small-angle roll axis, ZOH at 200 Hz."""
    p = load_preset(preset)
    rho = P.discrete_spectral_radius_attitude(p, 0)
    ctl = make_attitude_controller("proposed", p)
    J, dt = p.vehicle.inertia[0], 1.0 / p.attitude.rate_hz
    th, w = 1e-12, 0.0
    amp = []
    for _ in range(400):
        q = (math.cos(th / 2), math.sin(th / 2), 0.0, 0.0)
        tau = ctl.step(q, (w, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 10.0).tau[0]
        th, w = th + dt * w + dt * dt * tau / (2 * J), w + dt * tau / J
        amp.append(math.hypot(th, w * dt))
    amp = np.asarray(amp)
    if rho > 1:
        growth = (amp[20:30].max() / amp[10:20].max()) ** 0.1
    else:
        growth = (amp[350:400].max() / amp[300:350].max()) ** (1 / 50)
    assert growth == pytest.approx(rho, rel=1e-3)


# ----------------------------------------------------------------------------------------------
# validation messages

def test_unknown_key_names_the_key():
    with pytest.raises(ConfigError, match="alpah_p"):
        P.params_from_dict({"position": {"alpah_p": 0.3}})
    with pytest.raises(ConfigError, match="positon"):
        P.params_from_dict({"positon": {"alpha_p": 0.3}})


def test_unknown_key_in_a_file_names_the_key_and_the_file(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"attitude": {"k5": 1.0}}}}))
    with pytest.raises(ConfigError) as exc:
        P.load_params(f)
    assert "k5" in str(exc.value) and "bad.yaml" in str(exc.value)


@pytest.mark.parametrize("group,key,value", [
    ("position", "alpha_p", "fast"), ("position", "k1", [1.0, 2.0]), ("position", "k1", [1.0, "a", 2.0]),
    ("attitude", "qr_inertia", 1), ("attitude", "k4", True), ("vehicle", "mass", None), ("plant", "ground", "yes"),
])
def test_wrong_type_names_the_field(group, key, value):
    with pytest.raises(ConfigError) as exc:
        P.params_from_dict({group: {key: value}})
    assert f"{group}.{key}" in str(exc.value)


@pytest.mark.parametrize("group,key,value", [
    ("position", "alpha_p", 0.0), ("position", "alpha_p", -1.0), ("vehicle", "mass", -1.0),
    ("attitude", "k4", 0.0), ("plant", "rate_hz", 100.0), ("position", "k2", [0.8, 0.8, -0.1]),
    ("position", "u_bar", float("nan")), ("position", "u_bar", float("inf")), ("plant", "motor_time_constant", 2.0),
])
def test_out_of_range_names_the_field(group, key, value):
    with pytest.raises(ConfigError) as exc:
        P.params_from_dict({group: {key: value}})
    assert f"{group}.{key}" in str(exc.value)


def test_replace_validates_overrides():
    p = P.Params()
    assert P.replace(p, position={"alpha_p": 0.5}).position.alpha_p == 0.5
    with pytest.raises(ConfigError, match="alpha_p"):
        P.replace(p, position={"alpha_p": -0.5})
    with pytest.raises(ConfigError, match="nope"):
        P.replace(p, position={"nope": 1.0})


# ----------------------------------------------------------------------------------------------
# the paper's conditions

@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 2.0), st.floats(0.1, 5.0), st.floats(0.01, 1.0), st.floats(1e-3, 0.5))
def test_proposition1_detected_above_the_bound_and_not_below(a0, u_bar, du, margin):
    g = 9.81
    bound = (g - a0 - u_bar - du) / 2
    base = P.replace(P.Params(), position={"u_bar": u_bar, "delta_u_bar": du})
    for k2z, violated in ((bound + margin, True), (bound - margin, False)):
        if k2z <= 0:
            continue
        p = dataclasses.replace(base, position=dataclasses.replace(base.position, k2=(0.8, 0.8, k2z)))
        rep = P.check_conditions(p, a0)
        assert rep.prop1_bound == pytest.approx(bound)
        hits = [v for v in rep.violations if "Proposition 1" in v]
        assert bool(hits) == violated
        if violated:
            assert "k2[2]" in hits[0]


def test_assumptions_1_and_2_detected():
    p = P.Params()
    assert any("Assumption 1" in v for v in P.check_conditions(p, 10.0).violations)
    p2 = P.replace(p, position={"u_bar": 9.7})
    assert any("Assumption 2" in v and "u_bar" in v for v in P.check_conditions(p2, 0.2).violations)


pos = st.floats(1e-3, 100.0)


@settings(max_examples=200, deadline=None)
@given(pos, pos, st.floats(1e-4, 1.0), pos, pos)
def test_hurwitz_roots_in_the_left_half_plane_for_positive_gains(k3, k4, J, k1, k2):
    p = P.Params(vehicle=P.VehicleParams(inertia=(J, J, 2 * J)),
                 position=P.PositionGains(k1=(k1,) * 3, k2=(k2,) * 3),
                 attitude=P.AttitudeGains(k3=k3, k4=k4))
    for (r1, r2), Ji in zip(P.hurwitz_attitude_roots(p), p.vehicle.inertia):
        for r in (r1, r2):
            assert r.real < 0
            # a root of (43): 2 J s^2 + (1 + k3 k4) s + (2 k4 + J k3)
            val = 2 * Ji * r * r + (1 + k3 * k4) * r + (2 * k4 + Ji * k3)
            assert abs(val) <= 1e-7 * (2 * Ji * abs(r) ** 2 + (1 + k3 * k4) * abs(r) + 2 * k4 + Ji * k3)
        np.testing.assert_allclose(sorted(np.roots([2 * Ji, 1 + k3 * k4, 2 * k4 + Ji * k3]), key=lambda z: (z.real, z.imag)),
                                   sorted([r1, r2], key=lambda z: (z.real, z.imag)), rtol=1e-6, atol=1e-9)
    for r1, r2 in P.hurwitz_position_roots(p):
        for r in (r1, r2):
            assert r.real < 0
            assert abs(r * r + 2 * k2 * r + k1 * k2) <= 1e-7 * (abs(r) ** 2 + 2 * k2 * abs(r) + k1 * k2)


def test_hurwitz_violation_detected_for_non_positive_gains():
    """Built directly (bypassing field validation) to check that the condition check itself can fail."""
    p = dataclasses.replace(P.Params(), attitude=P.AttitudeGains(k3=0.4, k4=-3.0))
    assert any("Hurwitz (43)" in v for v in P.check_conditions(p, 0.2).violations)
    p = dataclasses.replace(P.Params(), position=P.PositionGains(k1=(0.8, -0.8, 0.8)))
    assert any("Hurwitz (45), axis y" in v for v in P.check_conditions(p, 0.2).violations)


# ----------------------------------------------------------------------------------------------
# the loop of the controller actually flown

def _radii(rep):
    return np.array([rep.details[f"rho_{loop}_{ax}"] for loop in ("position", "attitude") for ax in "xyz"])


def test_observer_loop_is_analysed_with_its_own_gains():
    """Observer: the same laws with the disturbance observer, i.e. the first-order filter of time constant 1/L."""
    s = load_scenario("case2")
    prop = P.check_conditions(s.params, s.a0_bar(), "proposed")
    obs = P.check_conditions(s.params, s.a0_bar(), "observer")
    assert "1.667 s" in obs.details["loop"] and "0.5 s" in obs.details["loop"]
    assert not np.allclose(_radii(prop), _radii(obs), rtol=0, atol=1e-4)
    assert abs(prop.details["rho_attitude_x"] - obs.details["rho_attitude_x"]) > 1e-3
    # ... and they are exactly the proposed loop's with alpha = 1/L (the observer's discrete equivalence)
    same = P.replace(s.params, position={"alpha_p": 1 / s.params.observer.l_p},
                     attitude={"alpha_a": 1 / s.params.observer.l_a})
    np.testing.assert_allclose(_radii(P.check_conditions(same, s.a0_bar(), "proposed")), _radii(obs), rtol=1e-12)
    # the observer's gains move its radii, not the proposed loop's
    other = P.replace(s.params, observer={"l_a": 8.0})
    assert P.check_conditions(other, s.a0_bar(), "proposed").details == prop.details
    assert P.check_conditions(other, s.a0_bar(), "observer").details["rho_attitude_x"] != obs.details["rho_attitude_x"]


def test_nonsingular_loop_has_no_estimator():
    s = load_scenario("case1")
    rep = P.check_conditions(s.params, s.a0_bar(), "nonsingular")
    assert "no estimator" in rep.details["loop"]
    # the 2-state loops: equal to the proposed analysis with the estimators switched off
    off = P.replace(s.params, position={"estimator": False}, attitude={"estimator": False})
    np.testing.assert_allclose(_radii(rep), _radii(P.check_conditions(off, s.a0_bar(), "proposed")), rtol=1e-12)
    assert rep.details["rho_attitude_x"] != P.check_conditions(s.params, s.a0_bar(), "proposed").details["rho_attitude_x"]
    # the estimator's time constants do not enter it
    other = P.replace(s.params, position={"alpha_p": 0.05}, attitude={"alpha_a": 0.05})
    assert P.check_conditions(other, s.a0_bar(), "nonsingular").details == rep.details
    # Proposition 1 without the saturated estimate: kappa_2z < (g - a0_bar) / 2
    assert rep.prop1_bound == pytest.approx((9.81 - s.a0_bar()) / 2)


def test_pid_loop_is_explicitly_not_analysed():
    s = load_scenario("case2")
    rep = P.check_conditions(s.params, s.a0_bar(), "pid")
    assert "not analysed" in rep.details["loop"]
    assert not any(k.startswith("rho") for k in rep.details)


# ----------------------------------------------------------------------------------------------
# round trips

def _variants():
    yield P.Params()
    for n in ("paper-sim", "paper-experiment", "paper-experiment-printed"):
        yield load_preset(n)
    yield P.replace(P.Params(), position={"k2": [0.3, 0.4, 0.123456789012345]}, attitude={"qr_inertia": False},
                    plant={"torque_disturbance": [1e-3, -2e-3, 0.0], "ground": False})


@pytest.mark.parametrize("i", range(5))
def test_flatten_unflatten_round_trip(i):
    p = list(_variants())[i]
    flat = P.flatten(p)
    assert all("." in k for k in flat)
    assert P.params_from_dict(P.unflatten(flat)) == p


@pytest.mark.parametrize("i", range(5))
def test_dump_load_round_trip(tmp_path, i):
    p = list(_variants())[i]
    f = tmp_path / "p.yaml"
    f.write_text(P.dump_params(p))
    assert P.load_params(f) == p
    # the flat dotted layout `ros2 param dump` writes loads to the same parameters
    h = tmp_path / "flat.yaml"
    h.write_text(yaml.safe_dump({"/**": {"ros__parameters": P.flatten(p)}}))
    assert P.load_params(h) == p


def test_unflatten_rejects_undotted_names():
    with pytest.raises(ConfigError, match="mass"):
        P.unflatten({"mass": 1.0})


def test_malformed_yaml_is_a_config_error(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text("/**:\n  ros__parameters:\n    position: {k1: [1, 2\n")
    with pytest.raises(ConfigError, match="m.yaml"):
        P.load_params(f)
    with pytest.raises(ConfigError, match="ros__parameters"):
        f.write_text("position: {k1: 1}\n")
        P.load_params(f)
