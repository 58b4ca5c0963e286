# SPDX-License-Identifier: Apache-2.0
"""Property-based fuzzing (hypothesis): message handlers, config loaders, the bag reader.

* handlers: the nodes' callbacks, called directly on real node instances (rclpy initialised, own
  Context, publishers replaced by recorders) with generated messages: NaN/Inf/huge floats, wrong
  lengths, bad stamps. No exception may escape, no value in force may become non-finite and
  nothing non-finite may be published.
* loaders: mutated scenario dicts, random YAML texts, mutated parameter sets: only ConfigError.
* bag reader: random bytes, and a real bag truncated and corrupted at random: only BagError.

Each test runs ``VTOLFT_FUZZ_EXAMPLES`` examples (default 500, a few seconds each; no example database is
written). For a deeper search run e.g. ``VTOLFT_FUZZ_EXAMPLES=20000 .venv/bin/python -m pytest test/test_fuzz.py``;
what a search finds goes into a regression test (test_scenario_loader_regressions_found_by_fuzzing).
"""

from __future__ import annotations

import copy
import math
import os
import struct
from pathlib import Path

import pytest
import yaml
from builtin_interfaces.msg import Time
from geometry_msgs.msg import QuaternionStamped, Transform, Twist, Vector3Stamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from vtolft_ros.bag.reader import BagReader
from vtolft_ros.core import params as P
from vtolft_ros.core.scenario import load_scenario, scenario_from_dict
from vtolft_ros.errors import BagError, ConfigError
from nodekit import FakePub, ctx, make  # noqa: F401  (ctx is a fixture)
from vtolft_ros.nodes import guard as G
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.plant_simulator import PlantSimulatorNode
from vtolft_ros.nodes.position_controller import PositionControllerNode

FUZZ = settings(max_examples=int(os.environ.get("VTOLFT_FUZZ_EXAMPLES", "500")), deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.filter_too_much, HealthCheck.data_too_large])
NAN, INF = math.nan, math.inf

# ------------------------------------------------------------------------------------------------
# strategies

SPECIAL = st.sampled_from([0.0, -0.0, 1.0, -1.0, NAN, INF, -INF, 1e308, -1e308, 5e-324, 1e4, 1e4 + 1, 0.5, 0.999999,
                           1.0000001])
FLOAT = st.one_of(st.floats(-3.0, 3.0), st.floats(allow_nan=True, allow_infinity=True), SPECIAL)
UNIT_Q = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda q: sum(x * x for x in q) > 1e-3).map(lambda q: tuple(x / math.sqrt(sum(y * y for y in q)) for x in q))
QUAT = st.one_of(UNIT_Q, st.tuples(FLOAT, FLOAT, FLOAT, FLOAT),
                 UNIT_Q.map(lambda q: tuple(x * 1.0004 for x in q)))   # renormalised
V3 = st.tuples(FLOAT, FLOAT, FLOAT)


def stamp_strategy(tick_hz):
    ticks = st.integers(0, 100_000).map(lambda k: int(round(k * 1e9 / tick_hz)))
    return st.one_of(ticks, st.integers(0, 2**31 * 10**9 - 1),
                     st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 2**32 - 1)))


def to_time(s):
    if isinstance(s, tuple):
        return Time(sec=s[0], nanosec=s[1])
    return Time(sec=s // 1_000_000_000, nanosec=s % 1_000_000_000)


def make_odom(s, p, v, q, w):
    m = Odometry()
    m.header.stamp = to_time(s)
    pp = m.pose.pose.position
    pp.x, pp.y, pp.z = p
    o = m.pose.pose.orientation
    o.w, o.x, o.y, o.z = q
    tl = m.twist.twist.linear
    tl.x, tl.y, tl.z = v
    ta = m.twist.twist.angular
    ta.x, ta.y, ta.z = w
    return m


def small_v3():
    return st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))


def odom_strategy(tick_hz):
    return st.builds(make_odom, stamp_strategy(tick_hz), st.one_of(small_v3(), V3), st.one_of(small_v3(), V3), QUAT,
                     st.one_of(small_v3(), V3))


def make_qs(s, q):
    m = QuaternionStamped()
    m.header.stamp = to_time(s)
    m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z = q
    return m


