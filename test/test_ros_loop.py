# SPDX-License-Identifier: Apache-2.0
"""The ROS 2 closed loop on real processes and real DDS: lockstep agreement, bag, parameters, failures."""

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vtolft_ros.analysis.rundata import load_run
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.core.simulation import simulate

PY = sys.executable
pytestmark = pytest.mark.slow


def vtolft(*args, timeout=300, **kw):
    return subprocess.run([PY, "-m", "vtolft_ros.cli", *args], capture_output=True, text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def case3_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "case3"
    r = vtolft("run", "case3-ex1", "--mode", "lockstep", "--out", str(out), "--json", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def case3_sim():
    sc = load_scenario("case3-ex1")
    return sc, simulate(sc)


def test_lockstep_run_tracks_and_equals_in_process_metrics(case3_run, case3_sim):
    out, summary = case3_run
    _sc, res = case3_sim
    ref = res.summary()
    assert summary["crashed"] is False and summary["end_reason"] == "completed"
    assert summary["rmse_m"] < 0.5 and summary["max_error_m"] < 1.0
    for key in ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s"):
        assert summary[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-7), key
    assert summary["bag"] == str(out / "bag")
    assert (out / "bag" / "metadata.yaml").is_file()
    # lockstep composes the three loop nodes in one process by default (test_lockstep_composed: the same bag
    # as one process per node), and the run writes its report from the bag
    assert summary["composed"] is True and (out / "logs" / "loop.log").is_file()
    assert not (out / "logs" / "plant_simulator.log").exists()
    assert Path(summary["report"]).is_file() and (out / "report" / "error.png").is_file()


def test_lockstep_positions_agree_with_in_process_within_1e6(case3_run, case3_sim):
    out, _ = case3_run
    _sc, res = case3_sim
    rd = load_run(out / "bag")
    assert len(rd.pos["t"]) == len(res.pos["t"]) == 4800
    assert np.abs(rd.pos["t"] - res.pos["t"]).max() < 1e-8
    assert np.abs(rd.pos["p"] - res.pos["p"]).max() < 1e-6
    assert len(rd.att["t"]) == len(res.att["t"]) == 8000
    assert np.abs(rd.att["q"] - res.att["q"]).max() < 1e-6
    # the faults the plant applied are the scenario's Table 5 schedule
    assert [round(t, 6) for t, _ in rd.faults] == [0.0, 10.0, 20.0]
    assert rd.faults[-1][1] == pytest.approx((0.35, 0.0, 0.0, 0.0))


def test_lockstep_fault_estimate_equals_in_process_and_is_scored(case3_run, case3_sim):
    """The fault_estimator node publishes the in-process loop's estimate and events exactly (it
    joined no barrier and changed nothing above: the positions agree within 1e-6)."""
    out, _ = case3_run
    sc, res = case3_sim
    rd = load_run(out / "bag")
    assert len(rd.diag["t"]) == 40 * 50                       # diagnosis.publish_rate_hz = 50 Hz
    every = int(round(sc.params.attitude.rate_hz / sc.params.diagnosis.publish_rate_hz))
    assert np.abs(rd.diag["v"] - res.att["fault_est"][::every]).max() < 1e-9
    assert [(e[0], e[1]) for e in rd.diag_events] == [(e[0], e[1]) for e in res.diagnosis_events]
    assert np.abs(np.array([e[2:] for e in rd.diag_events]) - np.array([e[2:] for e in res.diagnosis_events])).max() \
        < 1e-9
    rep = json.loads((out / "report" / "analysis.json").read_text())["diagnosis"]
    assert rep["all_detected"] and rep["isolated"] and rep["false_alarms_before_first_fault"] == 0
    assert [o["rotor"] for o in rep["onsets"]] == [3, 4, 1]


def test_recorder_lost_nothing(case3_run):
    out, _ = case3_run
    import yaml
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    # 40 s: position ticks 120 Hz, attitude ticks 200 Hz, odometry on their union (280 Hz)
    assert counts["/vtol/odometry"] == 11200
    for topic in ("/vtol/reference", "/vtol/attitude_setpoint", "/vtol/thrust_setpoint",
                  "/vtol/position_controller/estimate", "/vtol/wind_active"):
        assert counts[topic] == 4800, topic
    for topic in ("/vtol/rotor_thrust_cmd", "/vtol/rotor_thrust", "/vtol/attitude_controller/estimate",
                  "/vtol/disturbance/force", "/vtol/disturbance/torque"):
        assert counts[topic] == 8000, topic
    assert counts["/vtol/fault_active"] == 3
    assert counts["/vtol/fault"] == 3 and counts["/vtol/wind"] == 1
    assert counts["/vtol/fault_estimate"] == 2000


def test_clock_at_40_hz_and_log_times_follow_the_stamps(case3_run):
    """lockstep /clock runs at clock_rate (40 Hz) plus the barriers and the end; the recorder logs a
    stamped message at its stamp when that is within 10 s of its clock (never before its stamp)."""
    out, _ = case3_run
    from mcap.reader import make_reader
    from vtolft_ros.wire import header
    clock, ahead, exact, total = [], 0, 0, 0
    with open(next((out / "bag").glob("*.mcap")), "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            if ch.topic == "/clock":
                sec, nsec = struct.unpack_from("<iI", m.data, 4)
                clock.append(sec * 1_000_000_000 + nsec)
            elif ch.topic == "/vtol/rotor_thrust_cmd":
                stamp, _ = header(m.data)
                total += 1
                ahead += m.log_time < stamp
                exact += m.log_time == stamp
    grid = {int(round(k * 1e9 / 40)) for k in range(40 * 40 + 1)}
    assert set(clock) == grid                       # every 25 ms from 0 to 40 s, and nothing else
    assert len(clock) <= len(grid) + 3              # + the two scheduled-input barriers and the end
    assert total == 8000 and ahead == 0
    assert exact > 0.5 * total      # quantised to the 40 Hz /clock only 1 in 5 (those on its grid) would be


def test_bag_decodes_with_rosbags_and_mcap_ros2(case3_run):
    out, _ = case3_run
    bag = out / "bag"
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    n_rosbags = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n_rosbags[conn.topic] = n_rosbags.get(conn.topic, 0) + 1
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    n_mcap = {}
    mcap_file = next(bag.glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        for _s, ch, _m, _d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            n_mcap[ch.topic] = n_mcap.get(ch.topic, 0) + 1
    assert n_rosbags == n_mcap
    assert n_rosbags["/vtol/odometry"] == 11200
    assert len(n_rosbags) >= 15


def _by_stamp(bag):
    """topic -> {header stamp ns: first message bytes with that stamp} (/clock: its time)."""
    from vtolft_ros.bag.reader import open_bag
    out = {}
    for topic, _t, raw in open_bag(bag).messages(raw=True):
        raw = bytes(raw)
        sec, nsec = struct.unpack_from("<iI", raw, 4)
        out.setdefault(topic, {}).setdefault(sec * 1_000_000_000 + nsec, raw)
    return out


def _value_words(msgs):
    """Offsets of the 8-byte aligned words (after the 4-byte encapsulation) that vary between ``msgs``
    of one topic: its float64 values; everything else (frames, names, lengths, padding) is layout."""
    first = msgs[0]
    return sorted({i for m in msgs[1:] if len(m) == len(first)
                   for i in range(4, len(first), 8) if m[i:i + 8] != first[i:i + 8]})


def _differs_beyond_float_noise(a: bytes, b: bytes, value_words, tol: float = 1e-6):
    """None if ``a`` and ``b`` have the same length, identical layout bytes, and float64 values (the words
    at ``value_words``) within ``tol`` (relative, absolute below 1); else what differs."""
    if len(a) != len(b):
        return f"length {len(a)} != {len(b)}"
    words = set(value_words)
    for i in range(4, len(a), 8):
        wa, wb = a[i:i + 8], b[i:i + 8]
        if wa == wb:
            continue
        if i not in words or len(wa) < 8:
            return f"layout bytes at offset {i}: {wa.hex()} vs {wb.hex()}"
        x, y = struct.unpack("<d", wa)[0], struct.unpack("<d", wb)[0]
        if not (np.isfinite(x) and np.isfinite(y) and abs(x - y) <= tol * max(1.0, abs(x))):
            return f"value at offset {i}: {x!r} vs {y!r}"
    return None


def test_sim_bag_holds_the_bytes_the_ros_loop_publishes(case3_run, case3_sim, tmp_path):
    """`vtolft sim --out` (the wire codecs) writes what the ROS loop's bag holds: for every topic and stamp
    both have, the same length and the same bytes (frames, joint names, sequence lengths, zero padding),
    except float64 values within 1e-6 (the two runs agree to 1e-6, not bit for bit). Diagnostics differ
    by design (compute times, counters)."""
    from vtolft_ros.bag.sim_bag import write_sim_bag
    out, _ = case3_run
    sc, res = case3_sim
    ros = _by_stamp(out / "bag")
    sim = _by_stamp(write_sim_bag(res, sc, tmp_path / "sim"))
    assert set(sim) <= set(ros), set(sim) - set(ros)
    compared = 0
    for topic in sorted(set(sim) - {"/diagnostics"}):
        common = sorted(set(sim[topic]) & set(ros[topic]))[:400]
        assert common, topic
        values = _value_words([sim[topic][ns] for ns in common])
        for ns in common:
            why = _differs_beyond_float_noise(ros[topic][ns], sim[topic][ns], values)
            assert why is None, f"{topic} at {ns} ns: {why}"
        compared += len(common)
    assert compared > 4000


def _node(name, *ros_args, timeout=30):
    return subprocess.run([PY, "-m", f"vtolft_ros.nodes.{name}", "--ros-args", *ros_args],
                          capture_output=True, text=True, timeout=timeout)


def test_node_with_parameters_violating_proposition_1_exits_with_reason():
    r = _node("position_controller", "-p", "scenario:=case2", "-p", "position.k2:=[0.1, 0.1, 3.0]")
    assert r.returncode == 2
    assert "Proposition 1" in r.stderr and "position.k2[2]" in r.stderr


def test_node_with_unknown_scenario_or_bad_type_exits_with_reason():
    r = _node("attitude_controller", "-p", "scenario:=no-such-scenario")
    assert r.returncode == 2 and "no-such-scenario" in r.stderr
    r = _node("attitude_controller", "-p", "attitude.k4:=fast")
    assert r.returncode == 2 and "attitude.k4" in r.stderr


def test_set_parameters_refused_with_reason_and_old_value_kept():
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    proc = subprocess.Popen([PY, "-m", "vtolft_ros.nodes.position_controller", "--ros-args", "-p", "scenario:=case2",
                             "-r", "__ns:=/paramtest"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    node = rclpy.create_node("param_tester")
    try:
        setc = node.create_client(SetParameters, "/paramtest/position_controller/set_parameters")
        getc = node.create_client(GetParameters, "/paramtest/position_controller/get_parameters")
        assert setc.wait_for_service(timeout_sec=20.0) and getc.wait_for_service(timeout_sec=20.0)

        def call(cli, req):
            # the calls are idempotent; a second try covers a response the server sent before its match with
            # this client's new response reader (wait_for_service sees only the request side; seen once in a
            # full suite: no response in 10 s)
            for _ in range(3):
                fut = cli.call_async(req)
                rclpy.spin_until_future_complete(node, fut, timeout_sec=5.0)
                if fut.done():
                    return fut.result()
                cli.remove_pending_request(fut)
            pytest.fail(f"no response from {cli.service_name} in 3 tries of 5 s")

        def set_k2(vals):
            req = SetParameters.Request()
            req.parameters = [Parameter(name="position.k2", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=vals))]
            return call(setc, req).results[0]

        bad = set_k2([0.1, 0.1, 3.0])
        assert not bad.successful and "Proposition 1" in bad.reason
        got = call(getc, GetParameters.Request(names=["position.k2"])).values[0].double_array_value
        assert list(got) == [0.1, 0.1, 0.15]
        good = set_k2([0.2, 0.2, 0.2])
        assert good.successful, good.reason
        got = call(getc, GetParameters.Request(names=["position.k2"])).values[0].double_array_value
        assert list(got) == [0.2, 0.2, 0.2]
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
    assert proc.returncode == 0


def test_a_killed_node_ends_the_run_naming_it_with_a_finalised_bag(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([PY, "-m", "vtolft_ros.cli", "run", "case1", "--out", str(out), "--json", "--no-progress",
                             "--no-report", "--no-composed"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        pid = None
        while time.monotonic() < deadline and pid is None:
            time.sleep(0.5)
            log = out / "logs" / "plant_simulator.log"
            if log.is_file() and "starting" in log.read_text():
                r = subprocess.run(["pgrep", "-f", f"{out}/params/attitude_controller.yaml"], capture_output=True,
                                   text=True)
                pids = [int(p) for p in r.stdout.split()]
                pid = pids[0] if pids else None
        assert pid, "attitude_controller did not start"
        time.sleep(1.0)
        os.kill(pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert "attitude_controller" in stderr
    assert (out / "bag" / "metadata.yaml").is_file()
    rd = load_run(out / "bag")
    assert len(rd.pos["t"]) > 10


def test_realtime_mode_runs_on_timers_and_reports_periods(tmp_path):
    out = tmp_path / "rt"
    r = vtolft("run", "hover", "--mode", "realtime", "--duration", "3", "--out", str(out), "--json", "--no-progress",
               "--no-report")
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["mode"] == "realtime" and not s["crashed"]
    rd = load_run(out / "bag")
    # paced to the wall clock: about 1x
    assert 0.5 < s["real_time_factor"] < 1.5
    att = rd.diagnostics["vtolft/attitude_controller"]
    assert int(att["periods"]) > 100 and float(att["period_p50_ms"]) == pytest.approx(5.0, abs=1.0)


def test_plant_refuses_a_clock_rate_off_the_position_ticks():
    r = _node("plant_simulator", "-p", "scenario:=case2", "-p", "clock_rate:=50.0")
    assert r.returncode == 2
    assert "clock_rate = 50.0 Hz" in r.stderr and "40" in r.stderr
