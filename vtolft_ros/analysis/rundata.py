# SPDX-License-Identifier: Apache-2.0
"""Load a run's time series from a bag into the same arrays the in-process loop returns.

``pos``: one sample per position tick: odometry whose stamp matches a ``reference`` message
(p, v and the p0, p0', p0'' the controller used), with the estimate u_u^ and the setpoint.
``att``: one sample per attitude tick: odometry at the ``rotor_thrust`` stamps, q, w, the
filtered command q_c, rotor commands, actual thrusts, tau_u^, true disturbances, wind.

Streaming and memory: one pass over the bag; each message's few numbers go straight from its CDR
bytes (:mod:`vtolft_ros.wire`) into flat ``array('d')`` buffers per topic (8 bytes a number, no message
objects kept); the per-stamp joins are then done on sorted numpy stamp arrays. A 10-minute bag
(~1.6 M messages) needs ~100 MB beyond the interpreter. The first message of every topic is also
decoded with the bag's own schema and compared; a topic whose bytes do not match the expected
layout is decoded with the schema decoder throughout (slower, same result).

Joins: a stamp that occurs twice on a topic keeps its **first published** message (the earliest publish
time; ties in recording order), as the nodes keep the first they receive, so an echo of a loop topic cannot
change what the analysis sees (README, "Bad messages").
"""

from __future__ import annotations

import functools
import json
import math
from array import array
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import wire
from ..errors import BagError
from ..topics import DEFAULT_NAMESPACE

_DIAG_NAME = "vtolft/fault_estimator"   # = core.fault_estimator.DIAG_NAME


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
    problems: list = field(default_factory=list)   # why the bag counts as truncated (reader's words)
    warnings: list = field(default_factory=list)   # messages skipped or decoded the slow way, and why
    namespace: str = DEFAULT_NAMESPACE
    bag_path: str = ""
    diag: dict = field(default_factory=dict)       # fault_estimate: t (s), v (n x 4), conf (n x 4); empty if absent
    diag_events: list = field(default_factory=list)  # fault detector events (kind, rotor 0..3, t, t_start, v)


REQUIRED = ("odometry", "reference", "rotor_thrust")

# key -> (fast parser, generic extractor from a decoded message, values per row (None = variable))
_V3 = (wire.parse_vector3_stamped, lambda m: (_ns(m.header), (m.vector.x, m.vector.y, m.vector.z)), 3)


def _g_odometry(m):
    p, o, tl, ta = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear, m.twist.twist.angular
    return _ns(m.header), ((p.x, p.y, p.z), (o.w, o.x, o.y, o.z), (tl.x, tl.y, tl.z), (ta.x, ta.y, ta.z))


def _g_reference(m):
    if not m.points or not m.points[0].transforms:
        raise wire.EmptyReference()
    pt = m.points[0]
    tr = pt.transforms[0].translation
    vel = pt.velocities[0].linear if pt.velocities else None
    acc = pt.accelerations[0].linear if pt.accelerations else None
    return _ns(m.header), ((tr.x, tr.y, tr.z), (vel.x, vel.y, vel.z) if vel else (0.0, 0.0, 0.0),
                           (acc.x, acc.y, acc.z) if acc else (0.0, 0.0, 0.0))


def _g_quat(m):
    q = m.quaternion
    return _ns(m.header), (q.w, q.x, q.y, q.z)


def _g_diag(m):
    return _ns(m.header), [(st.level if isinstance(st.level, int) else ord(st.level), st.name, st.message,
                            {kv.key: kv.value for kv in st.values}) for st in m.status]


_KINDS = {
    "odometry": (wire.parse_odometry, _g_odometry, 13),
    "ground_truth/odometry": (wire.parse_odometry, _g_odometry, 13),
    "reference": (wire.parse_reference, _g_reference, 9),
    "rotor_thrust": (wire.parse_joint_state_effort, lambda m: (_ns(m.header), tuple(m.effort)), 4),
    "rotor_thrust_cmd": (wire.parse_joint_state_effort, lambda m: (_ns(m.header), tuple(m.effort)), 4),
    "position_controller/estimate": _V3,
    "attitude_controller/estimate": _V3,
    "attitude_controller/q_c_filtered": (wire.parse_quaternion_stamped, _g_quat, 4),
    "attitude_setpoint": (wire.parse_quaternion_stamped, _g_quat, 4),
    "thrust_setpoint": _V3,
    "disturbance/force": _V3,
    "disturbance/torque": _V3,
    "fault_active": (wire.parse_joint_state_position, lambda m: (_ns(m.header), tuple(m.position)), None),
    "wind_active": _V3,
    "fault_estimate": (wire.parse_joint_state_position_effort, lambda m: (_ns(m.header), (*m.position, *m.effort)), 8),
    "diagnostics": (wire.parse_diagnostics, _g_diag, None),
}
OPTIONAL = tuple(k for k in _KINDS if k not in (*REQUIRED, "diagnostics"))     # the loop's other topics


