# SPDX-License-Identifier: Apache-2.0
"""Write an in-process run (``vtolft sim --out``) as the same rosbag2 MCAP bag the ROS loop records.

Same topics, types, frames and stamps as the three-process lockstep loop (log time = sim time),
so ``vtolft analyze`` and any rosbag2/MCAP tool read both alike. The messages are encoded by
:mod:`vtolft_ros.wire`, the codecs the nodes publish with: the same bytes as the ROS loop (exact
length, zero padding), no rclpy needed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import wire as W
from ..core import fault_estimator as FE
from ..errors import BagError
from ..topics import (ATTITUDE_ESTIMATE, ATTITUDE_SETPOINT, CLOCK, DEFAULT_NAMESPACE, DIAGNOSTICS, DISTURBANCE_FORCE,
                      DISTURBANCE_TORQUE, FAULT_ACTIVE, FAULT_ESTIMATE, GROUND_TRUTH, ODOMETRY, POSITION_ESTIMATE, Q_C_FILTERED, REFERENCE_USED,
                      ROTOR_COMMAND, ROTOR_THRUST, THRUST_SETPOINT, WIND_ACTIVE, Topic, resolve)
from .writer import BagWriter, qos_profiles_yaml


def realism_info(scenario) -> dict:
    """What a run's bag metadata (vtolft_run.json) says about its measured state, model and gusts."""
    lists = lambda d: {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}   # tuples as JSON lists
    sens = scenario.sensors
    return {"sensors": None if sens is None else {**sens.__dict__, "description": sens.describe()},
            "model_error": lists(scenario.model_error), "model_error_text": scenario.describe_model_error(),
            "vehicle_truth": lists(scenario.params.vehicle.__dict__),
            "vehicle_model": lists(scenario.model_params().vehicle.__dict__),
            "gusts": [{"type": type(g).__name__, **lists(g.__dict__)} for g in scenario.gusts]}


