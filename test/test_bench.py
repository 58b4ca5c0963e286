# SPDX-License-Identifier: Apache-2.0
"""``vtolft bench``: smoke tests only. Timings depend on the machine: nothing here asserts a speed."""

import json
import subprocess
import sys

import pytest

from vtolft_ros.bench import PARTS, TARGETS
from vtolft_ros.bench.cli import parse_parts
from vtolft_ros.bench.runner import render, rows
from vtolft_ros.errors import ConfigError

PY = sys.executable


def vtolft(*args, timeout=120):
    return subprocess.run([PY, "-m", "vtolft_ros.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_quick_json_controller_and_inprocess_yield_their_keys(tmp_path):
    out = tmp_path / "bench.json"
    r = vtolft("bench", "--quick", "--json", "--only", "controller,inprocess", "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    assert json.loads(out.read_text()) == doc
    meta = doc["meta"]
    for key in ("cpu_count", "python", "rclpy", "timestamp", "command"):
        assert meta[key], key
    assert meta["command"] == f"vtolft bench --quick --json --only controller,inprocess --out {out}"
    assert set(doc["results"]) == {"controller", "inprocess"}
    ctl = doc["results"]["controller"]
    assert ctl["paper_mt_us"] == 216.0
    for name in ("proposed", "nonsingular", "observer"):
        for loop in ("position", "attitude"):
            s = ctl["controllers"][name][loop]
            assert s["n"] > 1000 and 0 < s["median_us"] <= s["p99_us"], (name, loop)
    d = ctl["diagnosis"]                   # the fault estimator per attitude tick (issue 17)
    assert d["n"] > 1000 and 0 < d["median_us"] <= d["p99_us"]
    assert any(row["figure"] == "fault estimator med/p99 us" for row in doc["table"])
    pid = ctl["controllers"]["pid"]
    assert pid["position"]["median_us"] > 0 and pid["attitude"]["median_us"] > 0
    inp = doc["results"]["inprocess"]["scenarios"]
    for name in ("paper-sim", "case2"):
        s = inp[name]
        assert s["real_time_factor"] > 0 and s["bare_loop_real_time_factor"] > 0 and s["ratio_to_bare"] > 0
    assert any(row["part"] == "controller" and row["target"] for row in doc["table"])
    # the table went to stderr beside the JSON on stdout
    assert "paper-sim RTF" in r.stderr and "ratio = value / baseline" in r.stderr


def test_unknown_part_is_a_one_line_error():
    r = vtolft("bench", "--only", "controller,warp")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("vtolft: error: --only: unknown part(s) warp")


def test_parse_parts_keeps_run_order_and_profile_only_on_request():
    assert parse_parts(None) == list(PARTS) and "profile" not in PARTS
    assert parse_parts("sweep,controller") == ["controller", "sweep"]
    assert parse_parts("profile") == ["profile"]
    with pytest.raises(ConfigError):
        parse_parts(",")


def _fake_results():
    """A results document of every part with made-up figures (the renderer must not need real runs)."""
    cpu = {"available": True, "wall_s": 1.0, "cpu_s": {"plant_simulator": 0.3}, "ours_cpu_s": 0.3, "ours_cores": 0.3,
           "machine_busy_cores": 1.0, "others_cores": 0.7, "cpu_count": 2, "ours_cpu_ms_per_sim_s": 100.0,
           "cpu_ms_per_sim_s": {"plant_simulator": 100.0}}
    loop = {"nominal_ms": 5.0, "controller_diagnostics": {"error_p50_ms": 0.01, "error_p99_ms": 0.4,
                                                           "error_max_ms": 1.0, "missed_at_least": 0},
            "subscriber_arrivals": {"periods": 10, "error_p50_ms": 0.1, "error_p99_ms": 0.5, "error_max_ms": 1.0,
                                    "missed": 0},
            "bare_timer": {"error_p50_ms": 0.01, "error_p99_ms": 0.2, "error_max_ms": 0.5, "missed": 0},
            "bare_timer_beside": {"error_p50_ms": 0.02, "error_p99_ms": 0.35, "error_max_ms": 0.9, "missed": 0}}
    return {
        "controller": {"paper_mt_us": 216.0, "controllers": {
            "proposed": {"position": {"median_us": 2.0, "p99_us": 3.0}, "attitude": {"median_us": 4.0, "p99_us": 9.0},
                         "sum_median_us": 6.0},
            "pid": {"position": {"median_us": 3.0, "p99_us": 5.0}, "attitude": {"median_us": 5.0, "p99_us": 8.0},
                    "sum_median_us": 8.0}}},
        "inprocess": {"scenarios": {"case2": {"real_time_factor": 100.0, "bare_loop_real_time_factor": 1e4,
                                              "ratio_to_bare": 0.01}},
                      "breakdown_case2": {"wall_ms_per_sim_s": 10.0, "plant_step_ms_per_sim_s": 5.0,
                                          "controllers_ms_per_sim_s": 2.0, "wind_ms_per_sim_s": 1.0,
                                          "other_ms_per_sim_s": 2.0}},
        "messages": {"per_message_us": {"odometry": {"build_us": 1.0, "read_us": 3.0, "rclpy_build_serialize_us": 30.0,
                                                     "rclpy_deserialize_us": 30.0, "bytes": 724}},
                     "loop_ms_per_sim_s": 5.0, "rclpy_loop_ms_per_sim_s": 50.0, "messages_per_sim_s": 2120,
                     "critical_path_messages_per_sim_s": 720},
        "lockstep": {"bare": {"real_time_factor": 7.0, "cpu": cpu}, "bare_after": {"real_time_factor": 6.0},
                     "bare_mean_real_time_factor": 6.5, "bare_spread": 0.15,
                     "bare_full": {"real_time_factor": 5.0, "ratio_to_bare": 0.77},
                     "ros": {"real_time_factor": 3.0, "ratio_to_bare": 0.46, "cpu": cpu},
                     "ros_no_recorder": {"error": "RunError: nodes did not connect"},
                     "composed": {"real_time_factor": 9.0, "ratio_to_bare": 1.4}},
        "realtime": {"loops": {"position_120hz": loop, "attitude_200hz": loop}},
        "recorder": {"highest_lossless_rate": 4000, "steps": [
            {"rate_target": 4000, "rate_achieved": 3990.0, "lossless": True, "publisher_sustained": True},
            {"rate_target": 8000, "rate_achieved": 6000.0, "lossless": False, "publisher_sustained": False}]},
        "sweep": {"single_run": {"vehicle_s_per_s": 100.0},
                  "parallel": {"2": {"vehicle_s_per_s": 190.0, "speedup_vs_single": 1.9}},
                  "studies_sweep": {"status": "not built yet (vtolft_ros.studies.sweep does not exist)"}},
        "profile": {"processes": {"plant_simulator": {"total_s": 2.0, "top_tottime": [
            {"function": "~:0(publish)", "share": 0.2}]}, "recorder": {"error": "no profile written"}}},
    }


def test_table_renders_every_part_from_a_results_document():
    res = _fake_results()
    table = rows(res)
    assert {r["part"] for r in table} == set(res)
    ros = next(r for r in table if r["figure"].startswith("ROS lockstep RTF (recorder)"))
    assert ros["met"] == "NO" and str(TARGETS["lockstep_rtf"]).rstrip("0").rstrip(".") in ros["target"]
    assert any("error: RunError" in r["value"] for r in table)
    doc = {"meta": {"quick": True, "timestamp": "t", "cpu_count": 2, "cpu_model": "x", "load_average_at_start": None,
                    "python": "3", "rclpy": "7"}, "table": table, "wall_s": {"total": 1.0}}
    text = render(doc)
    assert "loop executable RTF" in text and "bare ping 6.50x" in text
    rt = next(r for r in table if r["part"] == "realtime" and "period err" in r["figure"])
    assert "bare timer 0.010 / 0.200" in rt["baseline"] and "beside the run 0.020 / 0.350 / 0.90" in rt["baseline"]


@pytest.mark.slow
def test_bare_ping_loop_runs(tmp_path):
    from vtolft_ros.bench.rosloop import ping_loop
    r = ping_loop(tmp_path, 1.0, "full")
    assert r["ticks"] == 600 and r["t"] == pytest.approx(1.0) and r["real_time_factor"] > 0


@pytest.mark.slow
def test_lockstep_without_the_recorder_runs_the_loop_executable_through_the_run_orchestrator(tmp_path):
    """The bench's no-recorder lockstep figure comes from orchestrate.Run and the `loop` executable users
    run (no second orchestrator): the run completes from the plant's status report, and writes no bag."""
    from vtolft_ros.bench.rosloop import lockstep_run
    r = lockstep_run(tmp_path, 1.0, record=False)
    assert r["end_reason"] == "completed" and r["duration_s"] == pytest.approx(1.0), r
    assert r["composed"] is True and r["recorder"] is False and r["real_time_factor"] > 0
    assert not (tmp_path / "run" / "bag").exists()
    assert (tmp_path / "run" / "logs" / "loop.log").is_file() and not (tmp_path / "run" / "logs" / "recorder.log").exists()


def test_rss_parts_are_the_kernels_split_of_the_resident_set():
    """bench.rss reads /proc/PID/status: VmRSS = RssAnon + RssFile + RssShmem (kB), and a gone process is None."""
    import os

    from vtolft_ros.bench.rss import rss_parts
    rss, anon, file_, shmem = rss_parts(os.getpid())
    assert rss == anon + file_ + shmem and anon > 0 and file_ > 0
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    assert rss_parts(p.pid) is None


def test_cpu_labels_name_the_program_not_words_in_its_arguments(monkeypatch):
    """bench.cpu.label names a process by its executable or -m module: a node's ``-p recorder_pid:=N`` or a ping
    role's ``--recorder`` does not make it "recorder" (the fault_estimator's and the ping roles' CPU once counted
    as the recorder's in the lockstep rows)."""
    import sys
    from vtolft_ros.bench import cpu
    cmds = {101: [sys.executable, "-m", "vtolft_ros.bench.pingloop", "pos", "--recorder"],
            102: [sys.executable, "-m", "vtolft_ros.nodes.fault_estimator", "--ros-args", "-p", "recorder_pid:=7"],
            103: [sys.executable, "/v/lib/vtolft_ros/recorder", "--ros-args", "--params-file", "/r/recorder.yaml"],
            104: [sys.executable, "/v/lib/vtolft_ros/plant_simulator", "--ros-args", "-p", "recorder_pid:=7"],
            105: ["/v/lib/vtolft_ros/loop", "--ros-args", "-p", "recorder_pid:=7"],
            106: [sys.executable, "-m", "vtolft_ros.bag.recorder", "--ros-args"]}

    class FakePath:
        def __init__(self, path):
            self.pid = int(str(path).split("/")[2])

        def read_bytes(self):
            return b"\0".join(a.encode() for a in cmds[self.pid]) + b"\0"

    monkeypatch.setattr(cpu, "Path", FakePath)
    assert [cpu.label(p) for p in cmds] == ["ping_pos", "fault_estimator", "recorder", "plant_simulator", "loop",
                                           "recorder"]