def _flat(key, vals):
    """Row of floats for the buffers (odometry and reference are nested tuples)."""
    if key in ("odometry", "ground_truth/odometry"):
        return (*vals[0], *vals[1], *vals[2], *vals[3])
    return (*vals[0], *vals[1], *vals[2]) if key == "reference" else vals


def _same(a, b) -> bool:
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


class _Topic:
    """Flat buffers of one topic: stamps (int64) and values (float64, ``width`` per message)."""

    def __init__(self, width):
        self.width = width
        self.stamps = array("q")
        self.sent = array("q")          # publish time (ns): orders the messages of one stamp
        self.values = array("d")
        self.skipped = 0
        self.skip_reason = ""

    def table(self):
        """(unique sorted stamps, values rows) keeping the first published message of a repeated stamp."""
        st = np.frombuffer(self.stamps, dtype=np.int64) if len(self.stamps) else np.zeros(0, np.int64)
        v = (np.frombuffer(self.values, dtype=np.float64) if len(self.values) else np.zeros(0)).reshape(-1, self.width)
        if len(st) < 2 or bool(np.all(st[1:] > st[:-1])):   # the usual case: no copy
            return st, v
        sent = np.frombuffer(self.sent, dtype=np.int64)
        order = np.lexsort((sent, st))             # by stamp, then publish time; stable: ties in recording order
        st, v = st[order], v[order]
        keep = np.ones(len(st), bool)
        keep[1:] = st[1:] != st[:-1]
        return st[keep], v[keep]


def _lookup(table, stamps, width, cols=None):
    """Rows (columns ``cols``) of ``table`` at ``stamps`` (NaN where the topic has no message with that stamp)."""
    st, v = table
    if cols is not None:
        v = v[:, cols]
        width = v.shape[1]
    out = np.full((len(stamps), width), np.nan)
    if len(st) and len(stamps):
        if len(st) == len(stamps) and np.array_equal(st, stamps):
            out[:] = v
            return out
        idx = np.minimum(np.searchsorted(st, stamps), len(st) - 1)
        hit = st[idx] == stamps
        out[hit] = v[idx[hit]]
    return out


def _rotate(q, v):
    """core.quaternion.rotate row by row (same operations in the same order, so bit-identical)."""
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]
    tx = 2.0 * (q2 * v2 - q3 * v1)
    ty = 2.0 * (q3 * v0 - q1 * v2)
    tz = 2.0 * (q1 * v1 - q2 * v0)
    return np.column_stack((v0 + q0 * tx + (q2 * tz - q3 * ty), v1 + q0 * ty + (q3 * tx - q1 * tz),
                            v2 + q0 * tz + (q1 * ty - q2 * tx))).reshape(-1, 3)


