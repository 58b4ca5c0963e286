# SPDX-License-Identifier: Apache-2.0
"""Launch the closed loop: the three nodes, the scenario_player and (optionally) the recorder.

    ros2 launch vtolft_ros sim.launch.py scenario:=case2 mode:=realtime controller:=proposed \\
        record:=true out:=runs/launch-case2 namespace:=/vtol

Arguments: ``scenario`` (bundled name or YAML path, default hover), ``mode`` (lockstep |
realtime), ``controller`` (empty = the scenario's), ``record`` (true: the recorder writes
``OUT/bag``), ``out`` (run directory, default ``runs/launch-<scenario>-<time>``), ``namespace``
(default /vtol), ``duration`` (s, empty = the scenario's), ``time_scale`` (realtime), ``foxglove``
(port of the live view served by the recorder, 0 = off).

Each node gets its own params file in ``OUT/params/`` written by the same code as `vtolft run`
(:func:`vtolft_ros.orchestrate.write_node_params`): the scenario's parameters and, in lockstep, the
plant's input barriers for the schedule, so lockstep works under launch too (the plant holds at each
scheduled time until the scenario_player's inputs for it have arrived). ``OUT/run.json`` describes
the run for ``vtolft analyze OUT/bag``. When the plant ends the run (duration reached, crash) the
launch shuts down: every node gets SIGINT, the recorder finalises the bag. Ctrl-C does the same.
"""

import os
import time
from pathlib import Path

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler,
                            SetEnvironmentVariable)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = {
    "scenario": ("hover", "bundled scenario name or scenario YAML path"),
    "mode": ("lockstep", "lockstep (deterministic, the plant waits for the controllers) or realtime"),
    "controller": ("", "proposed, nonsingular, observer or pid (empty: the scenario's)"),
    "record": ("true", "record every topic to OUT/bag with the recorder"),
    "out": ("", "run directory (params, run.json, bag); default runs/launch-<scenario>-<time>"),
    "namespace": ("/vtol", "vehicle namespace"),
    "duration": ("", "sim seconds to run (empty: the scenario's)"),
    "time_scale": ("1.0", "realtime: sim seconds per wall second"),
    "foxglove": ("0", "with record:=true, also serve every topic live on the Foxglove WebSocket port (0 = off)"),
}


def _truthy(text: str) -> bool:
    if text.strip().lower() in ("true", "1", "yes", "on"):
        return True
    if text.strip().lower() in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"record:={text!r}: expected true or false")


#: a stopping node first waits up to 10 s (nodes.common.DRAIN_TIMEOUT_S) until the recorder has
#: acknowledged what it published; launch's default 5 s before SIGTERM would cut that short
STOP = {"sigterm_timeout": "15", "sigkill_timeout": "10"}


def _setup(context):
    import json

    from vtolft_ros.core.scenario import load_scenario
    from vtolft_ros.core.fault_estimator import estimator_time_constants
    from vtolft_ros.orchestrate import (DIAG_NODE, NODES, check_namespace, fastdds_profile_env, recorder_env,
                                        run_description, write_node_params, write_recorder_params)

    arg = {k: LaunchConfiguration(k).perform(context) for k in ARGS}
    sc = load_scenario(arg["scenario"])
    controller = arg["controller"] or sc.controller
    mode = arg["mode"]
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode:={mode!r}: expected lockstep or realtime")
    ns = check_namespace(arg["namespace"])
    record = _truthy(arg["record"])
    duration = float(arg["duration"]) if arg["duration"] else sc.duration
    out = Path(arg["out"] or f"runs/launch-{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}").absolute()
    bag = out / "bag"
    if record and bag.exists():
        raise ValueError(f"{bag} already exists; choose another out:= (recorded runs are never overwritten)")
    # the fault diagnosis (never in the loop's barriers) when the controller publishes estimates
    diagnosis = estimator_time_constants(controller, sc.params) is not None and sc.params.diagnosis.enabled
    paths = write_node_params(out / "params", sc, controller, mode, namespace=ns, duration=duration,
                              time_scale=float(arg["time_scale"]), recorder_present=record, diagnosis=diagnosis)
    (out / "run.json").write_text(json.dumps(run_description(sc, controller, mode, duration, ns,
                                                             source="ros2 launch"), indent=2))
    actions = [LogInfo(msg=f"vtolft: {sc.name} / {controller}, {mode}, run directory {out}")]
    # the run's Fast DDS profile (as `vtolft run`: the reliable writers' heartbeat period), unless one is set
    profile = fastdds_profile_env(os.environ)
    actions += [SetEnvironmentVariable(k, v) for k, v in profile.items()]
    if record:
        rec = write_recorder_params(out / "params" / "recorder.yaml", bag, ns, int(arg["foxglove"] or 0))
        # with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the recorder over UDP on 127.0.0.1 (as `vtolft run`)
        env = {**os.environ, **profile}
        rec_env = {k: v for k, v in recorder_env(env).items() if env.get(k) != v}
        actions.append(Node(package="vtolft_ros", executable="recorder", namespace=ns, parameters=[str(rec)],
                            output="screen", additional_env=rec_env, **STOP))
    nodes = {n: Node(package="vtolft_ros", executable=n, namespace=ns, parameters=[str(paths[n])], output="screen",
                     **STOP) for n in ((*NODES, DIAG_NODE) if diagnosis else NODES)}
    actions += list(nodes.values())
    actions.append(Node(package="vtolft_ros", executable="scenario_player", namespace=ns, output="screen", **STOP,
                        parameters=[{"scenario": str(Path(sc.source).resolve()) if sc.source else sc.name,
                                     "readers": 2 if record else 1, "use_sim_time": True}]))
    actions.append(RegisterEventHandler(OnProcessExit(
        target_action=nodes["plant_simulator"],
        on_exit=[EmitEvent(event=Shutdown(reason="plant_simulator ended the run"))])))
    return actions


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGS.items()]
                             + [OpaqueFunction(function=_setup)])