def make_v3s(s, v):
    m = Vector3Stamped()
    m.header.stamp = to_time(s)
    m.vector.x, m.vector.y, m.vector.z = v
    return m


def make_ref(s, npts, ntr, vel, acc):
    m = MultiDOFJointTrajectory()
    m.header.stamp = to_time(s)
    pts = []
    for _ in range(npts):
        pt = MultiDOFJointTrajectoryPoint()
        trs = []
        for p in ntr:
            tr = Transform()
            tr.translation.x, tr.translation.y, tr.translation.z = p
            trs.append(tr)
        pt.transforms = trs
        if vel is not None:
            tw = Twist()
            tw.linear.x, tw.linear.y, tw.linear.z = vel
            pt.velocities = [tw]
        if acc is not None:
            ac = Twist()
            ac.linear.x, ac.linear.y, ac.linear.z = acc
            pt.accelerations = [ac]
        pts.append(pt)
    m.points = pts
    return m


LIST = st.lists(st.one_of(st.floats(0.0, 6.0), FLOAT), max_size=7)

# ------------------------------------------------------------------------------------------------
# node fixtures and checks




def finite(*vals) -> bool:
    out = True
    for v in vals:
        if isinstance(v, (tuple, list)):
            out = out and finite(*v)
        elif isinstance(v, float):
            out = out and math.isfinite(v)
    return out


def published_floats(msg):
    if isinstance(msg, QuaternionStamped):
        q = msg.quaternion
        return [q.w, q.x, q.y, q.z]
    if isinstance(msg, Vector3Stamped):
        return [msg.vector.x, msg.vector.y, msg.vector.z]
    if isinstance(msg, JointState):
        return list(msg.effort) + list(msg.position)
    if isinstance(msg, MultiDOFJointTrajectory):
        out = []
        for pt in msg.points:
            out += [c for tr in pt.transforms for c in (tr.translation.x, tr.translation.y, tr.translation.z)]
            out += [c for tw in list(pt.velocities) + list(pt.accelerations) for c in (tw.linear.x, tw.linear.y,
                                                                                         tw.linear.z)]
        return out
    if isinstance(msg, Odometry):
        pp, o, tl, ta = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear, msg.twist.twist.angular
        return [pp.x, pp.y, pp.z, o.w, o.x, o.y, o.z, tl.x, tl.y, tl.z, ta.x, ta.y, ta.z]
    return []


def check_and_clear_pubs(node):
    for name, pub in vars(node).items():
        if isinstance(pub, FakePub):
            for m in pub.msgs:
                vals = published_floats(m)
                assert all(math.isfinite(x) for x in vals), (name, vals)
            pub.msgs.clear()


@pytest.fixture(scope="module")
def pos_node(ctx):
    n = make(PositionControllerNode, ctx)
    yield n
    n.destroy_node()


@pytest.fixture(scope="module")
def att_node(ctx):
    n = make(AttitudeControllerNode, ctx)
    yield n
    n.destroy_node()


# ------------------------------------------------------------------------------------------------
# handlers

@FUZZ
@given(msgs=st.lists(odom_strategy(120), min_size=1, max_size=3))
def test_fuzz_position_odometry(pos_node, msgs):
    n = pos_node
    n.state = None
    for m in msgs:
        n.on_odometry(m)
        if n.state is not None:
            s, p, v, q, w = n.state
            assert finite(p, v, q, w) and all(abs(x) <= G.POS_LIMIT for x in p)
    check_and_clear_pubs(n)


@FUZZ
@given(msgs=st.lists(st.builds(make_ref, stamp_strategy(120), st.integers(0, 2),
                               st.lists(st.one_of(small_v3(), V3), max_size=2),
                               st.none() | st.one_of(small_v3(), V3), st.none() | st.one_of(small_v3(), V3)),
                     min_size=1, max_size=3),
       tick=st.integers(0, 1000))
