# SPDX-License-Identifier: Apache-2.0
"""What the README promises a ROS user, checked with the real ros2 command line.

The ros2 CLI (ros2cli, launch) is not on a registry here: ``../shared/ros2-tools/install.sh .venv
--launch`` installs it (scripts/setup_venv.sh does when ../shared/ros2-tools exists). Without it
these tests skip with the reason, except in CI (CI=true), where they fail.

One realtime `vtolft run hover` serves every CLI check against a live loop (node list, param
get/set/dump, topic pub on fault and wind, a late topic echo of the latched fault_active, a late
second recorder); `ros2 launch vtolft_ros sim.launch.py` runs on its own, realtime under SIGINT and
lockstep to its end (equal to `vtolft sim`).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from vtolft_ros.core import params as P
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.orchestrate import DomainLease

pytestmark = pytest.mark.slow

ROS2 = Path(sys.prefix) / "bin" / "ros2"
NS = "/vtol"
BAD = re.compile(r"Traceback|InvalidHandle|Exception in thread|RCLError|process has died|Segmentation")
TOOLS_HINT = ("the real ros2 CLI is not installed in this venv: run ../shared/ros2-tools/install.sh .venv --launch "
              "(scripts/setup_venv.sh does it when ../shared/ros2-tools exists)")


def require_ros2(launch: bool = False):
    missing = not (ROS2.is_file() and importlib.util.find_spec("ros2param") is not None)
    if launch:
        missing = missing or importlib.util.find_spec("ros2launch") is None
    if missing:
        if os.environ.get("CI") == "true":
            pytest.fail(TOOLS_HINT)
        pytest.skip(TOOLS_HINT)


def ros2(*args, timeout=60, check=True, env=None):
    retries = 3 if args[:2] == ("topic", "echo") else 1
    if "--no-daemon" in args and args[0] == "param":
        args = (*args, "--spin-time", "2")      # discovery without the daemon takes a moment
        retries = 3                             # and on a loaded machine sometimes more than one spin
    for _ in range(retries):
        proc = subprocess.run([str(ROS2), *args], capture_output=True, text=True, timeout=timeout,
                              env=env or os.environ.copy(), stdin=subprocess.DEVNULL)
        if "Node not found" not in proc.stderr and "does not appear to be published yet" not in proc.stdout:
            break
        time.sleep(1.0)
    if check:
        assert proc.returncode == 0, f"ros2 {' '.join(args)} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


def stop_daemon(env=None):
    subprocess.run([str(ROS2), "daemon", "stop"], capture_output=True, timeout=30, env=env or os.environ.copy())


def _wait_text(path: Path, needle: str, timeout: float, proc=None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.is_file() and needle in path.read_text(errors="replace"):
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


# ------------------------------------------------------------------------------------------------
# one realtime run for the CLI checks

@pytest.fixture(scope="module")
def launch_realtime(tmp_path_factory):
    """`timeout -s INT 20 ros2 launch vtolft_ros sim.launch.py scenario:=hover mode:=realtime` in a domain
    of its own (started in the background when first requested)."""
    require_ros2(launch=True)
    out = tmp_path_factory.mktemp("launch") / "launch-rt"
    lease = DomainLease()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.id))
    cmd = ["timeout", "--foreground", "--preserve-status", "-s", "INT", "20", str(ROS2), "launch", "vtolft_ros",
           "sim.launch.py", "scenario:=hover", "mode:=realtime", f"out:={out}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            stdin=subprocess.DEVNULL)
    state = {"out": out, "proc": proc, "text": None}
    try:
        yield state
    finally:
        if proc.poll() is None:
            try:
                state["text"] = proc.communicate(timeout=90)[0]
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        lease.release()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, ros_domain_id):
    require_ros2()
    out = tmp_path_factory.mktemp("cli") / "run"
    cmd = [sys.executable, "-m", "vtolft_ros.cli", "run", "hover", "--mode", "realtime", "--duration", "3600",
           # a quarter of real time: a quarter of the CPU, and a controller starved for up to 2 s wall
           # (0.5 s sim, cmd_timeout) on a loaded machine does not make the plant cut thrust and crash
           "--time-scale", "0.25",
           "--domain-id", str(ros_domain_id), "--out", str(out), "--no-report", "--no-progress",
           "-p", "position.alpha_p=0.3"]      # a value that is not the scenario's, for the dump check
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    state = {"proc": proc, "out": out, "stopped": None}
    try:
        if not _wait_text(out / "logs" / "plant_simulator.log", "starting", 90, proc):
            pytest.fail("the realtime run did not start:\n" + (proc.communicate(timeout=30)[0] or ""))
        # the daemon (for the verbs a user types without --no-daemon) discovers the graph meanwhile
        subprocess.run([str(ROS2), "daemon", "start"], capture_output=True, timeout=60)
        yield state
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        stop_daemon()


@pytest.fixture(scope="module")
def stopped_run(live_run):
    """The live run after the CLI checks: stopped with SIGINT, its bag finalised."""
    proc = live_run["proc"]
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        live_run["stopped"] = proc.communicate(timeout=60)[0]
    return live_run


def require_alive(live_run):
    proc = live_run["proc"]
    if proc.poll() is not None:
        pytest.fail("the live vtolft run ended early: " + _tail(live_run["out"] / "logs" / "plant_simulator.log"))


def _tail(path: Path, n: int = 8) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-n:]) if path.is_file() else "(no log)"


def test_pkg_executables_lists_every_node():
    require_ros2()
    out = ros2("pkg", "executables", "vtolft_ros").stdout
    names = {ln.split()[1] for ln in out.splitlines() if ln.startswith("vtolft_ros ")}
    assert {"position_controller", "attitude_controller", "plant_simulator", "recorder", "loop",
            "scenario_player"} <= names, out


def test_node_list_shows_the_loop(live_run):
    """`ros2 node list` as a user types it (through the daemon, which has watched the graph since the run
    started) and without the daemon (a fresh participant each time). On a loaded machine a fresh
    participant's 2 s spin has missed a node (CI, 2026-12-15): both ways are polled up to 60 s, and the
    check is that every loop node appears, in the run's namespace, both ways."""
    want = {f"{NS}/{n}" for n in ("position_controller", "attitude_controller", "plant_simulator")}
    ways = {"daemon": (), "no daemon": ("--no-daemon", "--spin-time", "3")}
    seen = {how: set() for how in ways}
    end = time.monotonic() + 60
    while True:
        for how, args in ways.items():
            if not want <= seen[how]:
                require_alive(live_run)
                seen[how] = set(ros2("node", "list", *args).stdout.split())
        if all(want <= out for out in seen.values()) or time.monotonic() > end:
            break
        time.sleep(1.0)
    for how, out in seen.items():
        assert want <= out, f"{how}: {sorted(out)}"


