# SPDX-License-Identifier: Apache-2.0
"""Realism through the ROS loop: measured odometry in lockstep equals the in-process run; gusts, intermittent
faults and a controller model error recorded in the bag; controllers' model.* parameters vs the plant's vehicle.*."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter

from nodekit import ctx, make, nodes  # noqa: F401  (ctx and nodes are fixtures)
from test_realism import expected_wind
from vtolft_ros.analysis import analyze_bag
from vtolft_ros.analysis.analyze import Options
from vtolft_ros.analysis.rundata import load_run
from vtolft_ros.core import params as P
from vtolft_ros.core.scenario import config_dir, load_scenario
from vtolft_ros.core.sensors import PROFILES
from vtolft_ros.core.simulation import run_metrics, simulate
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.plant_simulator import PlantSimulatorNode
from vtolft_ros.nodes.position_controller import PositionControllerNode

PY = sys.executable


def vtolft(*args, timeout=300):
    return subprocess.run([PY, "-m", "vtolft_ros.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_lockstep_with_mocap_sensors_equals_in_process_and_analysis_uses_the_truth(tmp_path):
    """`vtolft run case2 --sensors mocap --mode lockstep` = `vtolft sim case2 --sensors mocap` (same seeded
    noise) within 1e-6 m, for the true and the measured state; the analysis' metrics are the true state's."""
    out = tmp_path / "run"
    r = vtolft("run", "case2", "--sensors", "mocap", "--mode", "lockstep", "--duration", "6", "--out", str(out),
               "--json", "--no-progress", "--no-report")
    assert r.returncode == 0, r.stderr[-3000:]
    res = simulate(load_scenario("case2").with_sensors(PROFILES["mocap"]), duration=6.0)
    rd = load_run(out / "bag")
    assert len(rd.pos["t"]) == len(res.pos["t"]) == 720 and len(rd.att["t"]) == 1200
    for series, key in ((rd.pos, "p"), (rd.pos, "p_meas"), (rd.pos, "v_meas")):
        assert np.abs(series[key] - res.pos[key]).max() < 1e-6, key
    for key in ("q", "q_meas", "w_meas"):
        assert np.abs(rd.att[key] - res.att[key]).max() < 1e-6, key
    assert np.abs(rd.pos["p_meas"] - rd.pos["p"]).max() > 1e-4      # the controllers did get a measurement
    info = json.loads((out / "bag" / "vtolft_run.json").read_text())
    assert info["sensors"]["profile"] == "mocap"
    # `vtolft analyze`: metrics on the true state (a window from 2 s, the run being 6 s)
    a, _ = analyze_bag(out / "bag", Options(steady_state_start=2.0))
    truth = run_metrics(res.pos, res.att, 2.0, 0.1, 1.0)
    meas = run_metrics({**res.pos, "p": res.pos["p_meas"]}, res.att, 2.0, 0.1, 1.0)
    assert a["rmse_m"] == pytest.approx(truth["rmse_m"], rel=1e-6) and a["rmse_m"] != pytest.approx(meas["rmse_m"],
                                                                                                   rel=1e-6)
    assert a["realism"]["state_source"] == "ground_truth/odometry"
    assert a["realism"]["rmse_measured_m"] == pytest.approx(meas["rmse_m"], rel=1e-6)


@pytest.mark.slow
def test_composed_run_with_gusts_intermittent_faults_and_mass_error(tmp_path):
    """One composed lockstep run of a Case II variant with a 1-cosine and a sinusoidal gust, listed-window and
    periodic faults, a 20 % controller mass error and a scenario-defined sensor section: the bag's wind and
    faults are the schedule, the run equals the in-process one, the bag metadata and the report name the
    mismatch."""
    data = P.read_yaml(config_dir() / "scenarios" / "case2.yaml")
    data.update(name="case2-realism-test", duration=6.5, steady_state_start=2.0,
                faults=[{"t": 1.0, "value": [0.0, 0.0, 0.1, 0.15]},
                        {"windows": [[2.0, 3.0], [3.5, 4.0]], "value": [0.3, 0.0, 0.1, 0.15]},
                        {"t": 4.5, "value": [0.3, 0.0, 0.1, 0.15], "period": 0.5, "duty": 0.4, "until": 6.0}],
                model_error={"mass": 1.2}, sensors={"profile": "mocap", "seed": 4, "latency_steps": 6})
    data["wind"]["gusts"] = [{"type": "1-cosine", "amplitude": [0.0, 2.0, 0.0], "length": 8.0, "speed": 4.0,
                              "start": 1.0},
                             {"type": "sine", "amplitude": [1.0, 0.0, 0.0], "period": 1.5, "start": 2.0, "end": 6.0}]
    path = tmp_path / "case2-realism-test.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    r = vtolft("run", str(path), "--composed", "--out", str(out), "--json", "--no-progress", "--no-report")
    assert r.returncode == 0, r.stderr[-3000:]
    sc = load_scenario(str(path))
    res = simulate(sc)
    rd = load_run(out / "bag")
    assert np.abs(rd.pos["p"] - res.pos["p"]).max() < 1e-6
    assert np.abs(rd.pos["p_meas"] - res.pos["p_meas"]).max() < 1e-6
    # wind_active: the scheduled mean + the seeded turbulence + the gusts, at every position tick
    assert np.abs(rd.att["wind"] - expected_wind(sc, rd.att["wind_t"])).max() < 1e-12
    ev = sc.fault_events()
    assert len(ev) == 2 + 4 + 6
    assert [(round(t, 6), tuple(v)) for t, v in rd.faults] == [(round(t, 6), v) for t, v in ev]
    info = json.loads((out / "bag" / "vtolft_run.json").read_text())
    assert info["model_error"] == {"mass": 1.2}
    assert info["vehicle_model"]["mass"] == pytest.approx(1.254) and info["vehicle_truth"]["mass"] == 1.045
    assert [g["type"] for g in info["gusts"]] == ["OneCosineGust", "SineGust"]
    params = yaml.safe_load((out / "params" / "loop.yaml").read_text())
    ns = "/vtol"
    assert params[f"{ns}/plant_simulator"]["ros__parameters"]["vehicle"]["mass"] == 1.045
    assert params[f"{ns}/position_controller"]["ros__parameters"]["model"]["mass"] == pytest.approx(1.254)
    assert "vehicle" not in params["/**"]["ros__parameters"] and "model" not in params["/**"]["ros__parameters"]
    from vtolft_ros.analysis import write_report
    report = write_report(out / "bag", out / "report", figures=False).read_text()
    assert "mass x1.2 (+20 %)" in report and "ground_truth/odometry" in report


# ------------------------------------------------------------------------------------------------
# model.* on the controllers, vehicle.* on the plant

def _set_via_service(node, name, value):
    """What `ros2 param set <node> <name> <value>` does: the node's set_parameters service callback."""
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    return node._parameter_service._set_parameters_callback(req, SetParameters.Response()).results[0]


