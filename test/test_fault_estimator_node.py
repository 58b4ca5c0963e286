# SPDX-License-Identifier: Apache-2.0
"""The fault_estimator node's handlers, in-process (nodekit: own context, not spun, recording publishers).

Inputs arrive per topic in any interleaving; the node must compute each attitude tick, in stamp
order, with the odometry of that stamp and the position estimate of the latest position tick at or
before it, i.e. exactly what core.fault_estimator computes from the same inputs.
"""

from __future__ import annotations

import math
import random

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from nodekit import ctx, make  # noqa: F401  (ctx is a fixture)
from vtolft_ros.core.fault_estimator import make_fault_estimator
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.nodes.fault_estimator import FaultEstimatorNode


def _stamp(t_ns):
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def cmd(t_ns, f):
    m = JointState()
    m.header.stamp = _stamp(t_ns)
    m.effort = [float(x) for x in f]
    return m


def vec(t_ns, v):
    m = Vector3Stamped()
    m.header.stamp = _stamp(t_ns)
    m.vector.x, m.vector.y, m.vector.z = v
    return m


def odom(t_ns, q):
    m = Odometry()
    m.header.stamp = _stamp(t_ns)
    m.pose.pose.position.z = 1.0
    o = m.pose.pose.orientation
    o.w, o.x, o.y, o.z = q
    return m


def _inputs(n_att):
    """Synthetic loop inputs at the lockstep stamps: attitude ticks (200 Hz), position ticks (120 Hz)."""
    rng = random.Random(3)
    att, pos = [], []
    for k in range(n_att):
        t_ns = k * 5_000_000
        a = 0.05 * math.sin(0.01 * k)
        q = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)
        f = tuple(2.6 + 0.3 * math.sin(0.02 * k + i) + (0.8 if (i == 0 and k > 300) else 0.0) for i in range(4))
        tau = (rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.01, 0.01))
        att.append((t_ns, f, tau, q))
    for j in range(int(n_att * 120 / 200) + 1):
        pos.append((int(round(j * 1e9 / 120)), (0.1, -0.1, -1.0 if j > 200 else 0.0)))
    return att, pos


def _reference(att, pos, params):
    fe = make_fault_estimator("proposed", params)
    out = []
    for t_ns, f, tau, q in att:
        u = [u for s, u in pos if s <= t_ns + 1000][-1]
        out.append(fe.step(t_ns * 1e-9, f, tau, u, q))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_lockstep_node_equals_the_core_whatever_the_arrival_order(ctx, seed):  # noqa: F811
    node = make(FaultEstimatorNode, ctx, scenario="case2")
    try:
        node._start()
        att, pos = _inputs(500)
        msgs = []
        for t_ns, f, tau, q in att:
            msgs += [(t_ns, 0, node.on_cmd, cmd(t_ns, f)), (t_ns, 1, node.on_att_est, vec(t_ns, tau)),
                     (t_ns, 2, node.on_odometry, odom(t_ns, q))]
        msgs += [(t_ns, 3, node.on_pos_est, vec(t_ns, u)) for t_ns, u in pos]
        # per-topic order is kept (DDS does), the interleaving of topics is random within a window
        rng = random.Random(seed)
        by_topic = {}
        for m in sorted(msgs, key=lambda m: m[0]):
            by_topic.setdefault(m[1], []).append(m)
        order = sorted(msgs, key=lambda m: m[0] + rng.uniform(0, 30e6))
        idx = {k: 0 for k in by_topic}
        for m in order:                      # replay: the next message of that topic, in topic order
            k = m[1]
            _t, _k, handler, msg = by_topic[k][idx[k]]
            idx[k] += 1
            handler(msg)
        ref = _reference(att, pos, load_scenario("case2").params)
        pub = node.pub_est.msgs
        every = 4                             # 200 Hz / 50 Hz
        assert len(pub) >= len(att) // every - 8   # the last ticks may still wait for their position estimate
        for i, m in enumerate(pub):
            r = ref[i * every]
            assert tuple(m.position) == pytest.approx(r.v, abs=1e-12)
            assert tuple(m.effort) == pytest.approx(r.confidence, abs=1e-12)
        assert max(pub[-1].position) > 0.1 and node.guard.total.get("rotor_thrust_cmd", 0) == 0
    finally:
        node.destroy_node()


def test_bad_inputs_are_rejected_and_counted_not_computed(ctx):  # noqa: F811
    node = make(FaultEstimatorNode, ctx, scenario="case2")
    try:
        node._start()
        node.on_cmd(cmd(0, (math.nan, 1.0, 1.0, 1.0)))
        node.on_cmd(cmd(0, (1.0, 1.0)))
        node.on_att_est(vec(0, (math.inf, 0.0, 0.0)))
        node.on_pos_est(vec(0, (0.0, math.nan, 0.0)))
        assert node.guard.total["rotor_thrust_cmd"] == 2
        assert node.guard.total["attitude_controller/estimate"] == 1
        assert node.guard.total["position_controller/estimate"] == 1
        assert node.pub_est.msgs == [] and node.fe.n == 0
    finally:
        node.destroy_node()


def test_the_node_is_idle_for_a_controller_without_estimates(ctx):  # noqa: F811
    node = make(FaultEstimatorNode, ctx, scenario="case2", controller="pid")
    try:
        node._start()
        assert node.fe is None and not list(node.subscriptions)
    finally:
        node.destroy_node()


def test_a_lagging_node_gets_topics_in_bursts_and_still_computes_every_tick(ctx):  # noqa: F811
    """Under load the loop runs seconds ahead of this node (it never waits for it): its queued inputs
    then arrive per topic in bursts (here: 4 s of odometry and position estimates before any rotor
    command). No tick may be lost for want of an input the node dropped."""
    node = make(FaultEstimatorNode, ctx, scenario="case2")
    try:
        node._start()
        att, pos = _inputs(800)
        for t_ns, u in pos:
            node.on_pos_est(vec(t_ns, u))
        for t_ns, _f, _tau, q in att:
            node.on_odometry(odom(t_ns, q))
        for t_ns, f, tau, _q in att:
            node.on_cmd(cmd(t_ns, f))
            node.on_att_est(vec(t_ns, tau))
        assert node.fe.n == len(att) and node.skipped == 0
        ref = _reference(att, pos, load_scenario("case2").params)
        assert tuple(node.pub_est.msgs[-1].position) == pytest.approx(ref[(len(att) - 1) // 4 * 4].v, abs=1e-12)
    finally:
        node.destroy_node()
