# SPDX-License-Identifier: Apache-2.0
"""Issue 15, in-process: hostile or broken peers on the loop topics, honest exit codes, bad files.

Each test reproduces one defect of issue 15 (numbers in the test names) on the node objects, the
analysis, the orchestrator's pieces or the loaders, without DDS. The same attacks on real processes
are in test_hostile_runs.py.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from runkit import crash_scenario
from nodekit import FakePub, ctx, make, nodes, stamp  # noqa: F401  (ctx and nodes are fixtures)
from vtolft_ros.errors import BagError, ConfigError, RunError
from vtolft_ros.nodes import guard as G
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.plant_simulator import PlantSimulatorNode
from vtolft_ros.nodes.position_controller import PositionControllerNode

PY = sys.executable
WALL_CLOCK_NS = 1_765_000_000 * 1_000_000_000     # a stamp from a node left at use_sim_time:=false
FAR_FUTURE_NS = 1_000_000 * 1_000_000_000


def cmd(t_ns, effort=(2.0, 2.0, 2.0, 2.0)):
    m = JointState()
    m.header.stamp = stamp(t_ns)
    m.effort = [float(x) for x in effort]
    return m


def wind(t_ns, v, frame="world"):
    m = Vector3Stamped()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = frame
    m.vector.x, m.vector.y, m.vector.z = v
    return m


def fault(v, marked=False):
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=G.SCHEDULE_MARK, size=4, stride=4)]) if marked \
        else MultiArrayLayout()
    return Float64MultiArray(layout=layout, data=[float(x) for x in v])


def odom(t_ns, z=1.0):
    m = Odometry()
    m.header.stamp = stamp(t_ns)
    m.pose.pose.position.z = z
    m.pose.pose.orientation.w = 1.0
    return m


def att_sp(t_ns):
    m = QuaternionStamped()
    m.header.stamp = stamp(t_ns)
    m.quaternion.w = 1.0
    return m


# ------------------------------------------------------------------------------------------------
# defect 1: one far-future (or wall-clock) stamp must not lock out the real messages

def test_d1_far_future_rotor_command_is_rejected_and_locks_nothing_out_realtime(nodes):
    n = nodes(PlantSimulatorNode, mode="realtime")
    n.k = 600                                           # plant at t = 1 s
    n.on_cmd(cmd(1_000_000_000, (2.0,) * 4))
    n.on_cmd(cmd(FAR_FUTURE_NS, (0.0,) * 4))            # spoofed: 1e6 s
    n.on_cmd(cmd(WALL_CLOCK_NS, (0.0,) * 4))            # a node on the wall clock
    assert n.guard.total["rotor_thrust_cmd"] == 2
    assert "ahead of the plant's sim time" in n.guard.last_reason["rotor_thrust_cmd"]
    n.k = 606
    n.on_cmd(cmd(1_010_000_000, (2.5,) * 4))           # the real controller's next command is used
    assert n.cmd == (1_010_000_000, (2.5,) * 4)
    # within the tolerance the order rule holds, and can hold back later commands only that long
    n.on_cmd(cmd(1_010_000_000 + int(0.04e9), (2.6,) * 4))
    n.on_cmd(cmd(1_020_000_000, (2.7,) * 4))
    assert n.cmd[1] == (2.6,) * 4


def test_d1_controllers_reject_odometry_and_setpoints_ahead_of_their_clock(nodes):
    for mode in ("realtime", "lockstep"):
        pc = nodes(PositionControllerNode, mode=mode, use_sim_time=True)     # sim clock at 0 (no /clock yet)
        pc.on_odometry(odom(FAR_FUTURE_NS))
        pc.on_odometry(odom(WALL_CLOCK_NS))
        assert pc.guard.total["odometry"] == 2 and pc.state is None
        assert "ahead of this node's sim clock" in pc.guard.last_reason["odometry"]
        pc.on_odometry(odom(int(1e9 / 120)))
        assert pc.state is not None and pc.state[0] == int(1e9 / 120)
        ac = nodes(AttitudeControllerNode, mode=mode, use_sim_time=True)
        ac.on_att_sp(att_sp(WALL_CLOCK_NS))
        ac.on_thr_sp(wind(WALL_CLOCK_NS, (0.0, 0.0, 10.0)))
        assert ac.guard.total["attitude_setpoint"] == 1 and ac.guard.total["thrust_setpoint"] == 1
        ac.on_att_sp(att_sp(0))
        ac.on_thr_sp(wind(0, (0.0, 0.0, 10.0)))
        assert ac.setpoint is not None and ac.setpoint[0] == 0
        ac.on_odometry(odom(FAR_FUTURE_NS))
        assert ac.state is None and ac.guard.total["odometry"] == 1


# ------------------------------------------------------------------------------------------------
# defect 8: a wind stamped in the future locks out all later wind, the schedule's included

def test_d8_future_wind_is_rejected_and_the_schedule_still_applies(nodes):
    n = nodes(PlantSimulatorNode)
    n.on_wind(wind(WALL_CLOCK_NS, (3.0, 0.0, 0.0)))
    n.on_wind(wind(FAR_FUTURE_NS, (3.0, 0.0, 0.0)))
    assert n.pending_wind is None and n.guard.total["wind"] == 2
    assert "ahead of the plant's sim time" in n.guard.last_reason["wind"]
    n.on_wind(wind(0, (4.0, 0.0, 0.0), G.SCHEDULE_WIND_FRAME))   # the scenario's wind at t = 0
    assert n.pending_wind == (4.0, 0.0, 0.0) and n.inputs_received == 1


# ------------------------------------------------------------------------------------------------
# defect 7: extra valid user messages must not count towards the lockstep input barriers

def test_d7_only_scheduled_inputs_count_for_the_barriers(nodes):
    n = nodes(PlantSimulatorNode, input_barriers=[0.5], input_barrier_counts=[2])
    n.on_fault(fault((0.0, 0.0, 0.0, 0.0)))                     # a user's valid fault: applied, not counted
    n.on_wind(wind(0, (1.0, 0.0, 0.0)))                         # a user's valid wind: the same
    assert n.pending_fault == (0.0,) * 4 and n.pending_wind == (1.0, 0.0, 0.0)
    assert n.inputs_received == 0 and n.user_inputs == 2
    n.on_fault(fault((0.1, 0.0, 0.0, 0.0), marked=True))
    n.on_wind(wind(0, (2.0, 0.0, 0.0), G.SCHEDULE_WIND_FRAME))
    assert n.inputs_received == 2


def test_d7_the_schedule_player_marks_its_messages_and_the_plant_reads_the_mark_from_bytes(nodes):
    from vtolft_ros.nodes.plant_simulator import _marked
    from vtolft_ros.nodes.scenario_player import SchedulePlayer

    class FakeNode:
        def create_publisher(self, ty, topic, qos):
            return FakePub(ty)
    player = SchedulePlayer(FakeNode(), [(0.0, "fault", (0.1, 0.0, 0.0, 0.0)), (0.0, "wind", (4.0, 0.0, 0.0))])
    assert player.play(0.0) == 2
    f = player.pub_fault.msgs[0]
    w = player.pub_wind.msgs[0]
    assert f.layout.dim[0].label == G.SCHEDULE_MARK and list(f.data) == [0.1, 0.0, 0.0, 0.0]
    assert w.header.frame_id == G.SCHEDULE_WIND_FRAME
    assert _marked("fault", serialize_message(f)) and _marked("wind", serialize_message(w))
    assert not _marked("fault", serialize_message(fault((0.1, 0, 0, 0))))
    assert not _marked("wind", serialize_message(wind(0, (4.0, 0.0, 0.0))))
    assert not _marked("fault", b"\x00\x01") and not _marked("wind", b"")


# ------------------------------------------------------------------------------------------------
# defect 2: a flood on fault/wind is handled in bounded work per plant step and reported

def test_d2_a_wind_flood_costs_one_decode_per_step_and_is_reported(nodes):
    n = nodes(PlantSimulatorNode, mode="realtime")
    data = [serialize_message(wind(0, (float(i % 7), 0.0, 0.0))) for i in range(5000)]
    bad = serialize_message(wind(0, (math.nan, 0.0, 0.0)))
    for i, d in enumerate(data):
        n.on_user_raw("wind", bad if i % 2 else d)
    n.on_user_raw("wind", data[-1])
    assert n.guard.total["wind"] == 0            # nothing decoded yet: the callbacks only keep the latest
    n.begin_tick(0, 0)                           # one plant step: the latest one is decoded and used
    assert n.wind.mean == pytest.approx((4999 % 7, 0.0, 0.0)) or tuple(n.wind.mean) == (4999 % 7, 0.0, 0.0)
    assert n.guard.superseded["wind"] == 5000
    vals = {}
    level, message = n.guard.diag(vals)
    assert level == G.WARN and "flood" in message and "wind 5001 messages" in message
    assert vals["superseded.wind"] == 5000 and vals["flood_periods.wind"] == 1


# ------------------------------------------------------------------------------------------------
# defect 4: a subscriber that stops acknowledging (stalled recorder) must not kill the plant with a
# raw RCLError; the loop waits, and past the stall timeout ends naming the topic and its subscribers

def _rcl_error():
    from rclpy._rclpy_pybind11 import RCLError
    return RCLError("Failed to publish: ... timeout")


class BlockedPub(FakePub):
    def __init__(self, msg_type, failures):
        super().__init__(msg_type)
        self.failures = failures
        self.topic_name = "/vtol/odometry"

    def publish(self, msg):
        if self.failures > 0:
            self.failures -= 1
            raise _rcl_error()
        super().publish(msg)


def test_d4_publish_blocked_by_a_stalled_subscriber_retries_then_ends_naming_it(nodes, capsys):
    from vtolft_ros.nodes.common import SafePublisher
    n = nodes(PlantSimulatorNode, stall_timeout=0.3)
    n.pub_odom = SafePublisher(n, BlockedPub(Odometry, failures=3), 0.3)    # a short stall: it recovers
    n.started = True
    n.run_ticks()
    assert not n.finished and len(n.pub_odom._pub.msgs) == 1 and n.phase == "await_cmd"
    n2 = nodes(PlantSimulatorNode, stall_timeout=0.3)
    n2.pub_odom = SafePublisher(n2, BlockedPub(Odometry, failures=10 ** 9), 0.3)   # it never does
    n2.started = True
    n2.run_ticks()
    out = capsys.readouterr().out
    assert n2.finished and n2.exit_code == 4
    assert "stalled: publishing on /vtol/odometry failed" in out and "subscribers:" in out


# ------------------------------------------------------------------------------------------------
# defect 15: no spurious failsafe at a realtime start (the plant starts after the outputs matched)

def test_d15_setpoint_age_at_start_counts_from_the_first_odometry(nodes, monkeypatch):
    n = nodes(AttitudeControllerNode, mode="realtime")
    wall = {"t": 100.0}
    monkeypatch.setattr(n, "wall_sim_s", lambda: wall["t"])
    n._start()                                  # outputs matched at t = 100
    wall["t"] = 103.0                           # the plant started 3 s later (it waits for everyone)
    n.on_odometry(odom(0))
    wall["t"] = 103.2
    n.pub_cmd.clear()
    n.on_timer()                                # the first setpoint is on its way: no failsafe
    assert n.failsafe is None and n.failsafe_count == 0 and not n.pub_cmd.msgs
    wall["t"] = 104.3                           # but a setpoint that never comes still triggers it
    n.on_odometry(odom(int(1.2e9)))
    n.on_timer()
    assert n.failsafe is not None


# ------------------------------------------------------------------------------------------------
# defect 3: the analysis uses what the loop used (the first published message of a repeated stamp)

@pytest.mark.parametrize("received", ["after", "before"])
def test_d3_duplicated_and_spoofed_messages_leave_the_metrics_equal(tmp_path, received):
    """The copies are published after the loop's message (an echo cannot precede what it echoes); the
    recorder receives them after it ("after"), or, where the loop's publisher was preempted while
    delivering, before it ("before": recorded first, with a later send timestamp)."""
    from vtolft_ros.analysis.analyze import analyze_bag
    from vtolft_ros.bag.reader import BagReader
    from vtolft_ros.bag.sim_bag import write_sim_bag
    from vtolft_ros.bag.writer import BagWriter
    from vtolft_ros.core.scenario import load_scenario
    from vtolft_ros.core.simulation import simulate
    from vtolft_ros import wire as O

    sc = load_scenario("hover")
    res = simulate(sc, duration=12.0)
    clean = write_sim_bag(res, sc, tmp_path / "clean")
    spoofed = tmp_path / "spoofed"
    src = BagReader(clean)
    w = BagWriter(spoofed)
    echoed = 0
    for topic, log_ns, data in src.messages(raw=True):
        if not w.has_topic(topic):
            w.add_topic(topic, src.topics[topic], src.qos_profiles.get(topic) or None)
        copy = None
        if topic == "/vtol/odometry":        # an echo with the same stamp, 1 m higher and moving
            copy = O.odometry(log_ns, (0.0, 0.0, 2.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            echoed += 1
        elif topic == "/vtol/rotor_thrust":  # and a spoofed actual thrust for the energy
            copy = O.joint_state(log_ns, effort=(5.0, 5.0, 5.0, 5.0))
        sent = 10_000 + log_ns                # wall-clock send times; the copy is sent 50 us later
        if copy is not None and received == "before":
            w.write(topic, copy, log_ns, sent + 50_000)
        w.write(topic, data, log_ns, sent)
        if copy is not None and received == "after":
            w.write(topic, copy, log_ns, sent + 50_000)
    w.close()
    shutil.copy(clean / "vtolft_run.json", spoofed / "vtolft_run.json")
    a, _ = analyze_bag(clean)
    b, _ = analyze_bag(spoofed)
    assert echoed > 1000
    for key in ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s"):
        assert b[key] == a[key], key


# ------------------------------------------------------------------------------------------------
# defect 5: two runs given the same --domain-id

HOLD = ("import sys, time; from vtolft_ros.orchestrate import DomainLease; l = DomainLease({id}); "
        "print(l.id, flush=True); time.sleep(60)")


def test_d5_an_explicit_domain_id_held_by_another_run_is_refused(ros_domain_id):
    from vtolft_ros.orchestrate import DomainLease
    free = DomainLease()           # find a free id, release it, let another process take it
    i = free.id
    free.release()
    holder = subprocess.Popen([PY, "-c", HOLD.format(id=i)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == str(i)
        with pytest.raises(RunError, match=rf"domain id {i} is in use by another vtolft run \(pid {holder.pid}"):
            DomainLease(i)
    finally:
        holder.kill()
        holder.wait()
    # the test process's own lease (conftest) is shared with the runs it starts: an ancestor's lease
    r = subprocess.run([PY, "-c", "from vtolft_ros.orchestrate import DomainLease; "
                        f"print(DomainLease({ros_domain_id}).id)"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == str(ros_domain_id), r.stderr


# ------------------------------------------------------------------------------------------------
# defects 9 and 13: exit codes, bounded --duration / --time-scale, cannot keep up

def test_d9_a_crashed_vehicle_exits_3(tmp_path, capsys):
    from vtolft_ros.cli import EXIT_CRASHED, main
    assert EXIT_CRASHED == 3
    assert main(["sim", str(crash_scenario(tmp_path)), "--json"]) == 3
    out = capsys.readouterr()
    assert json.loads(out.out)["crashed"] is True and "crashed" in out.err
    assert main(["sim", "hover", "--duration", "2", "--json"]) == 0


def test_d13_duration_and_time_scale_are_bounded(capsys, nodes):
    from vtolft_ros.cli import build_parser
    from vtolft_ros.nodes.common import StartupError
    from vtolft_ros.cli import validate_run_args
    try:   # a subprocess: before the fix this never ended
        r = subprocess.run([PY, "-m", "vtolft_ros.cli", "sim", "hover", "--duration", "1e300"], capture_output=True,
                           text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("vtolft sim --duration 1e300 did not end")
    assert r.returncode == 2 and "--duration 1e+300: must be" in r.stderr
    ap = build_parser()
    for argv, what in ((["run", "hover", "--duration", "1e300"], "--duration"),
                       (["run", "hover", "--time-scale", "1e6"], "--time-scale"),
                       (["run", "hover", "--time-scale", "1e-9"], "--time-scale")):
        with pytest.raises(ConfigError, match=what):
            validate_run_args(ap.parse_args(argv))
    with pytest.raises(StartupError, match="duration"):
        nodes(PlantSimulatorNode, duration=1e300)


def test_d13_realtime_loop_that_cannot_keep_up_ends_with_exit_5(nodes, capsys):
    from vtolft_ros.nodes.plant_simulator import CANNOT_KEEP_UP
    n = nodes(PlantSimulatorNode, mode="realtime", time_scale=10.0, max_lag=0.2, duration=3.0)
    step = n.plant.step

    def slow_step(*a):           # 1 ms per 1/600 s step at 10x: six times too slow
        time.sleep(0.001)
        return step(*a)
    n.plant.step = slow_step
    n.started = True
    n.loop_wall0 = time.perf_counter()
    n.realtime_loop()
    out = capsys.readouterr().out
    assert CANNOT_KEEP_UP == 5 and n.exit_code == 5
    # the end report the orchestrator reads (the latched plant_simulator/status), and the log line for people
    from vtolft_ros.topics import ENDED, parse_status
    end = parse_status((kv.key, kv.value) for kv in n.pub_status.msgs[-1].values)
    assert end["state"] == ENDED and end["exit_code"] == 5
    assert end["cannot_keep_up"] and end["end_reason"].startswith("cannot keep up")
    assert json.loads(out.split("VTOLFT_END ", 1)[1].splitlines()[0]) == n.end_report


# ------------------------------------------------------------------------------------------------
# defect 11: disk full during recovery

@pytest.fixture
def small_fs(tmp_path):
    """A 2 MB tmpfs if we may mount one (root), else None."""
    d = tmp_path / "small"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        yield None
        return
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def make_part(bagdir: Path, seconds: float = 6.0) -> float:
    """A recorder's .part file (a writer that never closed) with `seconds` of odometry; returns its end (s)."""
    from vtolft_ros.bag.writer import BagWriter
    from vtolft_ros import wire as O
    w = BagWriter(bagdir, chunk_size=64 * 1024)
    w.add_topic("/vtol/odometry", "nav_msgs/msg/Odometry")
    n = int(seconds * 280)
    for k in range(n):
        t = int(k * 1e9 / 280)
        w.write("/vtol/odometry", O.odometry(t, (0.0, 0.0, 1.0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0)), t)
    w.flush()
    part = next(bagdir.glob("*.part"))
    keep = part.read_bytes()
    w.close()
    for f in bagdir.iterdir():
        f.unlink()
    part.write_bytes(keep)
    return (n - 1) / 280