def test_fuzz_position_reference_in(pos_node, msgs, tick):
    n = pos_node
    n.ext_ref, n.ext_ref_stamp, n.state = None, -1, None
    for m in msgs:
        n.on_reference(m)
        if n.ext_ref is not None:
            p0, v0, a0 = n.ext_ref
            assert finite(p0, v0, a0) and all(abs(a) < n.params.vehicle.gravity for a in a0)
    n.on_odometry(make_odom(int(round(tick * 1e9 / 120)), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                            (0.0, 0.0, 0.0)))
    check_and_clear_pubs(n)
    n.ext_ref, n.ext_ref_stamp = None, -1


ATT_EVENT = st.one_of(
    st.tuples(st.just("att"), st.builds(make_qs, stamp_strategy(120), QUAT)),
    st.tuples(st.just("thr"), st.builds(make_v3s, stamp_strategy(120),
                                        st.one_of(st.tuples(st.just(0.0), st.just(0.0), st.floats(0, 30)), V3))),
    st.tuples(st.just("odom"), odom_strategy(200)))


@FUZZ
@given(events=st.lists(ATT_EVENT, min_size=1, max_size=6))
def test_fuzz_attitude_setpoints_and_odometry(att_node, events):
    n = att_node
    n.setpoint, n.pending, n.state = None, None, None
    n.sp_q.clear()
    n.sp_t.clear()
    for kind, m in events:
        {"att": n.on_att_sp, "thr": n.on_thr_sp, "odom": n.on_odometry}[kind](m)
        if n.setpoint is not None:
            _s, q, t = n.setpoint
            assert finite(q, t) and abs(math.sqrt(sum(x * x for x in q)) - 1.0) < 1e-6 and t >= 0.0
        if n.state is not None:
            assert finite(n.state[1:])
        assert all(finite(v) for v in n.sp_q.values()) and all(finite(v) for v in n.sp_t.values())
    check_and_clear_pubs(n)


@pytest.fixture(scope="module")
def plant_holder(ctx):
    holder = {"node": None}

    def fresh():
        if holder["node"] is not None:
            holder["node"].destroy_node()
        n = make(PlantSimulatorNode, ctx)
        n.started = True
        n.run_ticks()      # tick 0: odometry out, now waiting for the rotor command
        holder["node"] = n
        return n
    holder["fresh"] = fresh
    fresh()
    yield holder
    holder["node"].destroy_node()


@FUZZ
@given(data=st.data())
def test_fuzz_plant_inputs(plant_holder, data, capsys):
    n = plant_holder["node"]
    if n.finished:
        n = plant_holder["fresh"]()
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(st.sampled_from(["cmd", "cmd", "fault", "wind"]))
        if kind == "cmd":
            now = int(round(n.k * 1e9 * n.dt))
            s = data.draw(st.one_of(st.just(now), st.just(now), stamp_strategy(200)))
            m = JointState()
            m.header.stamp = to_time(s)
            m.effort = data.draw(st.one_of(st.lists(st.floats(0.0, 5.4), min_size=4, max_size=4), LIST))
            n.on_cmd(m)
        elif kind == "fault":
            vals = data.draw(st.one_of(st.lists(st.floats(0.0, 0.99), min_size=4, max_size=4), LIST))
            n.on_fault(Float64MultiArray(data=vals))
        else:
            n.on_wind(data.draw(st.builds(make_v3s, stamp_strategy(120), st.one_of(small_v3(), V3))))
        if n.cmd is not None:
            assert finite(n.cmd[1]) and all(0.0 <= f <= 2 * n.f_max for f in n.cmd[1])
        for f in (n.pending_fault, n.fault):
            if f is not None:
                assert all(0.0 <= v < 1.0 for v in f)
        if n.pending_wind is not None:
            assert finite(n.pending_wind) and all(abs(w) <= 50.0 for w in n.pending_wind)
        assert finite(tuple(n.plant.state)) and finite(n.rotor_cmd)
    check_and_clear_pubs(n)
    capsys.readouterr()   # a crash of the fuzzed vehicle prints its VTOLFT_END line


# ------------------------------------------------------------------------------------------------
# loaders

YAML_SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(), FLOAT,
                        st.text(max_size=12), st.sampled_from(["circle", "hover", "figure_eight", "paper-sim",
                                                              "proposed", "pid", "1e400", "nan", ".inf"]))