def test_param_set_refused_with_the_reason_and_accepted_when_valid(live_run):
    sc = load_scenario("hover")
    bad, good = 50.0, 1.2
    # the core decides which value breaks the paper's conditions; the node must agree
    assert not P.check_conditions(P.replace(sc.params, attitude={"k4": bad}), sc.a0_bar(), sc.controller).ok
    assert P.check_conditions(P.replace(sc.params, attitude={"k4": good}), sc.a0_bar(), sc.controller).ok
    node = f"{NS}/attitude_controller"
    refused = ros2("param", "set", "--no-daemon", node, "attitude.k4", str(bad), check=False)
    text = refused.stdout + refused.stderr
    assert "Setting parameter failed" in text and "lower attitude.k4" in text, text
    assert "Double value is: 1.0" in ros2("param", "get", "--no-daemon", node, "attitude.k4").stdout, \
        "the old value stays"
    accepted = ros2("param", "set", "--no-daemon", node, "attitude.k4", str(good))
    assert "Set parameter successful" in accepted.stdout, accepted.stdout
    # the vehicle is the plant's: a controller refuses vehicle.* with the reason and names its model.*
    refused = ros2("param", "set", "--no-daemon", node, "vehicle.mass", "2.0", check=False)
    text = refused.stdout + refused.stderr
    assert "Setting parameter failed" in text and "plant_simulator" in text and "model.mass" in text, text
    assert "Double value is: 1.045" in ros2("param", "get", "--no-daemon", f"{NS}/plant_simulator",
                                            "vehicle.mass").stdout


def test_param_describe_shows_units_ranges_and_only_the_groups_the_node_uses(live_run):
    """The plant's runtime options come from the parameter schema (unit, range, read-only) like its core
    parameters; it declares the groups it flies with, never a controller's gains."""
    node = f"{NS}/plant_simulator"
    out = ros2("param", "describe", "--no-daemon", node, "stall_timeout", "plant.rate_hz").stdout
    stall, rate = out.split("Parameter name: plant.rate_hz")
    assert "[s]" in stall and "Read only: true" in stall and "Max value: 1000000.0" in stall, out
    assert "[Hz]" in rate and "Min value: 600.0" in rate and "Max value: 60000.0" in rate, out
    names = set(ros2("param", "list", "--no-daemon", node).stdout.split())
    assert {"vehicle.mass", "plant.rate_hz", "position.rate_hz", "attitude.rate_hz", "stall_timeout"} <= names, names
    assert not {n for n in names if n.startswith(("position.k", "attitude.k", "pid.", "model."))}, names


