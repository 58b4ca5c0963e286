# SPDX-License-Identifier: Apache-2.0
"""Reliability of `vtolft run` on real processes and real DDS: garbage inputs, signals, killed
processes (nodes and the recorder), a frozen position controller in realtime (the failsafe and its
recovery), isolation of concurrent runs, validation before anything
starts, a stalled lockstep loop.

Runs are short and several are started concurrently to keep the file's wall time low; nothing
asserts on timing (generous timeouts only).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from vtolft_ros.analysis.rundata import load_run
from vtolft_ros.bag.reader import BagReader
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.core.simulation import simulate
from vtolft_ros.orchestrate import DomainLease

PY = sys.executable
pytestmark = pytest.mark.slow
METRICS = ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s")


def assert_metrics_equal(summary: dict, ref: dict, what=""):
    for key in METRICS:
        if ref[key] is None:
            assert summary[key] is None, (what, key)
        else:
            assert summary[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-7), (what, key)


def start_run(out: Path, scenario: str, *args) -> subprocess.Popen:
    # one process per node (these tests stop, kill and watch single nodes; lockstep's default is composed);
    # no report (the report of a run is test_ros_loop's; these check the processes, the bag and the summary)
    return subprocess.Popen([PY, "-m", "vtolft_ros.cli", "run", scenario, "--out", str(out), "--json",
                             "--no-progress", "--no-report", "--no-composed", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def wait_started(out: Path, proc: subprocess.Popen, timeout: float = 120.0):
    log = out / "logs" / "plant_simulator.log"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if log.is_file() and "starting" in log.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended before the plant started: {proc.communicate()[1][-3000:]}")
        time.sleep(0.2)
    raise AssertionError("the plant did not start")


def pid_of(out: Path, name: str) -> int:
    r = subprocess.run(["pgrep", "-f", f"{out}/params/{name}.yaml"], capture_output=True, text=True)
    pids = [int(p) for p in r.stdout.split()]
    assert pids, f"{name} is not running"
    return pids[0]


def leftovers(out: Path) -> list:
    r = subprocess.run(["pgrep", "-f", f"{out}/params/"], capture_output=True, text=True)
    return r.stdout.split()


def finish(proc: subprocess.Popen, timeout: float = 180.0):
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, stdout, stderr


def summary_of(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


def counts(bag: Path) -> dict:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def assert_finalised(bag: Path, min_samples: int = 10):
    assert (bag / "metadata.yaml").is_file()
    assert not list(bag.glob("*.part")), "the bag's temporary .part file was not renamed / recovered"
    mcaps = list(bag.glob("*.mcap"))
    assert len(mcaps) == 1
    # metadata.yaml is written last
    assert (bag / "metadata.yaml").stat().st_mtime_ns >= mcaps[0].stat().st_mtime_ns
    rd = load_run(bag)
    assert len(rd.pos["t"]) > min_samples
    return rd


def loop_counts_exact(c: dict, seconds: float):
    pos, att = round(120 * seconds), round(200 * seconds)
    assert c["/vtol/odometry"] == pos + att - round(40 * seconds)   # union of the 120 and 200 Hz ticks
    for t in ("/vtol/reference", "/vtol/attitude_setpoint", "/vtol/thrust_setpoint", "/vtol/wind_active"):
        assert c[t] == pos, t
    for t in ("/vtol/rotor_thrust_cmd", "/vtol/rotor_thrust", "/vtol/attitude_controller/estimate"):
        assert c[t] == att, t


def statuses(bag: Path, name: str):
    out = []
    for _topic, _t, msg in BagReader(bag).messages("/diagnostics"):
        for st in msg.status:
            if st.name == name:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
    return out


# ------------------------------------------------------------------------------------------------

def test_garbage_on_fault_and_wind_is_rejected_reported_and_the_run_completes(tmp_path):
    """The 'done when' of issue 6: a user publishing garbage on /vtol/fault and /vtol/wind."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray

    lease = DomainLease()
    out = tmp_path / "garbage"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=lease.id)
    node = rclpy.create_node("garbage_publisher", namespace="/vtol", context=ctx)
    pub_f = node.create_publisher(Float64MultiArray, "fault", 10)
    pub_w = node.create_publisher(Vector3Stamped, "wind", 10)
    sent = {"fault": 0, "wind": 0}
    stop = threading.Event()
    bad_faults = [[math.nan, 0.0, 0.0, 0.0], [0.1, 0.2], [1.5, 0.0, 0.0, 0.0], [-0.2, 0.0, 0.0, 0.0],
                  [0.0, math.inf, 0.0, 0.0], [0.0] * 7]
    bad_winds = [(math.nan, 0.0, 0.0), (1e6, 0.0, 0.0), (0.0, -math.inf, 0.0), (0.0, 0.0, 60.0)]

    def spam():
        i = 0
        while not stop.is_set():
            if pub_f.get_subscription_count() >= 2:       # the plant and the recorder hear it
                pub_f.publish(Float64MultiArray(data=bad_faults[i % len(bad_faults)]))
                w = Vector3Stamped()
                w.vector.x, w.vector.y, w.vector.z = bad_winds[i % len(bad_winds)]
                pub_w.publish(w)
                sent["fault"] += 1
                sent["wind"] += 1
                i += 1
            time.sleep(0.05)

    th = threading.Thread(target=spam, daemon=True)
    try:
        proc = start_run(out, "case1", "--duration", "5", "--domain-id", str(lease.id))
        th.start()
        code, stdout, stderr = finish(proc)
    finally:
        stop.set()
        th.join(5)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        lease.release()
    assert code == 0, stderr[-3000:]
    assert sent["fault"] > 5
    s = summary_of(stdout)
    assert s["end_reason"] == "completed" and not s["crashed"]
    # the user sees warnings on the terminal and a summary of what was rejected
    assert "vtolft: warning: plant_simulator" in stderr and "rejected" in stderr
    rej = s["inputs_rejected"]["plant_simulator"]
    assert rej["fault"] > 0 and rej["wind"] > 0
    log = (out / "logs" / "plant_simulator.log").read_text()
    assert "fault rejected: " in log and "wind rejected: " in log
    assert "not counted as a scheduled input" in log
    # a valid, complete bag; the loop lost nothing and the garbage changed nothing
    bag = out / "bag"
    assert_finalised(bag)
    c = counts(bag)
    loop_counts_exact(c, 5.0)
    assert c["/vtol/fault_active"] == 1                    # the fault in force never changed
    assert c["/vtol/fault"] >= 1 + 1 and c["/vtol/wind"] >= 2   # the garbage is recorded as received
    assert_metrics_equal(s, simulate(load_scenario("case1"), duration=5.0).summary())
    assert s["ec_n"] is not None and s["ct_s"] is not None
    # diagnostics in the bag: WARN periods with the per-topic counters
    st = statuses(bag, "vtolft/plant_simulator")
    warn = [x for x in st if x[0] == 1]
    assert warn, st
    assert int(warn[-1][2]["rejected.fault"]) > 0 and int(warn[-1][2]["rejected.wind"]) > 0
    assert any("rejected in the last period" in m and "fault" in m for _l, m, _v in warn)


