# SPDX-License-Identifier: Apache-2.0
"""The runtime contract, in-process: the latched run status the orchestrator waits for, the
parameters each node declares (only the groups it uses, runtime options from the schema), and the
one params-file writer giving each node only what it declares."""

from __future__ import annotations

import math

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from sensor_msgs.msg import JointState

from nodekit import ctx, nodes, stamp  # noqa: F401  (ctx and nodes are fixtures)
from vtolft_ros import topics as T
from vtolft_ros.core import params as P
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.errors import ConfigError
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.common import StartupError
from vtolft_ros.nodes.fault_estimator import FaultEstimatorNode
from vtolft_ros.nodes.plant_simulator import PlantSimulatorNode
from vtolft_ros.nodes.position_controller import PositionControllerNode

CLASSES = {"plant_simulator": PlantSimulatorNode, "position_controller": PositionControllerNode,
           "attitude_controller": AttitudeControllerNode, "fault_estimator": FaultEstimatorNode}


# ------------------------------------------------------------------------------------------------
# the status codec and the plant's end report

_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=20)
_topic = st.text("abcdefghijklmnopqrstuvwxyz_/", min_size=1, max_size=12)


@given(reason=_text, t=st.floats(0.0, 1e6), crashed=st.one_of(st.none(), _text.filter(bool)),
       code=st.integers(0, 255), wall=st.one_of(st.none(), st.floats(1e-6, 1e6)), keep_up=st.booleans(),
       sup=st.dictionaries(_topic, st.integers(0, 10**9), max_size=3))
def test_status_values_round_trip_exactly(reason, t, crashed, code, wall, keep_up, sup):
    rep = {"state": T.ENDED, "end_reason": reason, "t": t, "crashed": crashed, "exit_code": code,
           "loop_wall_s": wall, "cannot_keep_up": keep_up, "superseded": sup}
    pairs = T.status_values(rep)
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in pairs)
    back = T.parse_status(pairs)
    assert back.pop("superseded", {}) == sup
    rep.pop("superseded")
    assert back == rep          # floats exact (repr), None and booleans kept


def _last_status(node) -> dict:
    msg = node.pub_status.msgs[-1]
    return T.parse_status((kv.key, kv.value) for kv in msg.values)


def test_plant_reports_waiting_then_its_end_on_the_latched_status(nodes):
    n = nodes(PlantSimulatorNode, stall_timeout=0.5)
    # the publisher is latched (a late subscriber, the orchestrator or `ros2 topic echo`, gets the state)
    assert T.PLANT_STATUS.latched
    n.publish_status(T.WAITING, "waiting")        # the constructor's went to the real publisher
    assert _last_status(n)["state"] == T.WAITING
    n.started = True
    n.run_ticks()                                 # tick 0: waits for the rotor command
    import time
    n._last_progress = (time.monotonic() - 5.0, 0)
    n.check_stall()
    rep = _last_status(n)
    assert rep["state"] == T.ENDED and rep["exit_code"] == 4 and n.exit_code == 4
    assert rep["end_reason"].startswith("stalled") and rep["t"] == 0.0 and rep["crashed"] is None
    assert rep["end_reason"] == n.end_report["end_reason"]
    assert n.pub_status.msgs[-1].level == b"\x02"


def test_plant_end_report_of_a_completed_run_has_the_sim_time_reached(nodes):
    n = nodes(PlantSimulatorNode, duration=0.01, scenario="hover")
    n.started = True
    n.run_ticks()
    while not n.finished:                         # serve each attitude tick's command
        t_ns = int(round(n.k * n.dt * 1e9))
        m = JointState()
        m.header.stamp = stamp(t_ns)
        m.effort = [2.6] * 4
        n.on_cmd(m)
    rep = _last_status(n)
    assert rep["state"] == T.ENDED and rep["end_reason"] == "completed" and rep["exit_code"] == 0
    assert math.isclose(rep["t"], 0.01, abs_tol=1e-9) and rep["cannot_keep_up"] is False


# ------------------------------------------------------------------------------------------------
# each node declares only the groups it uses, and its options with their schema

def _core_declared(node) -> set:
    return {k for k in node._parameters if "." in k and not k.startswith("qos_overrides.")}


@pytest.mark.parametrize("name", list(CLASSES))
@pytest.mark.parametrize("controller", ["proposed", "observer", "pid"])
def test_each_node_declares_exactly_the_core_groups_it_uses(nodes, name, controller):
    n = nodes(CLASSES[name], controller=controller, scenario="hover")
    va = P.vehicle_name(name)
    want = {va + k[len("vehicle"):] if k.startswith("vehicle.") else k for k in P.node_keys(name, controller)}
    assert _core_declared(n) == want
    # the plant flies the truth; it never sees a controller's gains
    groups = {k.partition(".")[0] for k in want}
    if name == "plant_simulator":
        assert groups == {"vehicle", "plant", "position", "attitude"} and "position.k1" not in want
    else:
        assert "plant" not in groups and "vehicle" not in groups
    assert ("pid" in groups) == (controller == "pid" and name.endswith("_controller"))


