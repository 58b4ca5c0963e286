# SPDX-License-Identifier: Apache-2.0
"""Bad inputs, stale data, failsafes and parameter checks of the three nodes, in-process.

The nodes are real rclpy nodes (own Context, not spun): their callbacks are called directly with
hand-made messages and their publishers are replaced by recorders, so every rule of
vtolft_ros.nodes.guard and the failsafes is checked without timing. The same behaviours on real
processes and DDS are in test_reliability_run.py.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from geometry_msgs.msg import QuaternionStamped, Transform, Twist, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from nodekit import ctx, make, nodes, stamp  # noqa: F401  (ctx and nodes are fixtures)
from vtolft_ros.nodes import guard as G
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.common import StartupError
from vtolft_ros.nodes.plant_simulator import PlantSimulatorNode
from vtolft_ros.nodes.position_controller import PositionControllerNode

PY = sys.executable
NAN, INF = math.nan, math.inf




def odom(t_ns, p=(0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    m = Odometry()
    m.header.stamp = stamp(t_ns)
    pp = m.pose.pose.position
    pp.x, pp.y, pp.z = p
    o = m.pose.pose.orientation
    o.w, o.x, o.y, o.z = q
    tl = m.twist.twist.linear
    tl.x, tl.y, tl.z = v
    ta = m.twist.twist.angular
    ta.x, ta.y, ta.z = w
    return m


def att_sp(t_ns, q=(1.0, 0.0, 0.0, 0.0)):
    m = QuaternionStamped()
    m.header.stamp = stamp(t_ns)
    m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z = q
    return m


def vec(t_ns, v):
    m = Vector3Stamped()
    m.header.stamp = stamp(t_ns)
    m.vector.x, m.vector.y, m.vector.z = v
    return m


def cmd(t_ns, effort):
    m = JointState()
    m.header.stamp = stamp(t_ns)
    m.effort = [float(x) for x in effort]
    return m


def ref_msg(t_ns, p=(0.0, 0.0, 1.0), v=None, a=None, points=True):
    m = MultiDOFJointTrajectory()
    m.header.stamp = stamp(t_ns)
    if points:
        pt = MultiDOFJointTrajectoryPoint()
        tr = Transform()
        tr.translation.x, tr.translation.y, tr.translation.z = p
        pt.transforms = [tr]
        if v is not None:
            tw = Twist()
            tw.linear.x, tw.linear.y, tw.linear.z = v
            pt.velocities = [tw]
        if a is not None:
            ac = Twist()
            ac.linear.x, ac.linear.y, ac.linear.z = a
            pt.accelerations = [ac]
        m.points = [pt]
    return m




def pos_tick(k):
    return int(round(k * 1e9 / 120))


def last_status(pub):
    st = pub.msgs[-1].status[0]
    level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
    return level, st.message, {kv.key: kv.value for kv in st.values}


def all_statuses(pub):
    out = []
    for m in pub.msgs:
        st = m.status[0]
        out.append((st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level), st.message,
                    {kv.key: kv.value for kv in st.values}))
    return out


# ------------------------------------------------------------------------------------------------
# position controller

def test_position_rejects_bad_odometry_and_keeps_the_last_good_state(nodes):
    n = nodes(PositionControllerNode)
    n.on_odometry(odom(pos_tick(0)))
    assert len(n.pub_att.msgs) == 1
    good = n.state
    bad = [odom(pos_tick(1), p=(NAN, 0.0, 1.0)), odom(pos_tick(1), v=(0.0, INF, 0.0)),
           odom(pos_tick(1), w=(0.0, 0.0, -INF)), odom(pos_tick(1), p=(1e7, 0.0, 0.0)),
           odom(pos_tick(1), q=(0.5, 0.0, 0.0, 0.0)), odom(pos_tick(1), q=(NAN, 0.0, 0.0, 0.0)),
           odom(pos_tick(0)),                      # repeated stamp
           odom(0)]                                # ... and backwards
    for m in bad:
        n.on_odometry(m)
    assert n.state is good
    assert len(n.pub_att.msgs) == 1        # nothing computed on bad data
    assert n.guard.total["odometry"] == len(bad)
    # slightly non-unit quaternion: renormalised, used, counted
    n.on_odometry(odom(pos_tick(1), q=(1.0005, 0.0, 0.0, 0.0)))
    assert n.state[0] == pos_tick(1) and n.guard.renormalised == 1
    assert len(n.pub_att.msgs) == 2
    n.publish_diagnostics(pos_tick(1))
    level, message, vals = last_status(n.pub_diag)
    assert level == G.WARN and "odometry" in message
    assert vals["rejected.odometry"] == str(len(bad)) and vals["quaternions_renormalised"] == "1"
    # a new period without rejections is OK again, the totals stay
    n.publish_diagnostics(pos_tick(2))
    level, _m, vals = last_status(n.pub_diag)
    assert level == G.OK and vals["rejected.odometry"] == str(len(bad)) and vals["rejected_last_period"] == "0"


def test_position_rejection_warnings_name_topic_and_value_and_are_throttled(nodes, capfd):
    n = nodes(PositionControllerNode)
    for k in range(5):
        n.on_odometry(odom(pos_tick(k), p=(NAN, 0.0, 0.0)))
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if "odometry rejected" in ln]
    assert len(lines) == 1, err        # throttled: one warning per 2 s per topic
    assert "pose.position.x = nan" in lines[0] and "not a finite number" in lines[0]
    assert "lockstep" in lines[0]      # says what it means for the loop


def test_position_rejects_bad_external_references(nodes):
    n = nodes(PositionControllerNode)
    n.on_reference(ref_msg(10, p=(1.0, 2.0, 3.0), v=(0.1, 0.0, 0.0), a=(0.0, 0.0, 0.5)))
    good = n.ext_ref
    assert good == ((1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.5))
    for m in (ref_msg(20, points=False), ref_msg(20, p=(NAN, 0.0, 0.0)), ref_msg(20, v=(0.0, 1e3, 0.0)),
              ref_msg(20, a=(0.0, 0.0, 9.81)),     # |p0''| >= g: Assumption 1
              ref_msg(5)):                         # older than the one in force
        n.on_reference(m)
    assert n.ext_ref is good and n.guard.total["reference_in"] == 5
    n.on_reference(ref_msg(20, a=(0.0, 0.0, 9.81)))
    assert "Assumption 1" in n.guard.last_reason["reference_in"]


def test_position_nonfinite_output_is_never_published(nodes):
    n = nodes(PositionControllerNode)
    n.ctrl.step = lambda *a: ((NAN, 0.0, 0.0, 0.0), NAN, (0.0, 0.0, NAN), (NAN, 0.0, 0.0), False)
    n.on_odometry(odom(pos_tick(0)))
    assert n.guard.nonfinite_outputs == 1
    q = n.pub_att.msgs[-1].quaternion
    assert (q.w, q.x, q.y, q.z) == (1.0, 0.0, 0.0, 0.0)
    assert n.pub_thr.msgs[-1].vector.z == pytest.approx(n.params.vehicle.mass * n.params.vehicle.gravity)
    assert not n.pub_est.msgs                # the non-finite estimate is not published
    n.on_odometry(odom(pos_tick(1)))         # rebuilt controller: normal output again
    assert n.guard.nonfinite_outputs == 1 and len(n.pub_est.msgs) == 1


def test_position_realtime_without_odometry_stops_commanding_and_reports(nodes):
    n = nodes(PositionControllerNode, mode="realtime", odometry_timeout=0.5)
    clock = {"t": 100.0}
    n.wall_sim_s = lambda: clock["t"]
    n.started_at = 100.0
    n.on_timer()                              # starting: waits quietly
    assert not n.pub_att.msgs and not n.pub_diag.msgs
    clock["t"] = 103.0                        # the plant has not started yet: still waiting, no alarm
    n.on_timer()
    assert not n.pub_att.msgs and not n.odom_stale and not n.pub_diag.msgs
    n.on_odometry(odom(pos_tick(1)))
    n.on_timer()
    assert len(n.pub_att.msgs) == 1 and not n.odom_stale
    clock["t"] = 103.6                        # odometry stops
    n.on_timer()
    assert len(n.pub_att.msgs) == 1 and n.odom_stale
    level, message, vals = last_status(n.pub_diag)
    assert level == G.WARN and "odometry stale" in message and vals["odometry_stale"] == "True"
    n.on_odometry(odom(pos_tick(2)))
    n.on_timer()
    assert len(n.pub_att.msgs) == 2 and not n.odom_stale


# ------------------------------------------------------------------------------------------------
# attitude controller

def test_attitude_rejects_bad_setpoints_and_waits_in_lockstep(nodes):
    n = nodes(AttitudeControllerNode)
    t0 = 0
    n.on_att_sp(att_sp(t0))
    n.on_thr_sp(vec(t0, (0.0, 0.0, 10.0)))
    assert n.setpoint == (0, (1.0, 0.0, 0.0, 0.0), 10.0)
    n.on_odometry(odom(0))
    assert len(n.pub_cmd.msgs) == 1
    good = n.setpoint
    t1 = pos_tick(1)
    for m in (att_sp(t1, (0.0, 0.0, 0.0, 0.0)), att_sp(t1, (NAN, 0.0, 0.0, 0.0)), att_sp(t1, (2.0, 0.0, 0.0, 0.0))):
        n.on_att_sp(m)
    for m in (vec(t1, (0.0, 0.0, -1.0)), vec(t1, (0.0, 0.0, 1e6)), vec(t1, (NAN, 0.0, 5.0)), vec(t1, (0.0, 0.0, INF))):
        n.on_thr_sp(m)
    assert n.setpoint is good
    assert n.guard.total["attitude_setpoint"] == 3 and n.guard.total["thrust_setpoint"] == 4
    # the next attitude tick needs the setpoint of position tick 1: it waits (lockstep)
    n.on_odometry(odom(int(round(2 * 1e9 / 200))))
    assert len(n.pub_cmd.msgs) == 1 and n.pending is not None
    # a valid pair (quaternion renormalised within 1e-3) releases it
    n.on_att_sp(att_sp(t1, (0.9996, 0.0, 0.0, 0.0)))
    n.on_thr_sp(vec(t1, (0.0, 0.0, 10.0)))
    assert len(n.pub_cmd.msgs) == 2 and n.pending is None and n.guard.renormalised == 1
    # stale pairs (older than the one in force) are rejected
    n.on_att_sp(att_sp(t0))
    n.on_thr_sp(vec(t0, (0.0, 0.0, 10.0)))
    assert n.setpoint[0] == t1 and n.guard.total["attitude_setpoint"] == 4


def test_attitude_unpaired_setpoints_are_bounded(nodes):
    n = nodes(AttitudeControllerNode)
    for k in range(1000):
        n.on_thr_sp(vec(pos_tick(k), (0.0, 0.0, 5.0)))
    assert len(n.sp_t) <= 64 and n.setpoint is None


def test_attitude_realtime_failsafe_level_hover_then_descent_then_recovery(nodes):
    n = nodes(AttitudeControllerNode, mode="realtime", setpoint_timeout=0.5, failsafe_hold=2.0,
              failsafe_descent_rate=0.7)
    veh = n.params.vehicle
    clock = {"t": 10.0}
    n.wall_sim_s = lambda: clock["t"]
    n.started_at = 10.0
    n.on_odometry(odom(0, p=(0.0, 0.0, 1.0)))
    n.on_timer()
    assert not n.pub_cmd.msgs                       # starting: setpoints are on their way
    clock["t"] = 10.6
    n.on_odometry(odom(1, p=(0.0, 0.0, 1.0)))
    n.on_timer()                                    # no setpoint ever: failsafe
    assert n.failsafe is not None and n.failsafe[1] == "hold"
    f = [x for x in n.pub_cmd.msgs[-1].effort]
    assert sum(f) == pytest.approx(veh.mass * veh.gravity, rel=1e-6)   # level hover thrust
    assert max(f) - min(f) < 1e-6                                       # level: no torque needed
    level, message, vals = last_status(n.pub_diag)
    assert level == G.WARN and "failsafe" in message and vals["failsafe"] == "hold"
    clock["t"] = 12.7                               # after the hold: controlled descent
    n.on_odometry(odom(2, p=(0.0, 0.0, 1.0)))
    n.on_timer()
    assert n.failsafe[1] == "descend"
    assert sum(n.pub_cmd.msgs[-1].effort) < veh.mass * veh.gravity
    n.on_odometry(odom(3, p=(0.0, 0.0, 1.0), v=(0.0, 0.0, -0.7)))
    n.on_timer()                                    # descending at the target rate: hover thrust again
    assert sum(n.pub_cmd.msgs[-1].effort) == pytest.approx(veh.mass * veh.gravity, rel=1e-3)
    n.on_odometry(odom(4, p=(0.0, 0.0, 0.0)))
    n.on_timer()                                    # on the ground: thrust cut
    assert n.failsafe[1] == "landed" and sum(n.pub_cmd.msgs[-1].effort) < 0.05
    # fresh setpoints: normal control again
    n.on_att_sp(att_sp(5))
    n.on_thr_sp(vec(5, (0.0, 0.0, 12.0)))
    n.on_odometry(odom(5, p=(0.0, 0.0, 1.0)))
    n.on_timer()
    assert n.failsafe is None and n.failsafe_count == 1
    assert sum(n.pub_cmd.msgs[-1].effort) == pytest.approx(12.0, rel=1e-3)
    clock["t"] = 13.3                               # setpoints stop again
    n.on_odometry(odom(6, p=(0.0, 0.0, 1.0)))
    n.on_timer()
    assert n.failsafe is not None and n.failsafe_count == 2


def test_attitude_realtime_without_odometry_stops_commanding(nodes):
    n = nodes(AttitudeControllerNode, mode="realtime", odometry_timeout=0.5)
    clock = {"t": 0.0}
    n.wall_sim_s = lambda: clock["t"]
    n.started_at = 0.0
    n.on_att_sp(att_sp(0))
    n.on_thr_sp(vec(0, (0.0, 0.0, 10.0)))
    clock["t"] = 0.8                          # no odometry yet: the plant has not started, no alarm
    n.on_timer()
    assert not n.pub_cmd.msgs and not n.odom_stale
    n.on_odometry(odom(0))
    n.on_timer()
    assert len(n.pub_cmd.msgs) == 1
    clock["t"] = 1.4                          # odometry stops
    n.on_timer()
    assert len(n.pub_cmd.msgs) == 1 and n.odom_stale
    level, message, _ = last_status(n.pub_diag)
    assert level == G.WARN and "odometry stale" in message


def test_attitude_nonfinite_output_publishes_hover_instead(nodes):
    n = nodes(AttitudeControllerNode)
    n.on_att_sp(att_sp(0))
    n.on_thr_sp(vec(0, (0.0, 0.0, 10.0)))
    n.ctrl.step = lambda *a: ((NAN, 1.0, 1.0, 1.0), (0.0,) * 3, (NAN,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3)
    n.on_odometry(odom(0))
    assert n.guard.nonfinite_outputs == 1
    eff = list(n.pub_cmd.msgs[-1].effort)
    assert all(math.isfinite(f) for f in eff)
    veh = n.params.vehicle
    assert sum(eff) == pytest.approx(veh.mass * veh.gravity, rel=1e-6)


def test_attitude_set_parameters_refused_with_reason_old_value_kept(nodes):
    n = nodes(AttitudeControllerNode)
    old = n.get_parameter("attitude.k4").value
    res = n.set_parameters([Parameter("attitude.k4", value=5000.0)])[0]
    assert not res.successful and "discrete stability" in res.reason and "attitude.k4" in res.reason
    assert n.get_parameter("attitude.k4").value == old and n._pending_params is None
    res = n.set_parameters([Parameter("mode", value="realtime")])[0]
    assert not res.successful
    res = n.set_parameters([Parameter("attitude.alpha_a", value=0.3)])[0]
    assert res.successful, res.reason
    assert n.get_parameter("attitude.alpha_a").value == 0.3
    assert n.take_pending_params().attitude.alpha_a == 0.3


# ------------------------------------------------------------------------------------------------
# plant

def test_plant_rejects_bad_commands_faults_and_wind(nodes):
    n = nodes(PlantSimulatorNode)
    n.on_cmd(cmd(0, (1.0, 1.0, 1.0, 1.0)))
    good_cmd = n.cmd
    f_max = n.params.vehicle.rotor_thrust_max
    for m in (cmd(1, (1.0, 1.0, 1.0)), cmd(1, (1.0,) * 5), cmd(1, ()), cmd(1, (NAN, 1.0, 1.0, 1.0)),
              cmd(1, (1.0, -0.5, 1.0, 1.0)), cmd(1, (1.0, 1.0, 3 * f_max, 1.0)), cmd(1, (1.0, 1.0, 1.0, INF))):
        n.on_cmd(m)
    assert n.cmd is good_cmd and n.guard.total["rotor_thrust_cmd"] == 7
    n.on_cmd(cmd(100, (2.0,) * 4))
    n.on_cmd(cmd(50, (3.0,) * 4))              # older than the command in force
    assert n.cmd == (100, (2.0,) * 4) and n.guard.total["rotor_thrust_cmd"] == 8
    received = n.inputs_received
    for data in ([0.1, 0.2, 0.3], [0.0] * 5, [NAN, 0, 0, 0], [1.0, 0, 0, 0], [-0.1, 0, 0, 0], [0, 0, INF, 0]):
        n.on_fault(Float64MultiArray(data=[float(x) for x in data]))
    assert n.pending_fault is None and n.inputs_received == received    # not counted for the barriers
    n.on_fault(Float64MultiArray(data=[0.1, 0.0, 0.0, 0.2]))
    # a valid user fault is applied; only the orchestrator's (marked) scheduled ones count for the barriers
    assert n.pending_fault == (0.1, 0.0, 0.0, 0.2) and n.inputs_received == received and n.user_inputs == 1
    n.k = 6000                                 # the plant at t = 10 s (wind stamps must not be ahead of it)
    for v in ((NAN, 0.0, 0.0), (0.0, 1e9, 0.0), (0.0, 0.0, -INF), (51.0, 0.0, 0.0)):
        n.on_wind(vec(0, v))
    assert n.pending_wind is None and n.guard.total["wind"] == 4
    n.on_wind(vec(5_000_000_000, (3.0, 0.0, 0.0)))
    n.on_wind(vec(1_000_000_000, (4.0, 0.0, 0.0)))   # stamp went backwards
    assert n.pending_wind == (3.0, 0.0, 0.0) and n.guard.total["wind"] == 5
    assert n.guard.total["fault"] == 6
    vals = {}
    level, message = n.guard.diag(vals)
    assert level == G.WARN and "rotor_thrust_cmd" in message and "fault" in message and "wind" in message
    assert vals["rejected.fault"] == 6 and vals["rejected.wind"] == 5


def test_plant_checks_the_envelope_against_the_reference_in_use(nodes, capsys):
    """The position controller's published reference (here an external one 60 m away), not the scenario's
    trajectory, decides the envelope check: the run ends as diverged at the first position tick."""
    from vtolft_ros import wire as O
    n = nodes(PlantSimulatorNode, scenario="case1")
    far = ((60.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    n.on_reference(O.reference(1_000_000_000, far))           # stamped after tick 0: not in use at tick 0
    assert n.envelope_reference(0) == pytest.approx(n.traj(0.0)[0])
    assert n.envelope_reference(600) == (60.0, 0.0, 1.0)              # tick 600 = 1 s at 600 Hz
    n.on_reference(b"\x00\x01\x00\x00garbage")                # undecodable: ignored, the last good one stays
    n.ref_used = None
    n.on_reference(O.reference(0, far))
    n.started = True
    n.run_ticks()                                             # tick 0: odometry out, waits for the command
    n.on_cmd(cmd(0, (0.0,) * 4))
    out = capsys.readouterr().out
    assert n.finished and n.k == 0 and "diverged" in out and "VTOLFT_END" in out


def test_plant_lockstep_stall_names_the_missing_input(nodes, capsys):
    n = nodes(PlantSimulatorNode, stall_timeout=0.5)
    n.started = True
    n.run_ticks()                              # tick 0: odometry out, waits for the rotor command
    assert n.phase == "await_cmd"
    n.on_cmd(cmd(5_000_000_000, (1.0,) * 4))  # lockstep: a command from the future is rejected
    assert "ahead of the plant's sim time 0.000000 s" in n.guard.last_reason["rotor_thrust_cmd"]
    n.on_cmd(cmd(0, (NAN,) * 4))              # a rejected one does not serve this tick
    import time
    n._last_progress = (time.monotonic() - 5.0, 0)
    n.check_stall()
    out = capsys.readouterr().out
    assert n.finished and n.exit_code == 4
    assert "VTOLFT_END" in out and "stalled" in out
    assert "rotor_thrust_cmd stamped 0.0000 s from attitude_controller" in out
    assert "2 rejected, last: effort[0] = nan: not a finite number" in out


def test_plant_realtime_holds_the_last_command_then_cuts_thrust(nodes):
    n = nodes(PlantSimulatorNode, mode="realtime", cmd_timeout=0.5)
    n.realtime_command(0)
    assert n.rotor_cmd == (0.0,) * 4 and not n.cmd_cut      # nothing received yet: rotors at 0, no alarm
    n.k = 10
    n.on_cmd(cmd(0, (2.0,) * 4))
    n.realtime_command(10)
    assert n.rotor_cmd == (2.0,) * 4
    n.realtime_command(10 + 300)                             # 0.5 s at 600 Hz: still held
    assert n.rotor_cmd == (2.0,) * 4 and not n.cmd_cut
    n.realtime_command(10 + 301)
    assert n.rotor_cmd == (0.0,) * 4 and n.cmd_cut
    n.k = 400
    n.step_tick(600, 1_000_000_000)                          # the per-second diagnostics
    st = n.deferred[-1][1].status[0]
    assert st.level == bytes([G.ERROR]) and "thrust cut" in st.message
    n.k = 700
    n.on_cmd(cmd(1, (1.5,) * 4))
    n.realtime_command(700)
    assert n.rotor_cmd == (1.5,) * 4 and not n.cmd_cut


# ------------------------------------------------------------------------------------------------
# parameters

def test_unknown_parameter_overrides_are_refused_naming_them(ctx):
    n = PositionControllerNode(context=ctx, parameter_overrides=[Parameter("position.k11", value=1.0)])
    try:
        with pytest.raises(StartupError) as ei:
            n.check_unknown_parameters()
        msg = str(ei.value)
        assert "position.k11" in msg and "did you mean position.k1?" in msg
    finally:
        n.destroy_node()


def test_node_with_unknown_or_bad_parameters_in_a_params_file_exits_naming_them(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    position:\n      k11: 1.0\n    setpoint_timout: 2.0\n")
    r = subprocess.run([PY, "-m", "vtolft_ros.nodes.attitude_controller", "--ros-args", "--params-file", str(f)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "position.k11" in r.stderr and "setpoint_timout (did you mean setpoint_timeout?)" in r.stderr
    assert str(f) in r.stderr
    f.write_text("/**:\n  ros__parameters:\n    cmd_timeout: -1.0\n")
    r = subprocess.run([PY, "-m", "vtolft_ros.nodes.plant_simulator", "--ros-args", "--params-file", str(f)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "cmd_timeout" in r.stderr and "> 0" in r.stderr


def _plant_ended_status():
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    from vtolft_ros import topics as T
    return DiagnosticStatus(name="vtolft/plant_simulator", message="completed",
                            values=[KeyValue(key=k, value=v) for k, v in
                                    T.status_values({"state": T.ENDED, "end_reason": "completed", "t": 3.0})])


@pytest.mark.parametrize("which", ["position", "attitude"])
def test_realtime_controllers_stay_quiet_once_the_plant_ended_the_run(nodes, which):
    """Issue 15 (defect 15 / clean shutdown): at a normal realtime run's end the plant stops first; the
    controllers, still running until they are stopped, must not report "no valid odometry" (a warning
    in every run's logs and a WARN status) once the plant has reported its end on its latched status."""
    cls = PositionControllerNode if which == "position" else AttitudeControllerNode
    n = nodes(cls, mode="realtime", odometry_timeout=0.5)
    clock = {"t": 0.0}
    n.wall_sim_s = lambda: clock["t"]
    n.started_at = 0.0
    if which == "attitude":
        n.on_att_sp(att_sp(0))
        n.on_thr_sp(vec(0, (0.0, 0.0, 10.0)))
    n.on_odometry(odom(0))
    n.on_timer()
    out = n.pub_att if which == "position" else n.pub_cmd
    assert len(out.msgs) == 1
    n.on_plant_status(_plant_ended_status())       # the plant's latched end report
    clock["t"] = 2.0                               # no more odometry: the run is over
    n.on_timer()
    n.on_timer()
    assert len(out.msgs) == 1 and not n.odom_stale
    assert all(lvl == G.OK for lvl, _m, _v in all_statuses(n.pub_diag)), all_statuses(n.pub_diag)


def test_the_nodes_spin_loop_keeps_no_memory_per_poll_and_still_stops_on_a_signal(ctx):
    """Issue 15 (RSS of long realtime runs): rclpy's EventsExecutor keeps ~1 Python object per
    spin_until_future_complete call, and the nodes called it every 50 ms for the whole run. The spin loop
    must not grow with the number of polls (here 1 ms polls for 1.5 s: ~1500 objects kept before), and a
    stop request is still seen within a few polls while the executor waits."""
    import gc
    import threading

    import rclpy

    from vtolft_ros.nodes.common import make_executor, spin_until_done
    node = rclpy.create_node("spin_probe", context=ctx)
    ex = make_executor(ctx)
    ex.add_node(node)
    try:
        stop = {"v": False}
        future = rclpy.task.Future()
        threading.Timer(0.5, lambda: stop.update(v=True)).start()
        spin_until_done(ex, node, future, lambda: stop["v"], poll=0.001)     # warm-up (first-call allocations)
        stop["v"] = False
        future = rclpy.task.Future()
        gc.collect()
        before = sys.getallocatedblocks()
        threading.Timer(1.5, lambda: stop.update(v=True)).start()
        spin_until_done(ex, node, future, lambda: stop["v"], poll=0.001)
        gc.collect()
        grown = sys.getallocatedblocks() - before
    finally:
        ex.remove_node(node)
        node.destroy_node()
    assert grown < 300, f"{grown} Python objects kept by ~1500 polls"
    assert future.done(), "the stop was not seen while the executor waited"   # (the wait is 1 s)