YAML_VALUE = st.recursive(YAML_SCALAR, lambda c: st.lists(c, max_size=5) | st.dictionaries(
    st.one_of(st.text(max_size=10), st.integers(-3, 3), st.sampled_from(["t", "value", "ramp", "type", "k1", "seed"])),
    c, max_size=4), max_leaves=10)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


BASE_SCENARIOS = {}


@pytest.fixture
def cached_presets(monkeypatch):
    """The scenario loader reads its preset file on every call; the fuzzed part is the scenario."""
    import functools

    import vtolft_ros.core.scenario as S
    monkeypatch.setattr(S, "load_preset", functools.lru_cache(maxsize=None)(S.load_preset))


def base_scenario(name):
    if name not in BASE_SCENARIOS:
        d = yaml.safe_load(Path(load_scenario(name).source).read_text())
        d.setdefault("wind", {"schedule": [{"t": 1.0, "value": [1.0, 0.0, 0.0], "ramp": 0.5}],
                              "turbulence": {"sigma": [0.1, 0.1, 0.1], "seed": 3}})
        d.setdefault("params", {"position": {"alpha_p": 0.3}, "attitude": {"k4": 0.3}})
        BASE_SCENARIOS[name] = d
    return BASE_SCENARIOS[name]


def mutate(base, data, n):
    d = copy.deepcopy(base)
    for _ in range(n):
        paths = list(_paths(d))
        path = data.draw(st.sampled_from(paths))
        action = data.draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if not path:
            if action == "add":
                d[data.draw(st.one_of(st.text(max_size=10), st.sampled_from(["durration", "fault", "metric"])))] = \
                    data.draw(YAML_VALUE)
            continue
        parent = d
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        if action == "delete" and isinstance(parent, dict):
            del parent[key]
        elif action == "add" and isinstance(parent[key], dict):
            parent[key][data.draw(st.text(max_size=8))] = data.draw(YAML_VALUE)
        else:
            parent[key] = data.draw(YAML_VALUE)
    return d


@FUZZ
@given(data=st.data())
def test_fuzz_scenario_dicts(cached_presets, data):
    base = base_scenario(data.draw(st.sampled_from(["case1", "hover"])))
    d = mutate(base, data, data.draw(st.integers(1, 3)))
    try:
        sc = scenario_from_dict(d, where="fuzz.yaml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.yaml") or "preset" in str(exc) or "unknown preset" in str(exc), str(exc)
        return
    # accepted: everything in force is finite and usable
    assert math.isfinite(sc.duration) and sc.duration > 0
    assert all(finite(v) for v in P.flatten(sc.params).values())
    traj = sc.trajectory()
    for t in (0.0, sc.duration / 2, sc.duration):
        assert finite(traj(t))
    # (checked before expanding the ramps: an unbounded ramp once made this test eat 24 GB)
    from vtolft_ros.core.scenario import MAX_RAMP_EVENTS
    entries = sc.fault_schedule.entries + sc.wind_schedule.entries
    assert sum(math.ceil(r / sc.fault_schedule.ramp_step) for _t, _v, r in entries) <= MAX_RAMP_EVENTS
    for _t, v in sc.fault_events():
        assert all(0.0 <= x < 1.0 for x in v)
    for _t, v in sc.wind_events():
        assert finite(v)