def write_sim_bag(result, scenario, out: Path, namespace: str = DEFAULT_NAMESPACE) -> Path:
    """Write ``result`` (a SimResult) as a bag directory ``out``; returns its path."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise BagError(f"{out} exists and is not empty; choose another --out (recorded bags are never overwritten)")
    pos, att = result.pos, result.att
    items: list[tuple[int, int, Topic, bytes]] = []  # (t_ns, order, topic, CDR bytes)
    state_at = {}
    meas_at = {}      # with sensors on: what the controllers got (odometry); state_at is then ground truth
    sensors = "p_meas" in pos

    def record_state(series, i, ns):     # the 13-element state (p, v, q, w) of tick i, and what was measured
        state_at[ns] = tuple(c for k in ("p", "v", "q", "w") for c in series[k][i])
        if sensors:
            meas_at[ns] = tuple(c for k in ("p_meas", "v_meas", "q_meas", "w_meas") for c in series[k][i])
    for i, t in enumerate(pos["t"]):
        ns = W.to_ns(t)
        record_state(pos, i, ns)
        items.append((ns, 2, ATTITUDE_SETPOINT, W.quaternion_stamped(ns, pos["q_c_raw"][i])))
        items.append((ns, 2, THRUST_SETPOINT, W.vector3_stamped(ns, (0.0, 0.0, pos["thrust"][i]), W.BODY)))
        items.append((ns, 2, REFERENCE_USED, W.reference(ns, (tuple(pos["p0"][i]), tuple(pos["p0d"][i]),
                                                                   tuple(pos["p0dd"][i])))))
        items.append((ns, 2, POSITION_ESTIMATE, W.vector3_stamped(ns, pos["u_hat"][i], W.WORLD)))
        items.append((ns, 4, WIND_ACTIVE, W.vector3_stamped(ns, pos["wind"][i], W.WORLD)))
    for i, t in enumerate(att["t"]):
        ns = W.to_ns(t)
        record_state(att, i, ns)
        items.append((ns, 3, ROTOR_COMMAND, W.joint_state(ns, effort=att["rotor_cmd"][i])))
        items.append((ns, 3, ATTITUDE_ESTIMATE, W.vector3_stamped(ns, att["tau_hat"][i], W.BODY)))
        items.append((ns, 3, Q_C_FILTERED, W.quaternion_stamped(ns, att["q_c"][i])))
        items.append((ns, 4, ROTOR_THRUST, W.joint_state(ns, effort=att["rotor_thrust"][i])))
        items.append((ns, 4, DISTURBANCE_FORCE, W.vector3_stamped(ns, att["dist_force"][i], W.WORLD)))
        items.append((ns, 4, DISTURBANCE_TORQUE, W.vector3_stamped(ns, att["dist_torque"][i], W.BODY)))
    # the fault diagnosis, as the fault_estimator node publishes it (same rate, same events)
    est = att.get("fault_est")
    if est is not None and len(est) and not np.isnan(est[0][0]):
        prm = scenario.params
        rate, pub = prm.attitude.rate_hz, prm.diagnosis.publish_rate_hz
        for i, t in enumerate(att["t"]):
            if FE.publish_due(t, rate, pub):
                ns = W.to_ns(t)
                items.append((ns, 3, FAULT_ESTIMATE, W.joint_state(ns, position=est[i], effort=att["fault_conf"][i])))
        for e in result.diagnosis_events:
            ns = W.to_ns(e[2])
            items.append((ns, 3, DIAGNOSTICS, W.diagnostics(ns, FE.DIAG_NAME, 1 if e[0] == "onset" else 0,
                                                                FE.event_text(e), FE.event_values(e))))
        tc = FE.estimator_time_constants(result.controller, prm)
        d = prm.diagnosis
        t_end_ns = W.to_ns(result.duration_s)
        items.append((t_end_ns, 5, DIAGNOSTICS, W.diagnostics(t_end_ns, FE.DIAG_NAME, 0, "in-process", {
            "threshold": repr(d.threshold), "clear_ratio": repr(d.clear_ratio), "hold_s": repr(d.hold_s),
            "settle_s": repr(d.arm_factor * (tc[0] + tc[1]))})))
    for ns, x in state_at.items():
        items.append((ns, 0, CLOCK, W.clock(ns)))
        items.append((ns, 1, ODOMETRY, W.odometry(ns, meas_at[ns] if sensors else x)))
        if sensors:
            items.append((ns, 1, GROUND_TRUTH, W.odometry(ns, x)))
    for t, v in result.faults:
        ns = W.to_ns(t)
        items.append((ns, 0, FAULT_ACTIVE, W.joint_state(ns, position=v)))
    t_end = W.to_ns(result.duration_s)
    for name, key in (("vtolft/position_controller", "position"), ("vtolft/attitude_controller", "attitude")):
        items.append((t_end, 5, DIAGNOSTICS, W.diagnostics(t_end, name, 0, "in-process", {
            "compute_time_mean_us": repr(float(result.step_time_us.get(key, float("nan")))),
            "controller": result.controller})))
    items.append((t_end, 5, DIAGNOSTICS, W.diagnostics(t_end, "vtolft/plant_simulator", 2 if result.crashed else 0,
                                                          result.end_reason, {"end_reason": result.end_reason})))
    items.sort(key=lambda it: (it[0], it[1]))
    out.mkdir(parents=True, exist_ok=True)
    latched = qos_profiles_yaml(depth=1, durability="transient_local")   # offered as the plant offers it
    with BagWriter(out) as w:
        names: dict[Topic, str] = {}
        for ns, _o, topic, data in items:
            name = names.get(topic)
            if name is None:
                name = names[topic] = resolve(topic, namespace)
                w.add_topic(name, topic.type, latched if topic.latched else None)
            w.write(name, data, ns)
    info = {"scenario": scenario.name, "controller": result.controller, "mode": "in-process",
            "duration_s": result.duration_s, "steady_state_start": scenario.steady_state_start,
            "ct_threshold": scenario.ct_threshold, "ct_hold": scenario.ct_hold, "namespace": namespace,
            "preset": scenario.preset, "end_reason": result.end_reason, "crashed": result.crashed,
            "source": "vtolft sim", **realism_info(scenario)}
    (out / "vtolft_run.json").write_text(json.dumps(info, indent=2))
    return out