def test_sigint_and_sigterm_stop_the_run_and_finalise_the_bag(tmp_path):
    runs = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        out = tmp_path / sig.name
        runs[sig] = (out, start_run(out, "case1"))
    for sig, (out, proc) in runs.items():
        wait_started(out, proc)
        # while recording: only the temporary .part file, no metadata.yaml
        bag = out / "bag"
        assert (bag / "bag_0.mcap.part").is_file() and not (bag / "metadata.yaml").exists()
        assert not (bag / "bag_0.mcap").exists()
    time.sleep(1.5)
    for sig, (out, proc) in runs.items():
        proc.send_signal(sig)
    for sig, (out, proc) in runs.items():
        code, _stdout, stderr = finish(proc, 120)
        assert code == 128 + sig, stderr[-3000:]
        assert f"interrupted ({sig.name})" in stderr
        assert_finalised(out / "bag")
        info = json.loads((out / "bag" / "vtolft_run.json").read_text())
        assert info["bag_state"] == "complete" and info["end_reason"].startswith("failed: interrupted")
        assert not leftovers(out), "node processes left running"


def test_killed_plant_position_controller_or_recorder_end_the_run_naming_it(tmp_path):
    runs = {}
    for name in ("plant_simulator", "position_controller", "recorder"):
        out = tmp_path / name
        runs[name] = (out, start_run(out, "case1"))
    for name, (out, proc) in runs.items():
        wait_started(out, proc)
    time.sleep(2.0)   # > the recorder's 0.5 s flush interval: some chunks are complete
    for name, (out, proc) in runs.items():
        os.kill(pid_of(out, name), signal.SIGKILL)
    for name, (out, proc) in runs.items():
        code, _stdout, stderr = finish(proc, 120)
        assert code == 2, stderr[-3000:]
        assert f"{name} was killed by SIGKILL" in stderr
        bag = out / "bag"
        rd = assert_finalised(bag)
        info = json.loads((bag / "vtolft_run.json").read_text())
        if name == "recorder":
            assert "recovered" in stderr and "bag of what was recorded" in stderr
            assert info["bag_truncated"] is True and info["bag_state"].startswith("recovered")
            assert rd.info.get("bag_truncated") is True
            assert "covers sim time 0 to" in info["bag_state"]
            # issue 15, defect 10: the nodes did not wait for acknowledgements of the dead recorder
            for node in ("plant_simulator", "position_controller", "attitude_controller"):
                assert "the recorder (pid" in (out / "logs" / f"{node}.log").read_text(), node
        else:
            assert info["bag_state"] == "complete" and info["bag_truncated"] is False
        assert not leftovers(out), f"processes left running after {name} was killed"


