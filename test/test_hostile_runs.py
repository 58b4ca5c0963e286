# SPDX-License-Identifier: Apache-2.0
"""Issue 15 on real processes and real DDS: a hostile second publisher in the run's domain (lockstep
and realtime), a crash, the orchestrator SIGKILLed.

Not here: a recorder stopped until publishing fails (defect 4). Stopped for 90 s here, the writers
never failed (the loop ran on, 370 s of sim time); the failure is reproduced at the write layer in
test_hostile_inputs.py (the middleware's RCLError raised by the publisher).

The lockstep runs start together (module fixture) and are deterministic whatever the load; the
realtime run goes alone afterwards. Nothing asserts on timing (generous timeouts only). The same
defects are reproduced in-process in test_hostile_inputs.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from test_reliability_run import (assert_finalised, finish, leftovers, pid_of, start_run, summary_of,
                                  wait_started)
from runkit import crash_scenario
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.core.simulation import simulate
from vtolft_ros.orchestrate import DomainLease

PY = sys.executable
pytestmark = pytest.mark.slow
METRICS = ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s")

#: a second rclpy process in the run's domain. lockstep: one valid extra fault (defect 7), a
#: wall-clock-stamped wind (8), a far-future odometry (1) and echoes of every odometry with the
#: same stamp, 1 m higher, re-echoing its own (3 copies per stamp) (3). realtime: far-future and wall-clock rotor commands (1), a
#: wall-clock wind (8), then a flood of wind messages, valid and NaN (2).
ATTACKER = r'''
import math, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from rclpy.serialization import deserialize_message, serialize_message
mode, domain = sys.argv[1], int(sys.argv[2])
WALL = int(time.time())
rclpy.init(domain_id=domain)
n = rclpy.create_node("attacker", namespace="/vtol")
q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
fault = n.create_publisher(Float64MultiArray, "fault", q)
wind = n.create_publisher(Vector3Stamped, "wind", q)
odo = n.create_publisher(Odometry, "odometry", q)
cmd = n.create_publisher(JointState, "rotor_thrust_cmd", q)
def spin(s):
    end = time.monotonic() + s
    while time.monotonic() < end:
        rclpy.spin_once(n, timeout_sec=0.01)
def w(sec, v):
    m = Vector3Stamped(); m.header.stamp.sec = sec; m.header.frame_id = "world"
    m.vector.x, m.vector.y, m.vector.z = v
    return m
got = {"n": 0}
while fault.get_subscription_count() < 2 or odo.get_subscription_count() < 3:   # the loop's own nodes are up
    spin(0.05)
print("attacker ready", flush=True)
if mode == "lockstep":
    copies = {}
    def echo(data):                  # each loop message and its own echoes: up to 3 copies per stamp
        m = deserialize_message(data, Odometry)
        s = (m.header.stamp.sec, m.header.stamp.nanosec)
        if copies.get(s, 0) >= 3:
            return
        copies[s] = copies.get(s, 0) + 1
        m.pose.pose.position.z += 1.0
        odo.publish(m)
        got["n"] += 1
    n.create_subscription(Odometry, "odometry", echo, q, raw=True)
if mode == "lockstep":
    while got["n"] < 5:        # the loop runs (the scheduled wind at t = 0 is in force)
        spin(0.01)
    fault.publish(Float64MultiArray(data=[0.0, 0.0, 0.0, 0.0]))
    wind.publish(w(WALL, (0.0, 8.0, 0.0)))
    far = Odometry(); far.header.stamp.sec = 1_000_000; far.pose.pose.orientation.w = 1.0
    odo.publish(far)
    print("attacks sent", flush=True)
    spin(3600)
else:
    spin(2.0)
    c = JointState(); c.name = ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]; c.effort = [2.5] * 4
    c.header.stamp.sec = 1_000_000
    cmd.publish(c)
    c.header.stamp.sec = WALL
    cmd.publish(c)
    wind.publish(w(WALL, (0.0, 8.0, 0.0)))
    sent, end = 0, time.monotonic() + 2.5
    good, bad = serialize_message(w(0, (0.0, 0.0, 0.0))), serialize_message(w(0, (math.nan, 0.0, 0.0)))
    while time.monotonic() < end:
        for _ in range(10):
            wind.publish(bad if sent % 2 else good)
            sent += 1
        time.sleep(0.002)
    print(f"attacks sent: flood of {sent} wind messages", flush=True)
    spin(3600)
'''


def start_attacker(mode: str, domain: int) -> subprocess.Popen:
    return subprocess.Popen([PY, "-c", ATTACKER, mode, str(domain)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.kill()
    return proc.communicate(timeout=30)[0]


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    """Start the lockstep runs together: hostile peer (case2), crash, orchestrator SIGKILL."""
    tmp = tmp_path_factory.mktemp("hostile")
    lease = DomainLease()
    # the hostile run as users start it: lockstep composed (the loop's messages reach the controllers
    # in-process before any other process sees them; with one process per node an echo can overtake
    # the plant's message to a controller, a limit stated in the README)
    runs = {"hostile": (tmp / "hostile", start_run(tmp / "hostile", "case2", "--duration", "22",
                                                   "--domain-id", str(lease.id), "--composed"))}
    attacker = start_attacker("lockstep", lease.id)
    runs["crash"] = (tmp / "crash", start_run(tmp / "crash", str(crash_scenario(tmp))))
    runs["orphans"] = (tmp / "orphans", start_run(tmp / "orphans", "hover", "--duration", "600"))
    yield runs, attacker
    stop(attacker)
    for out, proc in runs.values():
        if proc.poll() is None:
            proc.kill()
        for pid in leftovers(out):
            try:
                os.kill(int(pid), signal.SIGKILL)
            except OSError:
                pass
    lease.release()


def test_d1_d3_d7_d8_hostile_peer_in_lockstep_leaves_the_flight_and_metrics_as_clean(lockstep_runs):
    runs, attacker = lockstep_runs
    out, proc = runs["hostile"]
    code, stdout, stderr = finish(proc, 240)
    log = stop(attacker)
    assert "attacks sent" in log, log[-3000:]
    assert code == 0, stderr[-4000:]
    summary = summary_of(stdout)
    ref = simulate(load_scenario("case2"), duration=22.0).summary()
    for key in METRICS:                                   # as if nobody else had published
        assert summary[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-7), key
    rej = summary["inputs_rejected"]
    assert rej["plant_simulator"]["wind"] >= 1                     # the wall-clock wind
    assert rej["position_controller"]["odometry"] > 100            # the far-future one and the echoes (as many
    # as the attacker manages to echo on a loaded machine)
    assert rej["attitude_controller"]["odometry"] > 100
    assert_finalised(out / "bag")
    plant_log = (out / "logs" / "loop.log").read_text()             # the composed loop holds the plant
    assert "ahead of the plant's sim time" in plant_log


def test_d9_a_crash_exits_3_with_summary_and_bag(lockstep_runs):
    runs, _ = lockstep_runs
    out, proc = runs["crash"]
    code, stdout, stderr = finish(proc, 240)
    assert code == 3, stderr[-3000:]
    summary = summary_of(stdout)
    assert summary["crashed"] is True and summary["end_reason"].startswith("crashed")
    assert "the vehicle crashed" in stderr and "exit 3" in stderr
    assert_finalised(out / "bag", min_samples=5)


def test_d10_orchestrator_sigkilled_its_processes_stop_and_the_bag_is_finished(lockstep_runs):
    runs, _ = lockstep_runs
    out, proc = runs["orphans"]
    wait_started(out, proc)
    rec = pid_of(out, "recorder")
    time.sleep(1.0)
    proc.kill()                                           # SIGKILL: no handler, no cleanup
    proc.wait(30)
    end = time.monotonic() + 60
    while leftovers(out) and time.monotonic() < end:
        time.sleep(0.2)
    assert not leftovers(out), "processes of the run outlived the orchestrator"
    # they stopped as on Ctrl-C: the recorder finished the bag
    assert (out / "bag" / "metadata.yaml").is_file() and not list((out / "bag").glob("*.part"))
    assert "recorder finished" in (out / "logs" / "recorder.log").read_text()
    del rec


def test_d1_d2_d8_d15_hostile_peer_in_realtime_the_vehicle_keeps_flying(tmp_path, lockstep_runs):
    # after the lockstep runs (they share the module fixture): a realtime run alone on the machine
    runs, _ = lockstep_runs
    for _out, proc in runs.values():
        if proc.poll() is None:
            finish(proc, 300)
    lease = DomainLease()
    out = tmp_path / "rt"
    try:
        proc = start_run(out, "hover", "--mode", "realtime", "--duration", "12",
                         "--domain-id", str(lease.id))
        attacker = start_attacker("realtime", lease.id)
        code, stdout, stderr = finish(proc, 240)
        log = stop(attacker)
    finally:
        lease.release()
    assert "attacks sent: flood of" in log, log[-3000:]
    assert code == 0, stderr[-4000:]
    summary = summary_of(stdout)
    assert summary["crashed"] is False and summary["end_reason"] == "completed"
    assert summary["rmse_m"] < 0.1                           # hovering at the reference
    rej = summary["inputs_rejected"]["plant_simulator"]
    assert rej["rotor_thrust_cmd"] == 2 and rej["wind"] >= 1
    flood = summary["inputs_superseded"]["plant_simulator"]["wind"]
    assert flood["superseded"] > 100 and flood["flood_periods"] >= 1
    assert "only the latest per step was used" in stderr
    assert "odometry stale" not in stderr                    # the shutdown is not relayed as a warning
    att_log = (out / "logs" / "attitude_controller.log").read_text()
    assert "failsafe" not in att_log                         # no spurious failsafe at the start
    info = json.loads((out / "bag" / "vtolft_run.json").read_text())
    assert info["inputs_superseded"]["plant_simulator"]["wind"]["superseded"] == flood["superseded"]
