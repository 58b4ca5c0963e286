# SPDX-License-Identifier: Apache-2.0
"""The recorder node as a real subprocess: exact counts on SIGINT, sim time, recovery after SIGKILL."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from vtolft_ros.bag.reader import open_bag
from vtolft_ros.bag.writer import write_metadata_from_mcap

REPO = Path(__file__).resolve().parent.parent


def _reserve_domain_id() -> tuple[int, object]:
    """A ROS domain for this test process only: 102..200 (disjoint from conftest's pid-based 1..101),
    reserved with an exclusive lock file so concurrent test processes never share one."""
    import fcntl
    import tempfile

    for k in range(99):
        domain = 102 + (os.getpid() + k) % 99
        f = open(os.path.join(tempfile.gettempdir(), f"vtolft_ros_test_domain_{domain}.lock"), "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return domain, f
        except OSError:
            f.close()
    return 1 + os.getpid() % 101, None


DOMAIN_ID, _DOMAIN_LOCK = _reserve_domain_id()  # held (lock file open) for the life of this process


def _ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="module")
def ros():
    """An rclpy context of this test process in the same isolated domain as the recorder."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # read by the RMW at context creation
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID, args=[])
    yield ctx
    rclpy.try_shutdown(context=ctx)


class Recorder:
    def __init__(self, output: Path, topics: list[str] | None, *extra: str, env: dict | None = None):
        cmd = [sys.executable, "-m", "vtolft_ros.bag.recorder", "--ros-args", "-p", f"output:={output}", *extra]
        if topics is not None:
            cmd += ["-p", f"topics:=[{','.join(topics)}]"]
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env or _ros_env(), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.out: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.out.append(line)
            self.lines.put(line)

    def wait_ready(self, timeout: float = 15.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            if line.startswith("recorder ready"):
                return
        self.kill()
        pytest.fail(f"recorder not ready (rc={self.proc.poll()}): {''.join(self.out)} {self.proc.stderr.read()}")

    def stop(self, sig: int, timeout: float = 15.0) -> int:
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"recorder did not exit after signal {sig}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


def _publishers(ctx, spec: dict[str, type], depth: int):
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    node = rclpy.create_node(f"recorder_test_pub_{os.getpid()}", context=ctx)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pubs = {topic: node.create_publisher(cls, topic, qos) for topic, cls in spec.items()}
    deadline = time.monotonic() + 15
    while not all(p.get_subscription_count() >= 1 for p in pubs.values()):
        assert time.monotonic() < deadline, "recorder subscriptions never matched"
        time.sleep(0.05)
    return node, pubs


def _all_acked(pubs, timeout_s: float = 20.0) -> None:
    from rclpy.duration import Duration

    for topic, p in pubs.items():
        assert p.wait_for_all_acked(Duration(seconds=timeout_s)), f"messages on {topic} not acknowledged"


def _stop_once_acked(rec: Recorder, node, pubs, sig: int) -> None:
    """Every message acknowledged by the recorder, a moment to write them, then ``sig``: a clean exit (0)."""
    _all_acked(pubs)
    time.sleep(0.3)
    assert rec.stop(sig) == 0
    node.destroy_node()


def _wait_on_disk(bagdir: Path, n: int, timeout_s: float = 10.0) -> int:
    """Messages readable from the live ``.part`` file, polled until all ``n`` are there (or timeout)."""
    from vtolft_ros.bag.reader import McapScan

    deadline = time.monotonic() + timeout_s
    count = 0
    while time.monotonic() < deadline:
        parts = list(bagdir.glob("*.mcap.part"))
        count = sum(McapScan(parts[0]).channel_counts.values()) if parts else 0
        if count >= n:
            break
        time.sleep(0.1)
    return count


def test_sigint_finalises_bag_with_exact_counts_and_sim_time(tmp_path, ros):
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    n = 300
    out = tmp_path / "bag"
    topics = {"/vtol/odometry": Odometry, "/vtol/thrust_setpoint": Vector3Stamped, "/vtol/rotor_thrust": JointState}
    rec = Recorder(out, list(topics) + ["/clock"], "-p", "use_sim_time:=true")
    try:
        rec.wait_ready()
        node, pubs = _publishers(ros, {**topics, "/clock": Clock}, depth=n + 10)
        clock = Clock()
        clock.clock.sec = 100
        pubs["/clock"].publish(clock)
        _all_acked({"/clock": pubs["/clock"]})
        time.sleep(0.5)  # the recorder's time source has taken /clock = 100 s
        wall0 = time.time_ns()
        for i in range(n):
            o = Odometry()
            o.pose.pose.position.x = float(i)
            pubs["/vtol/odometry"].publish(o)
            v = Vector3Stamped()
            v.vector.z = float(i)
            pubs["/vtol/thrust_setpoint"].publish(v)
            pubs["/vtol/rotor_thrust"].publish(JointState(name=["rotor_1"], effort=[float(i)]))
        wall1 = time.time_ns()
        _stop_once_acked(rec, node, pubs, signal.SIGINT)
    finally:
        rec.kill()
    assert "recorder finished: %d messages" % (3 * n + 1) in "".join(rec.out)
    # publish time = the middleware's send timestamp (wall clock, as rosbag2 records it), not the log time
    from vtolft_ros.bag.reader import McapScan
    scan = McapScan(out / "bag_0.mcap")
    sent: dict[str, list[int]] = {}
    for channel, m in scan.iter_raw(file_order=True):
        sent.setdefault(channel.topic, []).append(m.publish_time)
    for topic in topics:
        assert len(sent[topic]) == n
        assert all(wall0 <= t <= wall1 for t in sent[topic]), topic
        assert sent[topic] == sorted(sent[topic]), topic     # one publisher: in send order
    assert sorted(p.name for p in out.iterdir()) == ["bag_0.mcap", "metadata.yaml"]

    r = open_bag(out)
    assert not r.truncated
    assert r.message_counts == {**{t: n for t in topics}, "/clock": 1}
    xs = [m.pose.pose.position.x for _, _, m in r.messages("/vtol/odometry")]
    assert xs == [float(i) for i in range(n)]
    log_times = {t for topic, t, _ in r.messages() if topic != "/clock"}
    assert log_times == {100 * 10**9}  # log time is the /clock-driven sim time
    # the offered QoS of the publishers, as rosbag2 records it (history is not discoverable)
    assert "reliability: reliable" in r.qos_profiles["/vtol/odometry"]
    assert "durability: volatile" in r.qos_profiles["/vtol/odometry"]

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as ar:
        assert {c.topic: c.msgcount for c in ar.connections} == r.message_counts
        efforts = [float(ar.deserialize(raw, c.msgtype).effort[0])
                   for c, _, raw in ar.messages([c for c in ar.connections if c.topic == "/vtol/rotor_thrust"])]
    assert efforts == [float(i) for i in range(n)]


def test_a_recorder_that_falls_behind_logs_stamped_messages_on_its_own_clock(tmp_path, ros):
    """A recorder that lags the loop (here: stopped while 12 s of sim time go by, as on a loaded machine) still
    logs every stamped message at its stamp, never before it: its sim time is the last /clock it recorded (its
    own reliable, keep-all subscription, taken in receive order with the data), not rclpy's time source, whose
    depth-1 best-effort /clock subscription holds only the newest /clock when the backlog is taken, so the
    messages before it were judged against a stale clock (more than the 10 s window behind: logged at it)."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    out = tmp_path / "bag"
    rec = Recorder(out, ["/vtol/odometry", "/clock"], "-p", "use_sim_time:=true")
    try:
        rec.wait_ready()
        node, pubs = _publishers(ros, {"/vtol/odometry": Odometry, "/clock": Clock}, depth=1000)
        pubs["/clock"].publish(Clock())
        _all_acked({"/clock": pubs["/clock"]})
        time.sleep(0.5)                      # the recorder has taken /clock = 0
        rec.proc.send_signal(signal.SIGSTOP)
        try:
            for k in range(1, 241):          # 12 s of sim time (more than the 10 s window): odometry at 20 Hz,
                t_ns = k * 50_000_000        # /clock at 10 Hz (a backlog the transport holds whole)
                if k % 2 == 0:
                    c = Clock()
                    c.clock.sec, c.clock.nanosec = divmod(t_ns, 10**9)
                    pubs["/clock"].publish(c)
                o = Odometry()
                o.header.stamp.sec, o.header.stamp.nanosec = divmod(t_ns + 2_000_000, 10**9)  # ahead of /clock
                pubs["/vtol/odometry"].publish(o)
        finally:
            rec.proc.send_signal(signal.SIGCONT)
        _stop_once_acked(rec, node, pubs, signal.SIGINT)
    finally:
        rec.kill()
    from mcap.reader import make_reader

    from vtolft_ros.wire import header
    stamps, logged = [], []
    with open(out / "bag_0.mcap", "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            if ch.topic == "/vtol/odometry":
                stamps.append(header(m.data)[0])
                logged.append(m.log_time)
    assert len(stamps) == 240
    assert logged == stamps              # each at its stamp (2 ms ahead of the last /clock)


def test_latched_changes_published_while_the_recorder_lags_all_reach_the_bag(tmp_path, ros):
    """fault_active is latched (transient local, keep last 1: a late subscriber gets the value in force). Keep
    last 1 holds one sample: a change published before a lagging reader acknowledged the previous one overwrote
    it, and the bag lost it (a composed lockstep run on a loaded machine lacked its t = 1 s fault change). The
    plant's latched publisher holds the later changes, in order with their stamps, until the reader catches up."""
    from sensor_msgs.msg import JointState

    from vtolft_ros.nodes.common import latched_publisher

    from nav_msgs.msg import Odometry

    out = tmp_path / "bag"
    rec = Recorder(out, ["/vtol/fault_active", "/vtol/odometry"])
    try:
        rec.wait_ready()
        node, loop = _publishers(ros, {"/vtol/odometry": Odometry}, depth=20000)
        odom = loop["/vtol/odometry"]
        pub = latched_publisher(node, JointState, "/vtol/fault_active", timeout_s=10.0)
        deadline = time.monotonic() + 15
        while pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "recorder subscription never matched"
            time.sleep(0.05)

        def change(k):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 100_000_000, 10**9)
            m.position = [0.01 * k, 0.0, 0.0, 0.0]
            pub.publish(m)

        change(0)
        _all_acked({"fault_active": pub})
        rec.proc.send_signal(signal.SIGSTOP)
        try:
            for k in range(1, 21):         # 20 changes while the recorder takes nothing (at most 1 goes out),
                change(k)                  # amid the loop's traffic (which fills the transport's buffers)
                for _ in range(150):
                    odom.publish(Odometry())
                    pub.pump()             # as the plant does every tick
            assert pub.held >= 19
        finally:
            rec.proc.send_signal(signal.SIGCONT)
        assert pub.flush(20.0)
        _stop_once_acked(rec, node, {"fault_active": pub, **loop}, signal.SIGINT)
    finally:
        rec.kill()
    from mcap.reader import make_reader

    from vtolft_ros.wire import header
    got = []
    with open(out / "bag_0.mcap", "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            if ch.topic == "/vtol/fault_active":
                got.append(header(m.data)[0])
    assert got == [k * 100_000_000 for k in range(21)]


def test_sigkill_leaves_recoverable_part_file(tmp_path, ros):
    from geometry_msgs.msg import Vector3Stamped

    n = 5000
    out = tmp_path / "killed"
    rec = Recorder(out, ["/vtol/wind"], "-p", "flush_interval:=0.2")
    try:
        rec.wait_ready()
        node, pubs = _publishers(ros, {"/vtol/wind": Vector3Stamped}, depth=n)
        for i in range(n):
            v = Vector3Stamped()
            v.vector.x = float(i)
            pubs["/vtol/wind"].publish(v)
        _all_acked(pubs)
        on_disk = _wait_on_disk(out, n)  # the recorder flushes its open chunk within ~flush_interval
        assert rec.stop(signal.SIGKILL) == -signal.SIGKILL
        node.destroy_node()
    finally:
        rec.kill()
    assert sorted(p.name for p in out.iterdir()) == ["killed_0.mcap.part"]

    r = open_bag(out)
    assert r.truncated
    xs = [m.vector.x for _, _, m in r.messages()]
    assert on_disk <= len(xs) <= n  # everything that had reached the file survives the kill
    assert len(xs) >= 0.9 * n
    assert xs == [float(i) for i in range(len(xs))]

    write_metadata_from_mcap(out)
    r2 = open_bag(out)
    assert not r2.truncated and r2.message_counts == {"/vtol/wind": len(xs)}
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as ar:
        assert sum(c.msgcount for c in ar.connections) == len(xs)


def test_sigterm_and_default_topic_list(tmp_path, ros):
    from std_msgs.msg import Float64MultiArray

    from vtolft_ros import topics as contract

    out = tmp_path / "all"
    rec = Recorder(out, None)  # no 'topics' parameter: every contract topic under /vtol
    try:
        rec.wait_ready()
        node, pubs = _publishers(ros, {"/vtol/fault": Float64MultiArray}, depth=20)
        for i in range(10):
            pubs["/vtol/fault"].publish(Float64MultiArray(data=[0.1 * i, 0.0, 0.0, 0.0]))
        _stop_once_acked(rec, node, pubs, signal.SIGTERM)
    finally:
        rec.kill()
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {contract.resolve(t): (10 if t is contract.FAULT_IN else 0) for t in contract.ALL_TOPICS}
    types = {t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in meta["topics_with_message_count"]}
    assert types == {contract.resolve(t): t.type for t in contract.ALL_TOPICS}
    never = [t for t in meta["topics_with_message_count"] if t["message_count"] == 0]
    assert all(t["topic_metadata"]["offered_qos_profiles"] == [] for t in never)
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as ar:
        assert {c.topic: c.msgcount for c in ar.connections} == counts
        data = [list(ar.deserialize(raw, c.msgtype).data) for c, _, raw in ar.messages()]
    assert [d[0] for d in data] == pytest.approx([0.1 * i for i in range(10)])


def _shm_ports(pid) -> int:
    """Fast DDS shared-memory segments mapped by process ``pid``."""
    return sum("/dev/shm/fastrtps" in line for line in Path(f"/proc/{pid}/maps").read_text().splitlines())


def _udp_addresses(pid) -> set[str]:
    """Local IPv4 addresses of the UDP sockets process ``pid`` holds (/proc/<pid>/fd matched to /proc/net/udp)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    addrs = set()
    for line in Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if cols[9] in inodes:
            hex_ip = cols[1].split(":")[0]
            addrs.add(".".join(str(int(hex_ip[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return addrs


def test_the_recorder_of_a_run_takes_the_loop_over_loopback_udp_not_shared_memory(tmp_path, ros):
    """recorder_env (the recorder of `vtolft run`, the bench and the launch file with LOCALHOST discovery): no
    shared-memory port (a recorder stopped while writers delivered over shared memory could lose whole writers),
    every socket on 127.0.0.1, and it still records what a LOCALHOST process publishes, all of it."""
    from geometry_msgs.msg import Vector3Stamped

    from vtolft_ros.orchestrate import fastdds_profile_env, recorder_env
    env = recorder_env({**_ros_env(), **fastdds_profile_env({})})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("fastdds_recorder.xml")
    out = tmp_path / "udp"
    rec = Recorder(out, ["/t/udp"], "-p", "types:=[geometry_msgs/msg/Vector3Stamped]", env=env)
    try:
        rec.wait_ready()
        node, pubs = _publishers(ros, {"/t/udp": Vector3Stamped}, depth=500)
        for i in range(300):
            m = Vector3Stamped()
            m.vector.x = float(i)
            pubs["/t/udp"].publish(m)
        _all_acked(pubs)
        assert _shm_ports(os.getpid()) > 0        # this LOCALHOST process uses shared memory: the check sees it
        assert _shm_ports(rec.proc.pid) == 0
        addrs = _udp_addresses(rec.proc.pid)
        assert addrs == {"127.0.0.1"}, addrs
        _stop_once_acked(rec, node, pubs, signal.SIGINT)
    finally:
        rec.kill()
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 300


def test_recorder_env_only_for_localhost_runs_with_the_packaged_profile():
    """The recorder's profile replaces only the packaged loop profile under LOCALHOST discovery: a user's own
    profile, or another discovery range (a launch across hosts), is left as it is."""
    from vtolft_ros.orchestrate import fastdds_profile_env, recorder_env
    ours = fastdds_profile_env({})
    base = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "9"}
    for env in ({**base, **ours}, base):
        got = recorder_env(env)
        assert got["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT" and got["ROS_DOMAIN_ID"] == "9"
        assert Path(got["FASTRTPS_DEFAULT_PROFILES_FILE"]).name == "fastdds_recorder.xml"
        assert Path(got["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()
    for env in ({**base, "FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
                {**base, "FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
                {**ours, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, {**ours}):
        assert recorder_env(env) == env


def test_bad_parameters_exit_with_a_message(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "vtolft_ros.bag.recorder", "--ros-args", "-p", "topics:=[/foo/bar]",
                           "-p", f"output:={tmp_path / 'b'}"], cwd=REPO, env=_ros_env(), capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 2
    assert "no type known for topic '/foo/bar'" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "vtolft_ros.bag.recorder"], cwd=REPO, env=_ros_env(),
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "parameter 'output' is required" in proc.stderr