def test_undeclared_groups_of_a_params_file_are_taken_into_the_parameter_set(nodes):
    # a whole preset given to the plant: the controllers' gains are not its parameters, but its
    # parameter set (checked against the paper's conditions) holds them
    n = nodes(PlantSimulatorNode, scenario="hover", **{"position.alpha_p": 0.3, "pid.vel_max": 4.0})
    assert not n.has_parameter("position.alpha_p") and n.params.position.alpha_p == 0.3
    assert n.params.pid.vel_max == 4.0
    n.check_unknown_parameters()                  # core names: not a typo
    bad = nodes(PlantSimulatorNode, scenario="hover", **{"position.alpha_pp": 0.3})
    with pytest.raises(StartupError, match=r"position\.alpha_pp \(did you mean position\.alpha_p\?\)"):
        bad.check_unknown_parameters()


def test_runtime_options_are_declared_read_only_with_unit_and_range(nodes):
    n = nodes(PlantSimulatorNode, scenario="hover")
    d = n.describe_parameter("stall_timeout")
    assert d.read_only and "[s]" in d.description and "range (0, 1e+06]" in d.description
    assert d.floating_point_range[0].from_value == 0.0 and d.floating_point_range[0].to_value == 1e6
    assert n.describe_parameter("wait_subscribers").integer_range[0].to_value == 1000
    assert "one of: 'lockstep', 'realtime'" in n.describe_parameter("mode").additional_constraints
    assert n.plant_options.duration == load_scenario("hover").duration      # the scenario's default
    a = nodes(AttitudeControllerNode, scenario="hover", failsafe_descent_rate=0.4)
    assert a.descent_rate == 0.4 and "[m/s]" in a.describe_parameter("failsafe_descent_rate").description


@pytest.mark.parametrize("opts, match", [({"mode": "fast"}, r"mode = 'fast': must be one of 'lockstep', 'realtime'"),
                                         ({"clock_rate": 0.0}, r"clock_rate = 0\.0: must be > 0\.0 Hz"),
                                         ({"recorder_pid": -1}, r"recorder_pid = -1: must be >= 0")])
def test_a_bad_option_stops_the_node_with_the_schemas_reason(nodes, opts, match):
    with pytest.raises(StartupError, match=match):
        nodes(PlantSimulatorNode, scenario="hover", **opts)


# ------------------------------------------------------------------------------------------------
# the one params-file writer

def _overrides(path, node: str, ns: str = T.DEFAULT_NAMESPACE) -> dict:
    """The flat ROS parameters a params file gives ``node`` (its ``/**`` and own sections)."""
    doc = yaml.safe_load(path.read_text())
    out = {}
    for key in ("/**", f"{ns}/{node}"):
        rp = (doc.get(key) or {}).get("ros__parameters", {})
        for k, v in rp.items():
            if isinstance(v, dict):
                out.update({f"{k}.{n}": x for n, x in v.items()})
            else:
                out[k] = v
    return out


@pytest.mark.parametrize("composed", [False, True])
def test_each_params_file_holds_exactly_what_its_node_declares(nodes, tmp_path, composed):
    from vtolft_ros.orchestrate import write_node_params
    sc = load_scenario("case2")
    paths = write_node_params(tmp_path, sc, "proposed", "realtime", time_scale=0.5, composed=composed,
                              diagnosis=True)
    for name, cls in CLASSES.items():
        given = _overrides(paths["loop" if composed else name], name)
        given.pop("use_sim_time")
        n = nodes(cls, **given)
        n.check_unknown_parameters()
        # everything in the file is declared (nothing is given to a node that does not use it), and every
        # core parameter the node declares is in the file (its values are the run's, not a default)
        assert set(given) <= set(n._parameters), (name, set(given) - set(n._parameters))
        assert _core_declared(n) <= set(given), (name, _core_declared(n) - set(given))
        assert n.time_scale == 0.5        # every loop node runs its realtime timers at the run's time scale
    assert n.params.diagnosis.enabled is True


def test_the_writer_refuses_an_option_the_node_does_not_have_or_a_bad_value():
    sc = load_scenario("hover")
    with pytest.raises(ConfigError, match="position_controller: no runtime option 'stall_timeout'"):
        P.node_parameters("position_controller", sc.params, "proposed", {"stall_timeout": 5.0})
    with pytest.raises(ConfigError, match=r"stall_timeout = -1\.0: must be > 0\.0 s"):
        P.node_parameters("plant_simulator", sc.params, "proposed", {"stall_timeout": -1.0})


def test_dump_params_is_the_writer_and_loads_back(tmp_path):
    p = P.replace(P.Params(), position={"alpha_p": 0.3})
    f = P.write_params_file(tmp_path / "p.yaml", {"/**": P.flatten(p)})
    assert f.read_text() == P.dump_params(p)
    assert P.load_params(f) == p