def test_topic_echo_shows_the_plants_latched_status(live_run):
    """The run status the orchestrator waits for is an ordinary latched topic a user can echo."""
    require_alive(live_run)
    out = ros2("topic", "echo", "--once", f"{NS}/plant_simulator/status", timeout=60).stdout
    assert "key: state" in out and "value: running" in out and "vtolft/plant_simulator" in out, out


def test_param_dump_loads_back_as_a_params_file(live_run, tmp_path):
    """`ros2 param dump` of the running position controller (alpha_p = 0.3 from `vtolft run -p`, not
    the scenario's 0.25) starts `ros2 run vtolft_ros position_controller --ros-args --params-file` (in
    another domain) with exactly those parameters: its own dump is the same."""
    node = f"{NS}/position_controller"
    dump = ros2("param", "dump", "--no-daemon", node).stdout
    doc = yaml.safe_load(dump)
    assert doc[node]["ros__parameters"]["position"]["alpha_p"] == 0.3
    path = tmp_path / "dump.yaml"
    path.write_text(dump)
    lease = DomainLease()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.id))
    log = tmp_path / "node.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([str(ROS2), "run", "vtolft_ros", "position_controller", "--ros-args", "--params-file",
                                 str(path), "-r", f"__ns:={NS}"], stdout=fh, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)
    try:
        again = None
        end = time.monotonic() + 40
        while time.monotonic() < end and proc.poll() is None and again is None:
            r = ros2("param", "dump", "--no-daemon", node, env=env, check=False)
            if r.returncode == 0 and node in r.stdout:
                again = yaml.safe_load(r.stdout)
        assert proc.poll() is None, log.read_text()
        assert again == doc, (again, log.read_text())
    finally:
        os.killpg(proc.pid, signal.SIGINT)    # as Ctrl-C does: `ros2 run` leaves the signal to its child
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)    # `ros2 run` and the node it started
            proc.wait()
        lease.release()
    assert proc.returncode == 0, log.read_text()
    assert not BAD.search(log.read_text()), log.read_text()


