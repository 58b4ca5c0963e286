# SPDX-License-Identifier: Apache-2.0
"""The runtime contract, in-process: the latched run status the orchestrator waits for (its codec and
the plant's reports)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st
from sensor_msgs.msg import JointState

from nodekit import ctx, nodes, stamp  # noqa: F401  (ctx and nodes are fixtures)
from vtolft_ros import topics as T
from vtolft_ros.nodes.plant_simulator import PlantSimulatorNode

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