def test_vtolft_shows_the_runs_warnings_on_stderr(capsys):
    """The orchestrator reports through its logger; the command line shows what it reports on stderr."""
    import logging

    from vtolft_ros.cli import main
    assert main(["list"]) == 0
    capsys.readouterr()
    logging.getLogger("vtolft_ros.orchestrate").warning("vtolft: warning: plant_simulator: odometry stale")
    assert capsys.readouterr().err == "vtolft: warning: plant_simulator: odometry stale\n"


def test_a_run_gets_the_packaged_fastdds_profile_unless_the_user_set_one(monkeypatch):
    """run_env (every process of `vtolft run` and the bench) and the launch file name config/fastdds_profiles.xml,
    a valid profile that makes reliable writers send heartbeats every 50 ms; a profile file the user set is kept."""
    import xml.etree.ElementTree as ET
    from vtolft_ros.orchestrate import fastdds_profile_env, run_env
    from vtolft_ros.resources import config_dir
    for k in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        monkeypatch.delenv(k, raising=False)
    path = run_env(7)["FASTRTPS_DEFAULT_PROFILES_FILE"]
    assert path == str(config_dir() / "fastdds_profiles.xml")
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    pub = ET.parse(path).getroot().find("p:publisher", ns)
    assert pub.get("is_default_profile") == "true"
    hb = pub.find("p:times/p:heartbeatPeriod", ns)
    assert int(hb.find("p:sec", ns).text) == 0 and int(hb.find("p:nanosec", ns).text) == 50_000_000
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", "/etc/mine.xml")
    assert fastdds_profile_env({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}) == {}
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in run_env(7)
    assert run_env(7)["FASTDDS_DEFAULT_PROFILES_FILE"] == "/etc/mine.xml"


def test_a_bag_is_incomplete_when_a_node_stopped_before_the_recorder_acknowledged_it():
    """unacknowledged_state: exit 6 (a drain that ran out) or a kill after the stop's grace while a node still
    waited make a complete bag incomplete, naming them, also when the plant had ended on its own with 6 (seen:
    such a run left a bag called complete); a node that had died on its own before the stop leaves the state."""
    from vtolft_ros.errors import NODE_EXIT_NOT_ACKNOWLEDGED as NA
    from vtolft_ros.orchestrate import unacknowledged_state
    ok = {"plant_simulator": 0, "position_controller": 0, "attitude_controller": 0, "recorder": 0}
    assert unacknowledged_state("complete", ok, {"plant_simulator": 0}, 10.0) == ("complete", [])
    codes = {**ok, "plant_simulator": NA, "position_controller": NA, "fault_estimator": -9}
    state, lacking = unacknowledged_state("complete", codes, {"plant_simulator": NA}, 10.0)
    assert lacking == ["plant_simulator", "position_controller", "fault_estimator"]
    assert state.startswith("incomplete: plant_simulator, position_controller, fault_estimator (killed while it "
                            "waited) stopped before the recorder acknowledged") and "--drain-timeout 10 s" in state
    crashed = {"plant_simulator": 0, "attitude_controller": -11}
    assert unacknowledged_state("complete", {**codes, "attitude_controller": -11}, crashed, 10.0) == ("complete", [])
    assert unacknowledged_state("recovered, truncated: x", codes, {}, 10.0) == ("recovered, truncated: x", [])
    assert unacknowledged_state("complete", {**ok, "recorder": NA}, {}, 10.0) == ("complete", [])
    # a node killed while it waited whose loop topics the bag holds up to where the run got is not lacking
    state, lacking = unacknowledged_state("complete", codes, {"plant_simulator": NA}, 10.0,
                                          covered=lambda n: n == "fault_estimator")
    assert lacking == ["plant_simulator", "position_controller"]


def test_loop_topics_cover_tells_a_bag_that_lacks_a_nodes_tail(tmp_path):
    """loop_topics_cover: a node's periodic topics up to the sim time reached (0.5 s tolerance), from the bag."""
    from vtolft_ros.bag.writer import BagWriter
    from vtolft_ros.orchestrate import loop_topics_cover
    from vtolft_ros.wire import vector3_stamped
    with BagWriter(tmp_path / "b") as w:
        for name, until in (("/vtol/rotor_thrust", 10.0), ("/vtol/attitude_controller/estimate", 4.0)):
            w.add_topic(name, "geometry_msgs/msg/Vector3Stamped", "[]")
            for k in range(int(until * 10) + 1):
                t_ns = k * 100_000_000
                w.write(name, vector3_stamped(t_ns, (0.0, 0.0, 0.0), "world"), t_ns)
    bag = tmp_path / "b"
    assert loop_topics_cover(bag, "plant_simulator", 10.0) and loop_topics_cover(bag, "plant_simulator", 10.4)
    assert not loop_topics_cover(bag, "plant_simulator", 10.6)
    assert not loop_topics_cover(bag, "attitude_controller", 10.0) and loop_topics_cover(bag, "attitude_controller", 4)
    assert not loop_topics_cover(bag, "loop", 10.0)                   # the three nodes': the estimate lacks its tail
    assert not loop_topics_cover(bag, "position_controller", 1.0)     # none of its topics in the bag
    assert not loop_topics_cover(bag, "plant_simulator", None)
