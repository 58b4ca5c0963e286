# SPDX-License-Identifier: Apache-2.0
"""Foxglove: the live view of `vtolft run --foxglove` (WebSocket protocol) and Foxglove's own reader
stack on a `vtolft sim` bag and a `vtolft run` bag (../shared/foxglove-check: @mcap/core,
@foxglove/rosmsg, @foxglove/rosmsg2-serialization, as the Foxglove app uses them).

Without ../shared/foxglove-check or node/npm the reader checks skip (they fail in CI, CI=true).
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CHECK = REPO.parent / "shared" / "foxglove-check"
pytestmark = pytest.mark.slow


def _need(what: str):
    if os.environ.get("CI") == "true":
        pytest.fail(what)
    pytest.skip(what)


@pytest.fixture(scope="session")
def foxglove_reader(tmp_path_factory):
    """read.js with its npm packages installed in a temporary copy (once per test session)."""
    if not (CHECK / "read.js").is_file():
        _need(f"{CHECK} is missing (the Foxglove reader check lives beside the clone)")
    if not (shutil.which("node") and shutil.which("npm")):
        _need("node and npm are needed for the Foxglove reader check")
    d = tmp_path_factory.mktemp("fc") / "fc"
    shutil.copytree(CHECK, d)
    for p in [d, *d.rglob("*")]:
        p.chmod(p.stat().st_mode | 0o200)
    r = subprocess.run(["npm", "install", "--no-audit", "--no-fund", "-q"], cwd=d, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return d / "read.js"


def read_with_foxglove(reader: Path, mcap: Path) -> dict:
    r = subprocess.run(["node", str(reader), str(mcap)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads(r.stdout)


def _messages_per_topic(report: dict) -> dict:
    for key in ("messagesPerTopic", "messages_per_topic", "topics"):
        if key in report:
            return report[key]
    raise AssertionError(f"unexpected read.js report: {report}")


def test_sim_bag_reads_with_foxglove(foxglove_reader, tmp_path):
    bag = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-m", "vtolft_ros.cli", "sim", "case2", "--duration", "3", "--out", str(bag)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    report = read_with_foxglove(foxglove_reader, next(bag.glob("*.mcap")))
    assert not report.get("errors"), report
    per_topic = _messages_per_topic(report)
    assert per_topic["/vtol/odometry"] > 0 and per_topic["/vtol/fault_active"] >= 1, report


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _subscribe_odometry(port: int, n: int = 20, timeout: float = 60.0):
    """Connect as Foxglove does, subscribe to /vtol/odometry, return the advertised channel and n payloads."""
    import websockets
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                  max_size=None) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        channel, payloads = None, []
        end = time.monotonic() + timeout
        while time.monotonic() < end and len(payloads) < n:
            frame = await asyncio.wait_for(ws.recv(), timeout=end - time.monotonic())
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise" and channel is None:
                    for ch in msg["channels"]:
                        if ch["topic"] == "/vtol/odometry":
                            channel = ch
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": [{"id": 7, "channelId": ch["id"]}]}))
            elif frame[0] == 0x01:       # message data: opcode, subscription id, log time, payload
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                assert sub_id == 7
                payloads.append((log_time, bytes(frame[13:])))
        return channel, payloads


def test_live_view_serves_odometry_and_the_run_bag_reads_with_foxglove(foxglove_reader, tmp_path):
    from vtolft_ros.wire import parse_odometry
    from vtolft_ros.bag.msgdefs import message_definition
    port = _free_port()
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "vtolft_ros.cli", "run", "hover", "--mode", "realtime",
                             "--duration", "300", "--out", str(out), "--no-report", "--no-progress",
                             "--foxglove", str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        log = out / "logs" / "plant_simulator.log"
        end = time.monotonic() + 90
        while time.monotonic() < end and proc.poll() is None and not (
                log.is_file() and "starting" in log.read_text(errors="replace")):
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()[0]
        channel, payloads = asyncio.run(_subscribe_odometry(port))
    finally:
        proc.send_signal(signal.SIGINT)
        text = proc.communicate(timeout=60)[0]
    assert channel is not None, "no /vtol/odometry channel advertised"
    assert channel["encoding"] == "cdr" and channel["schemaName"] == "nav_msgs/msg/Odometry"
    assert channel["schemaEncoding"] == "ros2msg" and channel["schema"] == message_definition("nav_msgs/msg/Odometry")
    assert len(payloads) >= 20
    stamps = []
    for log_time, data in payloads:
        t_ns, (p, q, _v, _w) = parse_odometry(data)     # the bag's raw CDR, decoded as the bag is
        assert abs(sum(c * c for c in q) - 1.0) < 1e-6 and all(abs(c) < 100 for c in p)
        stamps.append(t_ns)
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    assert proc.returncode == 130, text
    report = read_with_foxglove(foxglove_reader, next((out / "bag").glob("*.mcap")))
    assert not report.get("errors"), report
    assert _messages_per_topic(report)["/vtol/odometry"] > 0


def test_layout_is_installed_and_names_only_real_topics_and_fields():
    """share/vtolft_ros/foxglove/vtolft.json: every message path is a contract topic (or the output of
    one of the layout's own user scripts) and its first field exists in the topic's message type."""
    import re

    from ament_index_python.packages import get_package_share_directory

    from vtolft_ros.bag.msgdefs import message_definition
    from vtolft_ros.topics import ALL_TOPICS, resolve
    installed = Path(get_package_share_directory("vtolft_ros")) / "foxglove" / "vtolft.json"
    assert installed.read_bytes() == (REPO / "foxglove" / "vtolft.json").read_bytes(), "rerun setup_venv.sh"
    layout = json.loads(installed.read_text())
    types = {resolve(t): t.type for t in ALL_TOPICS}
    scripts = {re.search(r'export const output = "([^"]+)"', n["sourceCode"]).group(1): n
               for n in layout["userNodes"].values()}
    for n in layout["userNodes"].values():
        for topic in json.loads(re.search(r"export const inputs = (\[[^\]]*\])", n["sourceCode"]).group(1)):
            assert topic in types, topic
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in layout["configById"].values() if "topicPath" in c]
    topics3d = [t for c in layout["configById"].values() for t in c.get("topics", {})]
    assert "/vtol/odometry" in topics3d and "/studio_script/reference_pose" in topics3d
    seen = set()
    for path in paths + topics3d:
        topic, _, rest = path.partition(".")
        seen.add(topic)
        if topic in scripts:
            continue
        assert topic in types, f"{path}: not a topic of vtolft_ros.topics"
        if rest:
            field = re.match(r"[a-z_]+", rest).group(0)
            assert re.search(rf"^\S+(\[\])? {field}$", message_definition(types[topic]), re.M), path
    # what the issue asks the layout to show
    for topic in ("/vtol/rotor_thrust_cmd", "/vtol/rotor_thrust", "/vtol/position_controller/estimate",
                  "/vtol/disturbance/force", "/vtol/attitude_controller/estimate", "/vtol/disturbance/torque",
                  "/vtol/fault_active", "/vtol/wind_active", "/studio_script/tracking_error", "/studio_script/f_max"):
        assert topic in seen, topic