def test_scenario_loader_regressions_found_by_fuzzing(tmp_path):
    """Inputs that once escaped as other exceptions or exhausted memory: now one ConfigError each."""
    base = base_scenario("case1")
    bad = []
    d = copy.deepcopy(base)
    d["faults"][0]["ramp"] = 1e9                  # ramp expanded into 2e10 events
    bad.append((d, "ramp"))
    d = copy.deepcopy(base)
    d["trajectory"]["radius"] = float("nan")      # a NaN reference
    bad.append((d, "trajectory.radius"))
    d = copy.deepcopy(base)
    d["trajectory"]["omega"] = 1e200              # p0'' overflows
    bad.append((d, "trajectory.omega"))
    d = copy.deepcopy(base)
    d["wind"]["turbulence"]["seed"] = -1          # numpy would raise later
    bad.append((d, "seed"))
    d = copy.deepcopy(base)
    d["faults"] = [{1: 2, "t": 1}]                # mixed key types (sorted() TypeError)
    bad.append((d, "faults[0]"))
    d = copy.deepcopy(base)
    d["params"] = {"position": 5}                 # not a mapping
    bad.append((d, "params.position"))
    d = copy.deepcopy(base)
    d["trajectory"]["type"] = ["circle"]          # unhashable
    bad.append((d, "trajectory"))
    for d, key in bad:
        with pytest.raises(ConfigError) as ei:
            scenario_from_dict(d, where="reg.yaml")
        assert str(ei.value).startswith("reg.yaml") and key in str(ei.value), str(ei.value)
    f = tmp_path / "alias.yaml"
    f.write_text("name: x\nduration: 5\ntrajectory: &t {type: hover, center: *t}\n")
    with pytest.raises(ConfigError):
        load_scenario(str(f))
    # a denormal inertia passed the (0, 1000] range and made the stability check raise LinAlgError
    rep = P.check_conditions(P.replace(P.Params(), vehicle={"inertia": [5e-324, 0.0064, 0.0128]}), 0.0)
    assert not rep.ok and any("attitude loop axis x" in v for v in rep.violations)
    f.write_text("/**:\n  ros__parameters:\n    1: 2\n")
    with pytest.raises(ConfigError) as ei:
        P.load_params(f)
    assert str(f) in str(ei.value)


TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=200)


@FUZZ
@given(data=st.data())
def test_fuzz_yaml_files_for_scenarios_and_params(cached_presets, tmp_path, data):
    kind = data.draw(st.sampled_from(["text", "dump", "dump-cut", "ros"]))
    if kind == "text":
        text = data.draw(TEXT)
    elif kind == "ros":
        text = yaml.safe_dump({data.draw(st.sampled_from(["/**", "node", "/node"])): {
            data.draw(st.sampled_from(["ros__parameters", "ros_parameters"])): data.draw(YAML_VALUE)}})
    else:
        text = yaml.safe_dump(mutate(base_scenario("case1"), data, 1))
        if kind == "dump-cut":
            text = text[:data.draw(st.integers(0, len(text)))]
    f = tmp_path / "fuzz.yaml"
    f.write_text(text)
    if kind != "ros":
        try:
            load_scenario(str(f))
        except ConfigError as exc:
            assert str(f) in str(exc), str(exc)
    if kind in ("ros", "text"):
        try:
            P.load_params(f)
        except ConfigError as exc:
            assert str(f) in str(exc), str(exc)


PARAM_VALUE = st.one_of(FLOAT, st.integers(-5, 10**4), st.booleans(), st.none(), st.text(max_size=5),
                        st.lists(FLOAT, max_size=4))


@FUZZ
@given(data=st.data())
def test_fuzz_params_dicts_and_conditions(data):
    flat = P.flatten(P.Params())
    nested = P.unflatten(flat)
    for _ in range(data.draw(st.integers(1, 4))):
        key = data.draw(st.sampled_from(sorted(flat) + ["position.k11", "vehicle", "nogroup.x"]))
        g, _, name = key.partition(".")
        if name:
            nested.setdefault(g, {})
            if isinstance(nested[g], dict):
                nested[g][name] = data.draw(PARAM_VALUE)
        else:
            nested[g] = data.draw(PARAM_VALUE)
    try:
        params = P.params_from_dict(nested, where="fuzz")
    except ConfigError:
        return
    assert all(finite(v) for v in P.flatten(params).values())
    rep = P.check_conditions(params, data.draw(st.floats(0.0, 20.0)), data.draw(st.sampled_from(P.CONTROLLERS)))
    assert isinstance(rep.violations, list)


# ------------------------------------------------------------------------------------------------
# bag reader