def test_topic_pub_fault_then_late_joiners_get_it_at_once(live_run, tmp_path):
    """The README's `ros2 topic pub` on /vtol/fault takes effect (the plant reports it on the latched
    fault_active); a `ros2 topic echo` and a second recorder started afterwards get the fault in force
    at once, although it never changes again."""
    require_alive(live_run)
    ros2("topic", "pub", "--once", "-w", "2", f"{NS}/fault", "std_msgs/msg/Float64MultiArray",
         "{data: [0.3, 0, 0, 0]}", timeout=120)
    time.sleep(1.0)            # applied at the next plant step; nothing changes the fault after this
    bag, log = tmp_path / "late", tmp_path / "late.log"
    with open(log, "w") as fh:
        rec = subprocess.Popen([str(ROS2), "run", "vtolft_ros", "recorder", "--ros-args", "-p", f"output:={bag}",
                                "-p", f"topics:=[{NS}/fault_active]", "-p", "use_sim_time:=true"],
                               stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        # as a user types it (the daemon discovers the publisher's QoS; stopped at the end of the module)
        echo = ros2("topic", "echo", "--once", f"{NS}/fault_active", timeout=30).stdout
        assert _wait_text(log, "recorder ready", 30, rec), log.read_text()
        # the latched sample arrives once discovery has matched the plant's writer, not at a fixed time
        assert _wait_text(log, f"first message on {NS}/fault_active", 30, rec), log.read_text()
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        try:
            rec.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(rec.pid, signal.SIGKILL)
            rec.wait()
    msg = yaml.safe_load(echo.split("---")[0])
    assert msg["position"] == pytest.approx([0.3, 0.0, 0.0, 0.0]), msg
    stamp_ns = msg["header"]["stamp"]["sec"] * 10**9 + msg["header"]["stamp"]["nanosec"]
    assert stamp_ns > 0, "the plant's own report of the fault it applied, stamped with its sim time"
    assert rec.returncode == 0, log.read_text()
    from vtolft_ros import wire
    from vtolft_ros.bag.reader import BagReader
    msgs = list(BagReader(bag).messages(raw=True))
    assert len(msgs) == 1, log.read_text()
    t_ns, pos = wire.parse_joint_state_position(msgs[0][2])
    assert pos == pytest.approx((0.3, 0.0, 0.0, 0.0)) and t_ns == stamp_ns


def test_topic_pub_wind_takes_effect(live_run):
    require_alive(live_run)
    ros2("topic", "pub", "--once", "-w", "2", f"{NS}/wind", "geometry_msgs/msg/Vector3Stamped",
         "{vector: {x: 0, y: 3, z: 0}}", timeout=120)
    time.sleep(1.0)
    msg = yaml.safe_load(ros2("topic", "echo", "--once", f"{NS}/wind_active", timeout=30).stdout.split("---")[0])
    # hover has no turbulence: the total wind is the mean one set here
    assert msg["vector"]["y"] == pytest.approx(3.0, abs=1e-6), msg
    assert msg["vector"]["x"] == pytest.approx(0.0, abs=1e-6)


def test_the_live_runs_bag_holds_the_cli_inputs(stopped_run):
    text = stopped_run["stopped"] or ""
    assert stopped_run["proc"].returncode == 130, text
    out = stopped_run["out"]
    for log in (out / "logs").glob("*.log"):
        assert not BAD.search(log.read_text(errors="replace")), log.name
    from vtolft_ros.analysis.rundata import load_run
    rd = load_run(out / "bag")
    values = [tuple(v) for _t, v in rd.faults]
    assert values[-1] == (0.3, 0.0, 0.0, 0.0), values


# ------------------------------------------------------------------------------------------------
# ros2 launch

def _launch(out: Path, seconds: int, *args):
    """`ros2 launch vtolft_ros sim.launch.py ...` under `timeout -s INT` (SIGINT to ros2 launch only)."""
    cmd = ["timeout", "--foreground", "--preserve-status", "-s", "INT", str(seconds), str(ROS2), "launch",
           "vtolft_ros", "sim.launch.py", f"out:={out}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 60, stdin=subprocess.DEVNULL)


def _processes_mentioning(text: str) -> list:
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text.encode() in (d / "cmdline").read_bytes():
                    found.append(d.name)
            except OSError:
                pass
    return found


def test_ros2_launch_realtime_stops_cleanly_on_sigint_and_its_bag_analyses(launch_realtime):
    out, proc = launch_realtime["out"], launch_realtime["proc"]
    if launch_realtime["text"] is None:
        launch_realtime["text"] = proc.communicate(timeout=90)[0]
    text = launch_realtime["text"]
    assert proc.returncode == 0, text[-4000:]
    assert "user interrupted with ctrl-c" in text     # stopped by the SIGINT, not by the end of the run
    assert not BAD.search(text), text[-4000:]
    assert text.count("process has finished cleanly") == 6, text[-3000:]   # recorder, 3 nodes, fault_estimator, scenario_player
    assert not _processes_mentioning(str(out)), "processes of the launch are still running"
    assert (out / "bag" / "metadata.yaml").is_file()
    a = subprocess.run([sys.executable, "-m", "vtolft_ros.cli", "analyze", str(out / "bag"), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert a.returncode == 0, a.stderr
    res = json.loads(a.stdout)
    assert res["scenario"] == "hover" and res["ec_n"] > 0
    if res.get("rmse_m") is not None:     # the run passed the steady-state start (10 s) before the SIGINT
        assert res["rmse_m"] < 0.2


def test_ros2_launch_lockstep_plays_the_schedule_and_equals_vtolft_sim(tmp_path):
    """Lockstep under launch: the plant holds at the scheduled times until the scenario_player's inputs
    arrive, so the run is the in-process loop's, faults at their exact step."""
    require_ros2(launch=True)
    import numpy as np

    from vtolft_ros.analysis.rundata import load_run
    from vtolft_ros.core.simulation import simulate
    doc = yaml.safe_load((Path(load_scenario("case2").source)).read_text())
    doc.update(name="case2-short", duration=3.0, steady_state_start=1.0,
               faults=[{"t": 1.0, "value": [0.0, 0.0, 0.1, 0.15]}, {"t": 2.0, "value": [0.3, 0.0, 0.0, 0.0]}])
    scen = tmp_path / "case2-short.yaml"
    scen.write_text(yaml.safe_dump(doc))
    out = tmp_path / "launch-ls"
    r = _launch(out, 120, f"scenario:={scen}", "mode:=lockstep")
    text = r.stdout + r.stderr
    assert r.returncode == 0, text[-4000:]
    assert "plant_simulator ended the run" in text or "process has finished cleanly" in text
    assert not BAD.search(text), text[-4000:]
    rd = load_run(out / "bag")
    res = simulate(load_scenario(str(scen)))
    assert len(rd.pos["t"]) == len(res.pos["t"]) == 360
    assert np.abs(rd.pos["p"] - res.pos["p"]).max() < 1e-6
    assert [round(t, 6) for t, _ in rd.faults] == [0.0, 1.0, 2.0]
    assert rd.info.get("source") == "ros2 launch"