def test_controllers_declare_their_model_and_the_plant_the_vehicle(nodes):
    pos = nodes(PositionControllerNode, scenario="case2-mass-error")
    att = nodes(AttitudeControllerNode, scenario="case2-mass-error")
    plant = nodes(PlantSimulatorNode, scenario="case2-mass-error")
    for ctrl in (pos, att):
        assert ctrl.get_parameter("model.mass").value == pytest.approx(1.254)
        assert not ctrl.has_parameter("vehicle.mass")
        assert "nominal model" in ctrl.describe_parameter("model.mass").description
        assert ctrl.params.vehicle.mass == pytest.approx(1.254)      # what its control law uses
    assert plant.get_parameter("vehicle.mass").value == 1.045 and not plant.has_parameter("model.mass")
    assert plant.plant.m == 1.045


def test_runtime_vehicle_parameter_on_a_controller_is_refused_and_model_changes_only_that_controller(nodes):
    pos = nodes(PositionControllerNode, scenario="case2")
    att = nodes(AttitudeControllerNode, scenario="case2")
    plant = nodes(PlantSimulatorNode, scenario="case2")
    # vehicle.mass on a controller: refused with the reason (not declared there: the vehicle is the plant's)
    res = _set_via_service(att, "vehicle.mass", 2.0)
    assert not res.successful
    assert "vehicle.mass" in res.reason and "plant_simulator" in res.reason and "model.mass" in res.reason
    with pytest.raises(ParameterNotDeclaredException):
        att.set_parameters([Parameter("vehicle.mass", value=2.0)])
    # model.mass: accepted; the parameter is this controller's nominal model (its name and its description say so)
    res = _set_via_service(pos, "model.mass", 1.3)
    assert res.successful, res.reason
    assert pos.take_pending_params().vehicle.mass == 1.3
    assert att.params.vehicle.mass == 1.045 and plant.plant.m == 1.045
    assert plant.get_parameter("vehicle.mass").value == 1.045
    # and still validated: a model the paper's conditions reject is refused, the old value kept
    bad = _set_via_service(att, "model.inertia", 1e-9)
    assert not bad.successful


def test_a_params_file_vehicle_group_still_starts_a_controller_as_its_model(nodes):
    """The presets (config/*.yaml) hold a `vehicle` group: a controller takes it as the vehicle its model is
    built from (times the scenario's model_error)."""
    pos = nodes(PositionControllerNode, **{"scenario": "case2-mass-error", "vehicle.mass": 1.5})
    assert pos.get_parameter("model.mass").value == pytest.approx(1.8)
    pos2 = nodes(PositionControllerNode, **{"scenario": "case2-mass-error", "vehicle.mass": 1.5, "model.mass": 1.1})
    assert pos2.get_parameter("model.mass").value == 1.1