def fill(fs: Path, leave: int):
    free = shutil.disk_usage(fs).free
    with open(fs / "filler", "wb") as f:
        f.write(b"\0" * max(0, free - leave))


def test_d11_recovery_on_a_full_disk_keeps_the_part_as_the_bag(small_fs, tmp_path, monkeypatch):
    from vtolft_ros.bag.reader import BagReader
    from vtolft_ros.orchestrate import finalise_bag, write_json
    fs = small_fs
    if fs is None:            # not root: simulate ENOSPC at the write layer
        fs = tmp_path / "sim"
        fs.mkdir()
    bag = fs / "bag"
    bag.mkdir()
    end_s = make_part(bag)
    part = next(bag.glob("*.part"))
    if small_fs is not None:
        fill(fs, leave=part.stat().st_size // 4)
    else:
        real_free = shutil.disk_usage

        def du(p):
            u = real_free(p)
            return type(u)(u.total, u.used, part.stat().st_size // 4)
        monkeypatch.setattr(shutil, "disk_usage", du)
    state = finalise_bag(bag, t_reached=end_s + 4.4)
    names = sorted(p.name for p in bag.iterdir())
    assert names == [part.name], names                     # nothing half-written next to it
    assert "readable as it is" in state and str(part) in state
    assert "covers sim time 0 to" in state and "4.4 s of the run" in state
    rd = BagReader(bag)
    assert rd.message_count > 0 and rd.truncated
    if small_fs is None:
        return
    with open(fs / "filler2", "wb") as f:      # now really full: the run description cannot be written
        f.write(b"\0" * shutil.disk_usage(fs).free)
    ok = write_json(bag / "vtolft_run.json", {"x": "y" * 100_000})
    if small_fs is not None:
        assert not ok and not (bag / "vtolft_run.json").exists()
        assert sorted(p.name for p in bag.iterdir()) == [part.name]


def test_d11_recovery_with_room_rewrites_and_states_the_time_covered(tmp_path):
    from vtolft_ros.orchestrate import finalise_bag
    bag = tmp_path / "bag"
    bag.mkdir()
    end_s = make_part(bag)
    state = finalise_bag(bag, t_reached=end_s + 1.0)
    assert (bag / "metadata.yaml").is_file() and not list(bag.glob("*.part")) and not list(bag.glob("*.recovering"))
    assert state.startswith("recovered, truncated") and "covers sim time 0 to" in state
    assert "~0.5 s" not in state


# ------------------------------------------------------------------------------------------------
# defect 12: every parser error is a one-line message with exit 2

FILES = settings(max_examples=30, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
DEEP = [b"[" * 600 + b"]" * 600, b"{a: " * 600 + b"1" + b"}" * 600, b"- " * 700 + b"x",
        b"\xff\xfe\x00bad", "durée: 1".encode("latin-1"), b"\x00" * 64]


def garbage():
    return st.one_of(st.binary(max_size=300), st.sampled_from(DEEP),
                     st.integers(1, 700).map(lambda n: b"a: " + b"[" * n + b"]" * n))


@FILES
@given(data=garbage())
def test_d12_fuzz_scenario_loader_raises_only_config_error(tmp_path_factory, data):
    from vtolft_ros.core.scenario import load_scenario
    p = tmp_path_factory.mktemp("scen") / "s.yaml"
    p.write_bytes(data)
    try:
        load_scenario(str(p))
    except ConfigError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 2000
    # (a random file that happens to be a valid scenario is fine too)


@FILES
@given(data=garbage())
def test_d12_fuzz_bag_metadata_raises_only_bag_error(tmp_path_factory, data):
    from vtolft_ros.analysis.rundata import load_run
    bag = tmp_path_factory.mktemp("bag")
    (bag / "metadata.yaml").write_bytes(data)
    (bag / "vtolft_run.json").write_bytes(data)
    with pytest.raises(BagError) as ei:
        load_run(bag)
    assert "\n" not in str(ei.value) and len(str(ei.value)) < 2000


def test_d12_cli_bad_files_are_one_line_and_exit_2(tmp_path, capsys):
    from vtolft_ros.cli import main
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_bytes(b"\xff\xfe garbage \x00")
    deep = tmp_path / "deep"
    deep.mkdir()
    (deep / "metadata.yaml").write_bytes(DEEP[0])
    scen = tmp_path / "bin.yaml"
    scen.write_bytes(os.urandom(64) + b"\xff")
    deep_scen = tmp_path / "deep.yaml"
    deep_scen.write_bytes(DEEP[1])
    for argv in (["analyze", str(bag)], ["analyze", str(deep)], ["run", str(scen)], ["sim", str(scen)],
                 ["run", str(deep_scen)], ["check", str(scen)]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2, (argv, err[-2000:])
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vtolft: error: "), (argv, err[-2000:])


# ------------------------------------------------------------------------------------------------
# defect 15: warnings after the plant ended are not relayed; a stopped process is named

def diag_msg(name, level, message, values):
    from vtolft_ros.nodes import convert as C
    return C.diagnostics(0, name, level, message, values)


def test_d15_no_relayed_warnings_once_the_plant_has_ended(tmp_path, caplog):
    """The run relays the nodes' warnings to its logger (`vtolft run` shows them on stderr), not once the plant ended."""
    from vtolft_ros.core.scenario import load_scenario
    from vtolft_ros.orchestrate import Run
    run = Run(load_scenario("hover"), "proposed", "realtime", tmp_path / "r", progress=False)
    run._on_diagnostics(diag_msg("vtolft/position_controller", G.WARN, "odometry stale for 0.6 s", {}))
    assert "odometry stale" in caplog.text          # during the run: relayed
    caplog.clear()
    run._warned.clear()
    run._on_diagnostics(diag_msg("vtolft/plant_simulator", G.OK, "completed", {"end_reason": "completed"}))
    run._on_diagnostics(diag_msg("vtolft/attitude_controller", G.WARN, "odometry stale for 0.6 s: not commanding",
                                 {}))
    assert "odometry stale" not in caplog.text


def test_d15_a_stopped_process_is_named(tmp_path):
    from vtolft_ros.core.scenario import load_scenario
    from vtolft_ros.orchestrate import Proc, Run
    run = Run(load_scenario("hover"), "proposed", "lockstep", tmp_path / "r", progress=False)
    (tmp_path / "r").mkdir()
    run.procs["recorder"] = Proc("recorder", ["sleep", "30"], tmp_path / "r" / "rec.log", dict(os.environ))
    run.procs["plant_simulator"] = Proc("plant_simulator", ["sleep", "30"], tmp_path / "r" / "p.log",
                                        dict(os.environ))
    try:
        os.kill(run.procs["recorder"].p.pid, signal.SIGSTOP)
        deadline = time.monotonic() + 10
        while "recorder" not in run._stopped_hint() and time.monotonic() < deadline:
            time.sleep(0.05)
        hint = run._stopped_hint()
        assert "recorder" in hint and "stopped" in hint and "plant_simulator" not in hint
    finally:
        codes = run._stop_all()           # a stopped process is continued first, then stopped normally
    assert codes["recorder"] is not None