def load_run(bag_path, namespace: str = DEFAULT_NAMESPACE) -> RunData:
    from ..bag.reader import BagReader
    rd = BagReader(bag_path)
    ns = namespace.rstrip("/")
    name = {k: f"{ns}/{k}" for k in (*REQUIRED, *OPTIONAL)}
    name["diagnostics"] = "/diagnostics"
    from ..topics import ALL_TOPICS
    want = {t.name.lstrip("/"): t.type for t in ALL_TOPICS}
    norm = lambda ty: ty.replace("/msg/", "/")  # noqa: E731
    wrong = {k: rd.topics[name[k]] for k in name
             if name[k] in rd.topics and norm(rd.topics[name[k]]) != norm(want[k])}
    bad_req = [k for k in REQUIRED if k in wrong]
    if bad_req:
        raise BagError(f"{bag_path}: " + "; ".join(f"topic {name[k]} has type {wrong[k] or '(none)'}, expected "
                                                   f"{want[k]}" for k in bad_req)
                       + "; this bag was not recorded from a vtolft loop (or uses another namespace)")
    present = {t for t in rd.topics if not any(t == name[k] for k in wrong)}
    missing = [k for k in REQUIRED if name[k] not in present]
    if missing:
        raise BagError(f"{bag_path}: bag lacks the topic(s) {', '.join(name[k] for k in missing)} needed for the "
                       f"tracking metrics (present: {', '.join(sorted(present)) or 'none'}); was it recorded "
                       f"from a vtolft loop with namespace {namespace}?")
    by_topic = {v: k for k, v in name.items() if v in present}
    bufs = {k: _Topic(_KINDS[k][2]) for k in by_topic.values() if _KINDS[k][2] is not None}
    faults, diags, diag_events = [], {}, []
    warnings = [f"{name[k]} has type {ty or '(none)'}, expected {want[k]}: ignored" for k, ty in wrong.items()]
    fast = {}        # topic -> True (layout parser verified), False (schema decoder)
    decoders = {}
    factory = None

    def generic(topic):
        nonlocal factory
        if topic not in decoders:
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory
            factory = factory or DecoderFactory()
            tname = rd.topics.get(topic, "")
            text = rd.schema_text.get(tname)
            dec = None
            if text is not None:
                try:
                    dec = factory.decoder_for("cdr", Schema(id=len(decoders) + 1, name=tname, encoding="ros2msg",
                                                            data=text.encode("utf-8")))
                except Exception as e:  # noqa: BLE001 - a schema mcap_ros2 cannot parse
                    warnings.append(f"{topic}: schema of {tname} cannot be parsed ({type(e).__name__}: {e})")
            decoders[topic] = dec
        return decoders[topic]

    def decode_generic(topic, key, data, log_ns):
        dec = generic(topic)
        if dec is None:
            raise BagError(f"bag {bag_path}: message on {topic!r} at log time {log_ns} ns has neither the expected "
                           f"layout nor a usable schema; the data or schema is corrupt")
        try:
            return _KINDS[key][1](dec(data))
        except wire.CdrError:
            raise
        except Exception as e:
            raise BagError(f"bag {bag_path}: message on {topic!r} at log time {log_ns} ns does not decode with its "
                           f"schema ({type(e).__name__}: {e}); the data or schema is corrupt") from e

    for topic, log_ns, sent_ns, data in rd.timed_messages(list(by_topic), raw=True):
        key = by_topic[topic]
        mode = fast.get(topic)
        try:
            if mode is None:          # first message of the topic: check the layout parser against the schema
                try:
                    got = _KINDS[key][0](data)
                except wire.CdrError as e:
                    got = e
                if generic(topic) is None:
                    fast[topic] = True
                    warnings.append(f"{topic}: no usable schema in the bag; fields read by the standard layout")
                    ref = got
                else:
                    try:
                        ref = decode_generic(topic, key, data, log_ns)
                    except wire.CdrError as e:
                        ref = e
                    if isinstance(ref, Exception) or isinstance(got, Exception):
                        ok = isinstance(ref, Exception) and getattr(got, "empty", False)
                    else:
                        ok = _same(got, ref)
                    fast[topic] = ok
                    if not ok:
                        warnings.append(f"{topic}: messages do not have the standard {rd.topics[topic]} layout; "
                                        "decoded with the bag's schema (slower)")
                if isinstance(ref, Exception):
                    if not getattr(ref, "empty", False):
                        raise BagError(f"bag {bag_path}: {topic!r} has no usable schema and an unexpected layout "
                                       f"({ref})")
                    raise ref
                s, vals = ref
            elif mode:
                try:
                    s, vals = _KINDS[key][0](data)
                except wire.CdrError as e:
                    if getattr(e, "empty", False):
                        raise
                    s, vals = decode_generic(topic, key, data, log_ns)
            else:
                s, vals = decode_generic(topic, key, data, log_ns)
        except wire.CdrError as e:   # a reference without a point: nothing to use
            b = bufs.get(key)
            if b is not None:
                b.skipped += 1
                b.skip_reason = str(e)
            continue
        if key == "diagnostics":
            for level, sname, message, kv in vals:
                if sname == _DIAG_NAME and "event" in kv:
                    try:
                        diag_events.append((kv["event"], int(kv["rotor"]) - 1, float(kv["t_confirmed"]),
                                            float(kv["t_start"]), float(kv["v"])))
                    except (KeyError, ValueError):
                        warnings.append(f"/diagnostics: a {_DIAG_NAME} event without its values skipped")
                    continue
                diags[sname] = kv | {"message": message}
            continue
        if key == "fault_active":
            faults.append((s * 1e-9, tuple(vals)))
            continue
        row = _flat(key, vals)
        b = bufs[key]
        if len(row) != b.width:
            b.skipped += 1
            b.skip_reason = f"{len(row)} values instead of {b.width}"
            continue
        b.stamps.append(s)
        b.sent.append(sent_ns)
        b.values.extend(row)
    for key, b in bufs.items():
        if b.skipped:
            warnings.append(f"{name[key]}: {b.skipped} message(s) skipped ({b.skip_reason})")

    empty = _Topic(1)
    tab = {k: b.table() for k, b in bufs.items()}
    # with sensors on, odometry is the measurement: the state series are the true state
    truth = "ground_truth/odometry" in tab and len(tab["ground_truth/odometry"][0]) > 0
    odom = tab["ground_truth/odometry"] if truth else tab["odometry"]
    meas = tab["odometry"] if truth else None
    ref = tab["reference"]

    def opt(key, width, stamps):
        return _lookup(tab[key], stamps, width) if key in tab else np.full((len(stamps), width), np.nan)  # noqa: F821 (tab is deleted only after the last call)

    def common(*tables):        # the stamps all the tables have (meas: None with sensors off)
        return functools.reduce(np.intersect1d, [tb[0] for tb in tables if tb is not None])

    pos_ns = common(ref, odom, meas)
    pos = {"t": pos_ns * 1e-9,
           "p": _lookup(odom, pos_ns, 3, slice(0, 3)),
           "v": _rotate(_lookup(odom, pos_ns, 4, slice(3, 7)), _lookup(odom, pos_ns, 3, slice(7, 10))),
           "p0": _lookup(ref, pos_ns, 3, slice(0, 3)), "p0d": _lookup(ref, pos_ns, 3, slice(3, 6)),
           "p0dd": _lookup(ref, pos_ns, 3, slice(6, 9)),
           "u_hat": opt("position_controller/estimate", 3, pos_ns)}
    if meas is not None:
        _add_meas(pos, meas, pos_ns)
    th = tab["rotor_thrust"]
    att_ns = common(th, odom, meas)
    att = {"t": att_ns * 1e-9,
           "p": _lookup(odom, att_ns, 3, slice(0, 3)),
           "q": _lookup(odom, att_ns, 4, slice(3, 7)),
           "w": _lookup(odom, att_ns, 3, slice(10, 13)),
           "q_c": opt("attitude_controller/q_c_filtered", 4, att_ns),
           "rotor_cmd": opt("rotor_thrust_cmd", 4, att_ns),
           "rotor_thrust": _lookup(th, att_ns, 4),
           "tau_hat": opt("attitude_controller/estimate", 3, att_ns),
           "dist_force": opt("disturbance/force", 3, att_ns),
           "dist_torque": opt("disturbance/torque", 3, att_ns)}
    if meas is not None:
        _add_meas(att, meas, att_ns)
    wst, wv = tab.get("wind_active", empty.table())
    att["wind_t"] = wst * 1e-9
    att["wind"] = wv.reshape(-1, 3).copy() if len(wst) else np.zeros((0, 3))
    diag = {}
    if "fault_estimate" in tab and len(tab["fault_estimate"][0]):
        dst, dv = tab["fault_estimate"]
        diag = {"t": dst * 1e-9, "v": dv[:, 0:4].copy(), "conf": dv[:, 4:8].copy()}
    del tab, odom, ref, th, bufs
    info = bag_info(Path(bag_path))
    # by stamp: the bag's log-time order is the recorder's receive order where it lagged the loop by > 1 s
    faults.sort(key=lambda f: f[0])
    # (ground_truth/odometry exists only when the controllers got a measured state)
    optional_missing = [name[k] for k in name if name[k] not in present and k not in REQUIRED
                        and k != "ground_truth/odometry"]
    return RunData(pos=pos, att=att, faults=faults, info=info, diagnostics=diags, topics_missing=optional_missing,
                   truncated=bool(getattr(rd, "truncated", False)), problems=list(getattr(rd, "problems", [])),
                   warnings=warnings, namespace=namespace, bag_path=str(bag_path),
                   diag=diag, diag_events=sorted(diag_events, key=lambda e: e[2]))