@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """A real bag written by the package's writer: a few sim ticks of loop messages, many small chunks."""
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401  (type used via convert)

    from bagkit import MessageBagWriter
    from vtolft_ros.core.scenario import load_scenario as ls
    from vtolft_ros.core.simulation import simulate
    from vtolft_ros.nodes import convert as C

    res = simulate(ls("case1"), duration=0.06)
    out = tmp_path_factory.mktemp("fuzzbag") / "bag"
    with MessageBagWriter(out, chunk_size=1000) as w:
        pos = res.pos
        for i, t in enumerate(pos["t"]):
            ns = C.to_ns(t)
            x = (*pos["p"][i], *pos["v"][i], *pos["q"][i], *pos["w"][i])
            w.write_message("/vtol/odometry", C.odometry(ns, x), ns)
            w.write_message("/vtol/reference", C.reference(ns, (tuple(pos["p0"][i]), tuple(pos["p0d"][i]),
                                                                 tuple(pos["p0dd"][i]))), ns)
            w.write_message("/vtol/rotor_thrust", C.joint_state(ns, effort=(1.0, 2.0, 3.0, 4.0)), ns)
            if i % 3 == 0:
                w.write_message("/diagnostics", C.diagnostics(ns, "vtolft/x", 1, "warn", {"a": 1}), ns)
    mcap = next(out.glob("*.mcap"))
    data = mcap.read_bytes()
    r, n = read_all(mcap)
    k = len(res.pos["t"])
    assert n == 3 * k + len(range(0, k, 3)) and len(r.topics) == 4 and not r.truncated and len(data) < 60_000
    return data


def read_all(path):
    r = BagReader(path)
    n = 0
    for _topic, _t, msg in r.messages():
        assert msg is not None
        n += 1
    return r, n


@FUZZ
@given(blob=st.one_of(st.binary(max_size=600), st.binary(max_size=600).map(lambda b: b"\x89MCAP0\r\n" + b),
                      st.binary(max_size=600).map(lambda b: b"\x89MCAP0\r\n\x01" + struct.pack("<Q", 8) + b)))
def test_fuzz_bag_reader_random_bytes(tmp_path, blob):
    f = tmp_path / "x.mcap"
    f.write_bytes(blob)
    try:
        read_all(f)
    except BagError:
        pass


@FUZZ
@given(data=st.data())
def test_fuzz_bag_reader_truncated_and_corrupted_real_bag(tmp_path, small_bag, data):
    b = bytearray(small_bag)
    mode = data.draw(st.sampled_from(["truncate", "corrupt", "both", "part"]))
    if mode in ("truncate", "both", "part"):
        b = b[:data.draw(st.integers(0, len(b)))]
    if mode in ("corrupt", "both"):
        for _ in range(data.draw(st.integers(1, 4))):
            if b:
                i = data.draw(st.integers(0, len(b) - 1))
                b[i] ^= data.draw(st.integers(1, 255))
    f = tmp_path / ("bag_0.mcap.part" if mode == "part" else "bag_0.mcap")
    f.write_bytes(bytes(b))
    try:
        r, n = read_all(f)
    except BagError:
        return
    if mode in ("truncate", "part") and len(b) < len(small_bag) - 8:   # (only the magic cut: footer intact)
        assert r.truncated
    assert n == r.message_count


def test_bag_reader_regressions_found_by_fuzzing(tmp_path, small_bag):
    """Every one-bit flip in the summary's Statistics and chunk index records (one such flip, in a per-channel
    count, made the reader report 27 messages and yield 26, without calling the bag truncated) reads the bag
    with counts equal to the messages it yields, or raises BagError: the summary is trusted only where the
    message indexes account for every channel's count."""
    from mcap.opcode import Opcode
    footer = len(small_bag) - 8 - 29           # the footer record (opcode, length, 20-byte body) before the magic
    pos = struct.unpack_from("<Q", small_bag, footer + 9)[0]      # summary_start
    spans = []
    while pos < footer:
        op, length = struct.unpack_from("<BQ", small_bag, pos)
        if op in (Opcode.STATISTICS, Opcode.CHUNK_INDEX) and not any(o == op for o, _ in spans):
            spans.append((op, range(pos + 9, pos + 9 + length)))
        pos += 9 + length
    assert {op for op, _ in spans} == {Opcode.STATISTICS, Opcode.CHUNK_INDEX}
    f = tmp_path / "bag_0.mcap"
    for _op, span in spans:
        for i in span:
            for bit in (0x01, 0x80):
                b = bytearray(small_bag)
                b[i] ^= bit
                f.write_bytes(bytes(b))
                try:
                    r, n = read_all(f)
                except BagError:
                    continue
                assert n == r.message_count, (i, bit, n, r.message_count)