def test_recorder_killed_leaves_a_readable_truncated_bag(tmp_path):
    """SIGKILL of a recorder: the .part's completed chunks load (truncated=True), analysis included."""
    import rclpy
    from geometry_msgs.msg import Transform, Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from vtolft_ros.nodes.convert import stamp

    lease = DomainLease()
    bag = tmp_path / "bag"
    ns = "/rk"
    topics = [f"{ns}/odometry", f"{ns}/reference", f"{ns}/rotor_thrust"]
    params = tmp_path / "rec.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"output": str(bag), "topics": topics}}}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.id), PYTHONUNBUFFERED="1")
    rec = subprocess.Popen([PY, "-m", "vtolft_ros.bag.recorder", "--ros-args", "--params-file", str(params)],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=lease.id)
    node = rclpy.create_node("rk_pub", context=ctx)
    try:
        pubs = [node.create_publisher(t, n, 100) for t, n in ((Odometry, topics[0]), (MultiDOFJointTrajectory,
                                                                                       topics[1]),
                                                              (JointState, topics[2]))]
        end = time.monotonic() + 60
        while any(p.get_subscription_count() < 1 for p in pubs):
            assert time.monotonic() < end and rec.poll() is None, "recorder did not subscribe"
            time.sleep(0.05)
        sent = 0
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            t_ns = sent * 5_000_000
            o = Odometry()
            o.header.stamp = stamp(t_ns)
            o.pose.pose.orientation.w = 1.0
            r = MultiDOFJointTrajectory()
            r.header.stamp = stamp(t_ns)
            pt = MultiDOFJointTrajectoryPoint()
            pt.transforms, pt.velocities, pt.accelerations = [Transform()], [Twist()], [Twist()]
            r.points = [pt]
            j = JointState()
            j.header.stamp = stamp(t_ns)
            j.effort = [1.0] * 4
            for p, m in zip(pubs, (o, r, j)):
                p.publish(m)
            sent += 1
            time.sleep(0.005)
        time.sleep(1.0)      # > flush_interval: the chunks are written out
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        lease.release()
        if rec.poll() is None:
            rec.kill()
    assert not (bag / "metadata.yaml").exists() and list(bag.glob("*.mcap.part"))
    reader = BagReader(bag)
    assert reader.truncated and 0 < reader.message_counts[topics[0]] <= sent
    rd = load_run(bag, ns)
    assert rd.truncated and 0 < len(rd.pos["t"]) <= sent
    import importlib.util
    if importlib.util.find_spec("vtolft_ros.analysis.cli") is not None:
        r = subprocess.run([PY, "-m", "vtolft_ros.cli", "analyze", str(bag), "--namespace", ns, "--no-report"],
                           capture_output=True, text=True, timeout=120)
        if "unrecognized arguments" in r.stderr:   # an older analyze
            r = subprocess.run([PY, "-m", "vtolft_ros.cli", "analyze", str(bag), "--namespace", ns],
                               capture_output=True, text=True, timeout=120)
        assert "truncat" in (r.stdout + r.stderr).lower(), r.stdout[-2000:] + r.stderr[-2000:]


