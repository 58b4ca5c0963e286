"""Load a run's time series from a bag into the same arrays the in-process loop returns.

``pos``: one sample per position tick: odometry whose stamp matches a ``reference`` message
(p, v and the p0, p0', p0'' the controller used), with the estimate u_u^ and the setpoint.
``att``: one sample per attitude tick: odometry at the ``rotor_thrust`` stamps, q, w, the
filtered command q_c, rotor commands, actual thrusts, tau_u^, true disturbances, wind.
Messages are streamed (one pass, per-stamp joins), so long bags do not load every message object.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BagError
from ..topics import DEFAULT_NAMESPACE


def _ns(h):
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


@dataclass
class RunData:
    pos: dict
    att: dict
    faults: list
    info: dict = field(default_factory=dict)       # scenario/controller metadata if the bag has it
    diagnostics: dict = field(default_factory=dict)  # status name -> last key/values
    topics_missing: list = field(default_factory=list)
    truncated: bool = False


REQUIRED = ("odometry", "reference", "rotor_thrust")


def load_run(bag_path, namespace: str = DEFAULT_NAMESPACE) -> RunData:
    from ..bag.reader import BagReader
    rd = BagReader(bag_path)
    ns = namespace.rstrip("/")
    name = {k: f"{ns}/{k}" for k in ("odometry", "reference", "rotor_thrust", "rotor_thrust_cmd",
                                     "position_controller/estimate", "attitude_controller/estimate",
                                     "attitude_controller/q_c_filtered", "attitude_setpoint", "thrust_setpoint",
                                     "disturbance/force", "disturbance/torque", "fault_active", "wind_active")}
    name["diagnostics"] = "/diagnostics"
    present = set(rd.topics)
    missing = [k for k in REQUIRED if name[k] not in present]
    if missing:
        raise BagError(f"{bag_path}: bag lacks the topic(s) {', '.join(name[k] for k in missing)} needed for the "
                       f"tracking metrics (present: {', '.join(sorted(present)) or 'none'}); was it recorded "
                       f"from a vtolft loop with namespace {namespace}?")
    odom, ref, est_p = {}, {}, {}
    thrust, cmd, est_a, qcf, dforce, dtorque = {}, {}, {}, {}, {}, {}
    wind = {}
    faults = []
    diags = {}
    by_topic = {v: k for k, v in name.items()}
    for topic, _log_ns, msg in rd.messages([t for t in name.values() if t in present]):
        k = by_topic[topic]
        if k == "diagnostics":
            for st in msg.status:
                diags[st.name] = {kv.key: kv.value for kv in st.values} | {"message": st.message}
            continue
        s = _ns(msg.header)
        if k == "odometry":
            p, o, tl, ta = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear, msg.twist.twist.angular
            odom[s] = ((p.x, p.y, p.z), (o.w, o.x, o.y, o.z), (tl.x, tl.y, tl.z), (ta.x, ta.y, ta.z))
        elif k == "reference":
            pt = msg.points[0]
            tr = pt.transforms[0].translation
            vel = pt.velocities[0].linear if pt.velocities else None
            ref[s] = ((tr.x, tr.y, tr.z), (vel.x, vel.y, vel.z) if vel else (0.0, 0.0, 0.0))
        elif k == "position_controller/estimate":
            est_p[s] = (msg.vector.x, msg.vector.y, msg.vector.z)
        elif k == "rotor_thrust":
            thrust[s] = tuple(msg.effort)
        elif k == "rotor_thrust_cmd":
            cmd[s] = tuple(msg.effort)
        elif k == "attitude_controller/estimate":
            est_a[s] = (msg.vector.x, msg.vector.y, msg.vector.z)
        elif k == "attitude_controller/q_c_filtered":
            qq = msg.quaternion
            qcf[s] = (qq.w, qq.x, qq.y, qq.z)
        elif k == "disturbance/force":
            dforce[s] = (msg.vector.x, msg.vector.y, msg.vector.z)
        elif k == "disturbance/torque":
            dtorque[s] = (msg.vector.x, msg.vector.y, msg.vector.z)
        elif k == "wind_active":
            wind[s] = (msg.vector.x, msg.vector.y, msg.vector.z)
        elif k == "fault_active":
            faults.append((s * 1e-9, tuple(msg.position)))
    from ..core.quaternion import rotate
    pos_t = sorted(s for s in ref if s in odom)
    nan3 = (np.nan,) * 3
    pos = {"t": np.array([s * 1e-9 for s in pos_t]),
           "p": np.array([odom[s][0] for s in pos_t]).reshape(-1, 3),
           "v": np.array([rotate(odom[s][1], odom[s][2]) for s in pos_t]).reshape(-1, 3),
           "p0": np.array([ref[s][0] for s in pos_t]).reshape(-1, 3),
           "p0d": np.array([ref[s][1] for s in pos_t]).reshape(-1, 3),
           "u_hat": np.array([est_p.get(s, nan3) for s in pos_t]).reshape(-1, 3)}
    att_t = sorted(s for s in thrust if s in odom)
    att = {"t": np.array([s * 1e-9 for s in att_t]),
           "p": np.array([odom[s][0] for s in att_t]).reshape(-1, 3),
           "q": np.array([odom[s][1] for s in att_t]).reshape(-1, 4),
           "w": np.array([odom[s][3] for s in att_t]).reshape(-1, 3),
           "q_c": np.array([qcf.get(s, (np.nan,) * 4) for s in att_t]).reshape(-1, 4),
           "rotor_cmd": np.array([cmd.get(s, (np.nan,) * 4) for s in att_t]).reshape(-1, 4),
           "rotor_thrust": np.array([thrust[s] for s in att_t]).reshape(-1, 4),
           "tau_hat": np.array([est_a.get(s, nan3) for s in att_t]).reshape(-1, 3),
           "dist_force": np.array([dforce.get(s, nan3) for s in att_t]).reshape(-1, 3),
           "dist_torque": np.array([dtorque.get(s, nan3) for s in att_t]).reshape(-1, 3)}
    wt = sorted(wind)
    att["wind_t"] = np.array([s * 1e-9 for s in wt])
    att["wind"] = np.array([wind[s] for s in wt]).reshape(-1, 3)
    info = _bag_info(Path(bag_path))
    optional_missing = [name[k] for k in name if name[k] not in present and k not in REQUIRED]
    return RunData(pos=pos, att=att, faults=faults, info=info, diagnostics=diags, topics_missing=optional_missing,
                   truncated=bool(getattr(rd, "truncated", False)))


def _bag_info(path: Path) -> dict:
    """The run description the orchestrator / `vtolft sim --out` stored with the bag (if any)."""
    d = path if path.is_dir() else path.parent
    for cand in (d / "vtolft_run.json", d.parent / "run.json"):
        if cand.is_file():
            try:
                return json.loads(cand.read_text())
            except (OSError, ValueError):
                pass
    meta = d / "metadata.yaml"
    if meta.is_file():
        import yaml
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"].get("custom_data") or {}
            if "vtolft_run" in info:
                return json.loads(info["vtolft_run"])
        except Exception:
            pass
    return {}
