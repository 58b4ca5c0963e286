# SPDX-License-Identifier: Apache-2.0
"""``vtolft run --mode realtime --time-scale X``: every loop node gets X, not only the plant (the
controllers' realtime timers run at rate x time_scale; with 1.0 they ran at wall-clock rate while the
plant ran X times faster)."""

from __future__ import annotations

import yaml

import pytest
from nodekit import ctx, nodes  # noqa: F401  (fixtures)
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.position_controller import PositionControllerNode
from vtolft_ros.orchestrate import NODES, write_node_params


def _flat(params: dict) -> dict:
    """The ROS parameter names of a nested ros__parameters dict (groups joined with dots)."""
    out = {}
    for k, v in params.items():
        if isinstance(v, dict):
            out.update({f"{k}.{kk}": vv for kk, vv in _flat(v).items()})
        else:
            out[k] = v
    return out


@pytest.mark.parametrize("composed", [False, True])
def test_every_loop_node_gets_the_runs_time_scale(tmp_path, composed):
    paths = write_node_params(tmp_path, load_scenario("hover"), "proposed", "realtime", time_scale=0.5,
                              composed=composed)
    if composed:
        doc = yaml.safe_load(paths["loop"].read_text())
        assert doc["/**"]["ros__parameters"]["time_scale"] == 0.5
        assert all("time_scale" not in sec["ros__parameters"] for key, sec in doc.items() if key != "/**")
    else:
        for n in NODES:
            assert yaml.safe_load(paths[n].read_text())["/**"]["ros__parameters"]["time_scale"] == 0.5, n


def test_the_controllers_run_their_timers_at_the_written_time_scale(tmp_path, nodes):  # noqa: F811
    paths = write_node_params(tmp_path, load_scenario("hover"), "proposed", "realtime", time_scale=0.5)
    for cls, name in ((PositionControllerNode, "position_controller"), (AttitudeControllerNode, "attitude_controller")):
        params = _flat(yaml.safe_load(paths[name].read_text())["/**"]["ros__parameters"])
        n = nodes(cls, **{k: v for k, v in params.items() if not isinstance(v, list) or v})
        assert n.time_scale == 0.5, name


def test_a_run_gives_the_callers_ros_environment_back(tmp_path, monkeypatch):
    """Run points this process's ROS_DOMAIN_ID at the run's leased domain; after it the caller's is back
    (in the test suite, an in-process Run sent later ros2 CLI calls to the wrong domain: 7 failures)."""
    import os

    from vtolft_ros.orchestrate import Run

    before = os.environ.get("ROS_DOMAIN_ID")

    def fake_execute(self, bag, domain):
        os.environ["ROS_DOMAIN_ID"] = str(domain)      # what _execute does first
        return {"domain": domain}

    monkeypatch.setattr(Run, "_execute", fake_execute)
    got = Run(load_scenario("hover"), "proposed", "lockstep", tmp_path / "run").execute()
    assert str(got["domain"]) != before
    assert os.environ.get("ROS_DOMAIN_ID") == before