def test_two_concurrent_runs_are_isolated_with_correct_distinct_bags(tmp_path):
    runs = {sc: (tmp_path / sc, start_run(tmp_path / sc, sc, "--duration", "3")) for sc in ("hover", "case1")}
    results = {}
    for sc, (out, proc) in runs.items():
        code, stdout, stderr = finish(proc)
        assert code == 0, stderr[-3000:]
        results[sc] = summary_of(stdout)
    assert results["hover"]["domain_id"] != results["case1"]["domain_id"]
    for sc, (out, _proc) in runs.items():
        bag = out / "bag"
        c = counts(bag)
        loop_counts_exact(c, 3.0)
        assert c["/vtol/fault"] == 1 and c["/vtol/wind"] == 1 and c["/vtol/fault_active"] == 1
        rd = load_run(bag)
        traj = load_scenario(sc).trajectory()
        expect = [traj(t)[0] for t in rd.pos["t"]]
        assert max(abs(a - b) for e, r in zip(expect, rd.pos["p0"]) for a, b in zip(e, r)) < 1e-9
        assert_metrics_equal(results[sc], simulate(load_scenario(sc), duration=3.0).summary(), sc)


def test_bad_configuration_fails_before_any_process_starts(tmp_path):
    good = Path(load_scenario("hover").source).read_text()
    cases = {
        "malformed": ("name: x\nduration: [1, 2\n", ["malformed YAML", "line"]),
        "typo": (good + "durration: 3\n", ["unknown key(s) durration"]),
        "type": (good.replace("duration: 20.0", "duration: ten"), ["duration", "expected a number", "'ten'"]),
        "prop1": (good + "params: {position: {k2: [0.8, 0.8, 4.0]}}\n", ["Proposition 1", "position.k2[2]"]),
        "badparam": (good + "params: {position: {k11: 1.0}}\n", ["params", "k11"]),
    }
    procs = {}
    for name, (text, _expect) in cases.items():
        f = tmp_path / f"{name}.yaml"
        f.write_text(text)
        procs[name] = (f, tmp_path / f"out-{name}", None)
    cli_cases = {
        "param-unknown": (["hover", "-p", "position.k11=1"], ["--param", "k11", "known: k1"]),
        "param-type": (["hover", "-p", "position.alpha_p=fast"], ["--param", "position.alpha_p", "expected a number"]),
        "param-rule": (["hover", "-p", "position.k2=[0.8, 0.8, 4.0]"], ["Proposition 1", "position.k2[2]", "--param"]),
        "duration": (["hover", "--duration", "-1"], ["--duration", "> 0"]),
        "namespace": (["hover", "--namespace", "bad ns"], ["--namespace", "not a valid ROS namespace"]),
    }
    running = {}
    for name, (f, out, _) in procs.items():
        running[name] = (out, subprocess.Popen([PY, "-m", "vtolft_ros.cli", "run", str(f), "--out", str(out)],
                                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    for name, (args, _expect) in cli_cases.items():
        out = tmp_path / f"out-{name}"
        running[name] = (out, subprocess.Popen([PY, "-m", "vtolft_ros.cli", "run", *args, "--out", str(out)],
                                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    out_file = tmp_path / "not-a-dir"
    out_file.write_text("x")
    running["out-file"] = (out_file, subprocess.Popen([PY, "-m", "vtolft_ros.cli", "run", "hover", "--out",
                                                       str(out_file)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                      text=True))
    expect = {n: e for n, (_t, e) in cases.items()} | {n: e for n, (_a, e) in cli_cases.items()}
    expect["out-file"] = ["--out", "not a directory"]
    for name, (out, proc) in running.items():
        _o, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (name, err)
        assert "Traceback" not in err, (name, err)
        assert err.count("vtolft: error:") == 1, (name, err)
        for e in expect[name]:
            assert e in err, (name, e, err)
        if name in cases:
            assert str(procs[name][0]) in err, (name, "the message names the file", err)
        if name == "out-file":
            assert out.is_file()
        else:
            assert not out.exists(), (name, "a run directory was created: something started")


def test_a_rejected_input_in_lockstep_ends_the_run_with_a_clear_stall_reason(tmp_path):
    """A spoofed odometry 0.8 s ahead (inside the 1 s lockstep time-sanity window: accepted) makes the
    real ones 'backwards': rejected, the loop waits, the stall timeout ends the run naming the missing
    input and the rejections. (A far-future stamp is rejected outright: test_hostile_runs.py.)"""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    from vtolft_ros.nodes.common import LOOP_QOS
    from vtolft_ros.nodes.convert import stamp

    lease = DomainLease()
    out = tmp_path / "stall"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=lease.id)
    node = rclpy.create_node("spoofer", namespace="/vtol", context=ctx)
    pub = node.create_publisher(Odometry, "odometry", LOOP_QOS)
    clock = {"t": -1.0}
    node.create_subscription(Clock, "/clock", lambda m: clock.update(t=m.clock.sec + m.clock.nanosec * 1e-9),
                             LOOP_QOS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        proc = start_run(out, "case1", "--domain-id", str(lease.id), "--stall-timeout", "3")
        wait_started(out, proc)
        end = time.monotonic() + 60
        while pub.get_subscription_count() < 3 or clock["t"] < 1.0:   # let the loop run a little first
            assert time.monotonic() < end
            ex.spin_once(timeout_sec=0.05)
        m = Odometry()
        ahead = math.ceil((clock["t"] + 0.8) * 40) / 40      # a position and attitude tick 0.8 s ahead (< 1 s)
        m.header.stamp = stamp(int(round(ahead * 1e9)))
        m.pose.pose.position.z = 1.0
        m.pose.pose.orientation.w = 1.0
        pub.publish(m)
        code, _stdout, stderr = finish(proc, 120)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        lease.release()
    assert code == 2, stderr[-3000:]
    assert "stalled: no progress for 3 s" in stderr
    assert "waiting for rotor_thrust_cmd stamped" in stderr and "from attitude_controller" in stderr
    assert "inputs rejected by the nodes" in stderr
    assert re.search(r"rotor_thrust_cmd rejected: stamp \d+\.\d+ s is ahead of the plant's sim time", stderr)
    assert_finalised(out / "bag", min_samples=1)


def test_realtime_setpoint_loss_failsafe_and_recovery_on_real_processes(tmp_path):
    """realtime `vtolft run`: the position controller frozen (SIGSTOP) until the descent begins (> 3 s)
    -> the attitude controller keeps commanding, enters the failsafe (level hover at hover thrust, then
    descent), and leaves it when the setpoints return (SIGCONT); the vehicle stays up, the run completes."""
    out = tmp_path / "rt"
    proc = start_run(out, "hover", "--mode", "realtime", "--duration", "14")
    wait_started(out, proc)
    time.sleep(5.0)                       # climbed to 1 m (0.5 m/s) and holding
    pid = pid_of(out, "position_controller")
    att_log = out / "logs" / "attitude_controller.log"
    os.kill(pid, signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        # > setpoint_timeout 1 s + failsafe_hold 2 s of wall time: the descent begins. The failsafe runs on
        # the wall clock; on a loaded machine the realtime plant's sim time (the bag's stamps) may lag it,
        # so wait for the attitude controller to say so (at most 20 s) rather than for a fixed time
        time.sleep(3.3)
        while "failsafe: descend" not in att_log.read_text(errors="replace") and time.monotonic() < t_stop + 20:
            time.sleep(0.1)
    finally:
        os.kill(pid, signal.SIGCONT)
    frozen = time.monotonic() - t_stop
    code, stdout, stderr = finish(proc, 180)
    assert code == 0, stderr[-3000:]
    summary = summary_of(stdout)
    assert summary["crashed"] is False and summary["end_reason"] == "completed"

    bag = out / "bag"
    reader = BagReader(bag)
    sp = sorted(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                for _t, _l, m in reader.messages("/vtol/attitude_setpoint"))
    gaps = [(b - a, a, b) for a, b in zip(sp, sp[1:])]
    gap, g0, g1 = max(gaps)
    # the freeze, in sim time (realtime at 1x; at most the wall time frozen, less where the plant lagged)
    assert 1.0 < gap < frozen + 1.0, (frozen, gaps[-5:])
    cmd_t = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
             for _t, _l, m in reader.messages("/vtol/rotor_thrust_cmd")]
    in_gap = [t for t in cmd_t if g0 < t < g1]
    assert len(in_gap) > 0.8 * 200 * gap  # the attitude loop kept commanding at ~200 Hz
    odom = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position.z)
            for _t, _l, m in reader.messages("/vtol/odometry")]
    t, z = [o[0] for o in odom], [o[1] for o in odom]
    zs_gap = [zz for tt, zz in zip(t, z) if g0 < tt < g1]
    assert zs_gap and min(zs_gap) > 0.3   # level hover, then < 1 s of the 0.7 m/s descent (no fall)
    z_end = [zz for tt, zz in zip(t, z) if tt > t[-1] - 0.5]
    assert abs(sum(z_end) / len(z_end) - 1.0) < 0.25   # back to the 1 m reference after recovery

    log = (out / "logs" / "attitude_controller.log").read_text(errors="replace")
    assert "no fresh setpoint" in log and "failsafe: descend" in log
    assert "fresh setpoints again: leaving the failsafe" in log
    diag = statuses(bag, "vtolft/attitude_controller")
    assert any(v.get("failsafe") in ("hold", "descend") for _lvl, _msg, v in diag)
    assert diag[-1][2]["failsafe"] == "off" and int(diag[-1][2]["failsafe_entries"]) >= 1


def odometry_complete(bag: Path) -> float:
    """Every odometry tick (the union of the 120 and 200 Hz ticks) from 0 to the bag's last one is in the
    bag, once; returns that last stamp (s)."""
    stamps = sorted(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                    for _t, _log, m in BagReader(bag).messages("/vtol/odometry"))
    last = stamps[-1]
    ticks = sorted({round(k / 120, 6) for k in range(int(last * 120 + 1e-6) + 1)}
                   | {round(k / 200, 6) for k in range(int(last * 200 + 1e-6) + 1)})
    assert [round(s, 6) for s in stamps] == ticks
    return last


def last_stamp(bag: Path, topic: str) -> float:
    """The latest header stamp (s) of ``topic`` in the bag."""
    return max(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _t, _log, m in BagReader(bag).messages(topic))


def _state(pid: int) -> str:
    """The process state letter of ``pid`` (R, S, T, Z, ...; "" once it is gone)."""
    try:
        return open(f"/proc/{pid}/stat").read().rpartition(")")[2].split()[0]
    except (OSError, IndexError):
        return ""


def test_a_drain_cut_short_is_reported_not_called_complete(tmp_path):
    """The recorder stopped 0.5 s after the plant's start until the run ends it (10 s later, it is continued), then
    kept stopped through the nodes' drain, which is given 0.2 s (``--drain-timeout``): the recorder cannot
    acknowledge the ~10 s of messages it missed, so the bag cannot hold the loop's last messages and must not be
    called complete: exit 2, ``bag_state`` "incomplete" naming the nodes that stopped with messages
    unacknowledged (each says so in its log), the bag still readable, nothing left running. (Before: a drain that
    ran out of time was silent and the same bag was reported "complete".)"""
    out = tmp_path / "run"
    proc = start_run(out, "hover", "--duration", "120", "--drain-timeout", "0.2")
    wait_started(out, proc)
    time.sleep(0.5)         # some of the run in the bag first (an overloaded machine took only 8 samples before)
    pid = pid_of(out, "recorder")
    os.kill(pid, signal.SIGSTOP)
    end = time.monotonic() + 120
    while _state(pid) != "T" and time.monotonic() < end:     # (the signal takes effect asynchronously)
        time.sleep(0.001)
    while _state(pid) == "T" and time.monotonic() < end:     # until the run continues it (RECORDER_STOPPED_LIMIT_S)
        time.sleep(0.002)
    # kept stopped for 3 s: vtolft run continues it once more before it stops the nodes (its _stop_all), so it is
    # stopped again each time it runs; the nodes' 0.2 s drains run out meanwhile
    hold = time.monotonic() + 3.0
    while time.monotonic() < hold:
        if _state(pid) not in ("T", ""):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGSTOP)
        time.sleep(0.0005)
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGCONT)
    code, _stdout, stderr = finish(proc, 240)
    assert code == 2, stderr[-3000:]
    assert "Traceback" not in stderr, stderr[-3000:]
    bag = out / "bag"
    assert_finalised(bag)
    state = json.loads((bag / "vtolft_run.json").read_text())["bag_state"]
    assert state.startswith("incomplete:") and "plant_simulator" in state, state
    assert "--drain-timeout 0.2 s" in state
    assert f"({state})" in stderr
    assert "stopped before the recorder acknowledged" in (out / "logs" / "plant_simulator.log").read_text()
    assert not leftovers(out)


def test_d4_a_stopped_recorder_on_real_processes(tmp_path):
    """Issue 15, defect 4, on real processes: the recorder of a lockstep run stopped (SIGSTOP).
    Continued after 5 s, the run goes on unharmed (the writers kept everything): exit 0, every message
    in the bag. Left stopped, the run ends once it has been stopped for 10 s (before Fast DDS's 20 s lease
    drops it and what is published is silently lost: measured on the old code, a recorder stopped 30 s
    left a bag of 5 s of a 60 s run, exit 0), exit 2, one line naming the recorder, no traceback, the
    bag complete up to where the loop got, no process left.

    The stop comes 0.5 s after the plant's start. A known defect (README, "What happens when", the recorder is
    stopped): after a stop, some writers could never deliver to the recorder again over shared memory (5 of 38 runs
    stopped at the plant's start; under CI load also at 0.5 s); the recorder now takes the loop over UDP (0 of 40
    runs on UDP: a marginal verdict). Should it happen, the run reports the bag incomplete (exit 2,
    "incomplete: <nodes> ..."): that reported outcome, and only that, makes this test xfail, after every other
    check of both runs."""
    from vtolft_ros.orchestrate import RECORDER_STOPPED_LIMIT_S
    runs = {}
    for case, duration in (("continued", "15"), ("left_stopped", "120")):
        out = tmp_path / case
        runs[case] = (out, start_run(out, "hover", "--duration", duration))
    for case, (out, proc) in runs.items():
        wait_started(out, proc)
    time.sleep(0.5)
    pids = {case: pid_of(out, "recorder") for case, (out, _proc) in runs.items()}
    for pid in pids.values():
        os.kill(pid, signal.SIGSTOP)
    time.sleep(5.0)
    os.kill(pids["continued"], signal.SIGCONT)
    known_defect = []
    for case, (out, proc) in runs.items():
        code, stdout, stderr = finish(proc, 240)
        bag = out / "bag"
        assert "Traceback" not in stderr and "RCLError" not in stderr, stderr[-3000:]
        state = json.loads((bag / "vtolft_run.json").read_text())["bag_state"]
        if code == 2 and state.startswith("incomplete:") and f"({state})" in stderr:
            known_defect.append(f"{case}: {state}")      # the known defect, reported as such
            assert_finalised(bag, min_samples=0)
            if case == "left_stopped":
                assert f"the recorder (pid {pids[case]}) was stopped" in stderr
        elif case == "continued":
            assert code == 0, stderr[-3000:]
            loop_counts_exact(counts(bag), 15.0)
            assert summary_of(stdout)["end_reason"] == "completed"
        else:
            assert code == 2, stderr[-3000:]
            line = next(ln for ln in stderr.splitlines() if ln.startswith("vtolft: error:"))
            assert f"the recorder (pid {pids[case]}) was stopped" in line
            assert f"for {RECORDER_STOPPED_LIMIT_S:g} s" in line
            assert_finalised(bag)
            assert json.loads((bag / "vtolft_run.json").read_text())["bag_state"] == "complete"
            # "complete" means every loop topic up to where the loop got, not only the recorder's finished file
            # (seen in CI: odometry 0.235 s of a run that reached 13 s, still called complete)
            reached = float(re.search(r"at sim time ([0-9.]+) s", line).group(1))
            assert odometry_complete(bag) > reached - 0.5
            for topic in ("/vtol/attitude_setpoint", "/vtol/rotor_thrust_cmd", "/vtol/rotor_thrust"):
                assert last_stamp(bag, topic) > reached - 0.5, topic
        assert not leftovers(out), f"processes left running ({case})"
    if known_defect:
        pytest.xfail("known defect (README, the recorder is stopped): " + "; ".join(known_defect))
