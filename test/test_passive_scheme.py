# SPDX-License-Identifier: Apache-2.0
"""The passive scheme: no controller, estimator, mixer or diagnostic reads the fault vector.

Only the plant (which applies it), the recorder and the analysis may. Checked on the real nodes'
subscriptions (the nodes are built with a private context and their inputs subscribed as at
start) and on the core modules' source (the fault vector never enters them by name).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState

from nodekit import ctx, make  # noqa: F401  (ctx is a fixture)
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.fault_estimator import FaultEstimatorNode
from vtolft_ros.nodes.position_controller import PositionControllerNode

FAULT_TOPICS = {"fault", "fault_active", "disturbance/force", "disturbance/torque", "rotor_thrust", "ground_truth/odometry"}
CORE = Path(__file__).resolve().parents[1] / "vtolft_ros" / "core"


@pytest.mark.parametrize("cls", [PositionControllerNode, AttitudeControllerNode, FaultEstimatorNode])
def test_no_controller_or_diagnostic_subscribes_to_the_fault_or_the_truth(ctx, cls):  # noqa: F811
    node = make(cls, ctx, scenario="case2")
    try:
        node._start()
        if cls is FaultEstimatorNode:   # the check itself catches a reader of the fault vector
            probe = node.create_subscription(JointState, "fault_active", lambda m: None, 1)
            assert {s.topic_name for s in node.subscriptions if s.topic_name.lstrip("/") in FAULT_TOPICS}
            node.destroy_subscription(probe)
        topics = {s.topic_name for s in node.subscriptions}
        assert topics, "the node subscribed to nothing: the check would be empty"
        read = {t for t in topics if t.lstrip("/") in FAULT_TOPICS}
        assert not read, f"{cls.__name__} reads {read}"
    finally:
        node.destroy_node()


def test_fault_estimator_reads_only_the_controllers_outputs_and_the_state(ctx):  # noqa: F811
    node = make(FaultEstimatorNode, ctx, scenario="case2")
    try:
        node._start()
        assert {s.topic_name for s in node.subscriptions} == {
            "/rotor_thrust_cmd", "/attitude_controller/estimate", "/position_controller/estimate", "/odometry"}
    finally:
        node.destroy_node()


@pytest.mark.parametrize("module", ["attitude_control", "position_control", "mixer", "estimator", "observer", "pid",
                                    "command_filter", "controllers", "fault_estimator"])
def test_core_control_and_diagnosis_never_take_the_fault_vector(module):
    """No parameter or name 'fault' (the plant's input) in the control/diagnosis code."""
    tree = ast.parse((CORE / f"{module}.py").read_text())
    names = {n.arg for n in ast.walk(tree) if isinstance(n, ast.arg)}
    names |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    names |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not {x for x in names if x in ("fault", "faults", "fault_vector", "fault_events", "thrust_actual")}