def _add_meas(series, meas, stamps):
    """The measured state (odometry when it is not the truth) at ``stamps``: p_meas, v_meas, q_meas, w_meas."""
    series["p_meas"] = _lookup(meas, stamps, 3, slice(0, 3))
    series["q_meas"] = _lookup(meas, stamps, 4, slice(3, 7))
    series["v_meas"] = _rotate(series["q_meas"], _lookup(meas, stamps, 3, slice(7, 10)))
    series["w_meas"] = _lookup(meas, stamps, 3, slice(10, 13))


def bag_info(path: Path) -> dict:
    """The run description the orchestrator / `vtolft sim --out` stored with the bag (if any)."""
    d = path if path.is_dir() else path.parent
    for cand in (d / "vtolft_run.json", d.parent / "run.json"):
        if cand.is_file():
            try:
                info = json.loads(cand.read_text())
            except (OSError, ValueError, RecursionError):
                continue
            if isinstance(info, dict):
                return info
    meta = d / "metadata.yaml"
    if meta.is_file():
        import yaml
        with suppress(Exception):  # noqa: BLE001 - RecursionError, bad types: no run description
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"].get("custom_data") or {}
            if "vtolft_run" in info:
                got = json.loads(info["vtolft_run"])
                if isinstance(got, dict):
                    return got
    return {}
