# SPDX-License-Identifier: Apache-2.0
"""vtolft analyze / compare: metric definitions on synthetic signals, bag round trip, report, streaming."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from vtolft_ros.analysis import signals as S
from vtolft_ros.analysis.analyze import Options, analyze_run, default_report_dir
from vtolft_ros.analysis.rundata import RunData

PY = sys.executable
SIM_KEYS = ("scenario", "controller", "duration_s", "md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s", "crashed",
            "crash_reason", "end_reason", "per_axis", "mt_position_us", "mt_attitude_us")


def cli(*args, timeout=120):
    return subprocess.run([PY, "-m", "vtolft_ros.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


# ------------------------------------------------------------------------------ synthetic run data

def synthetic_run(t_end=40.0, err=None, faults=None, cmd=None, thrust=2.5, u_hat=None, dist_force=None,
                  info=None):
    """RunData with p0 = 0 and p = err(t) at 120 Hz; attitude ticks at 200 Hz."""
    tp = np.arange(int(round(t_end * 120))) / 120.0
    ta = np.arange(int(round(t_end * 200))) / 200.0
    e = err(tp) if err is not None else np.zeros((len(tp), 3))
    nan3 = np.full((len(ta), 3), np.nan)
    pos = {"t": tp, "p": e, "v": np.zeros_like(e), "p0": np.zeros_like(e), "p0d": np.zeros_like(e),
           "p0dd": np.zeros_like(e), "u_hat": u_hat(tp) if u_hat else np.full_like(e, np.nan)}
    att = {"t": ta, "p": np.zeros((len(ta), 3)), "q": np.tile([1.0, 0, 0, 0], (len(ta), 1)),
           "w": np.zeros((len(ta), 3)), "q_c": np.tile([1.0, 0, 0, 0], (len(ta), 1)),
           "rotor_cmd": cmd(ta) if cmd else np.full((len(ta), 4), thrust),
           "rotor_thrust": np.full((len(ta), 4), thrust), "tau_hat": np.zeros((len(ta), 3)),
           "dist_force": dist_force(ta) if dist_force else nan3, "dist_torque": np.zeros((len(ta), 3)),
           "wind_t": np.zeros(0), "wind": np.zeros((0, 3))}
    return RunData(pos=pos, att=att, faults=faults if faults is not None else [(0.0, (0.0,) * 4)],
                   info=info if info is not None else {"scenario": "synthetic", "controller": "proposed",
                                                       "steady_state_start": 10.0, "ct_threshold": 0.1,
                                                       "ct_hold": 1.0, "crashed": False, "end_reason": "completed"},
                   diagnostics={"vtolft/position_controller": {"compute_time_mean_us": "5.5"},
                                "vtolft/attitude_controller": {"compute_time_mean_us": "7.25"}},
                   bag_path="")


def test_sinusoidal_error_known_md_sd_rmse():
    a, c, w = 0.3, 0.06, 2 * math.pi / 5.0     # full periods over [10, 40)
    rd = synthetic_run(err=lambda t: np.column_stack((a * np.sin(w * t), a * np.cos(w * t), np.full_like(t, c))))
    r = analyze_run(rd, Options(f_max=5.4))
    assert r["md_m"] == pytest.approx(c / 3, abs=1e-9)
    assert r["sd_m"] == pytest.approx(math.sqrt((a * a + c * c) / 3 - c * c / 9), rel=1e-9)
    assert r["rmse_m"] == pytest.approx(math.hypot(a, c), rel=1e-12)
    assert r["max_error_m"] == pytest.approx(math.hypot(a, c), rel=1e-12)
    assert r["per_axis"]["x"]["mean_m"] == pytest.approx(0.0, abs=1e-12)
    assert r["per_axis"]["x"]["std_m"] == pytest.approx(a / math.sqrt(2), rel=1e-9)
    assert r["per_axis"]["y"]["max_abs_m"] == pytest.approx(a, rel=1e-12)
    assert r["ec_n"] == pytest.approx(10.0, rel=1e-12)          # 4 rotors x 2.5 N
    assert r["ct_s"] is None                                      # |e| = 0.306 m never below 0.1 m
    assert (r["mt_position_us"], r["mt_attitude_us"]) == (5.5, 7.25)
    assert r["partial"] is False and r["crashed"] is False


def step_fault_error(t, tau=1.0, base=0.02):
    """|e| = base before 20 s, ramps to base + 0.5 at 20.5 s, then decays with time constant tau."""
    ez = np.full_like(t, base)
    ramp = (t >= 20.0) & (t < 20.5)
    ez[ramp] += 0.5 * (t[ramp] - 20.0) / 0.5
    dec = t >= 20.5
    ez[dec] += 0.5 * np.exp(-(t[dec] - 20.5) / tau)
    return np.column_stack((np.zeros_like(t), np.zeros_like(t), ez))


def test_step_fault_peak_and_recovery_time():
    faults = [(0.0, (0.0,) * 4), (20.0, (0.3, 0.0, 0.0, 0.0))]
    rd = synthetic_run(err=step_fault_error, faults=faults)
    r = analyze_run(rd, Options(f_max=5.4))
    ph = r["fault_phases"]
    assert [p["onset_s"] for p in ph] == [0.0, 20.0] and ph[1]["fault"] == [0.3, 0, 0, 0] and ph[0]["nominal"]
    p1 = ph[1]
    assert p1["pre_fault_rmse_m"] == pytest.approx(0.02, rel=1e-12)
    assert p1["recovery_threshold_m"] == pytest.approx(0.1)          # max(1.5 x 0.02, 0.1 m floor)
    assert p1["peak_error_m"] == pytest.approx(0.52, abs=1e-9) and p1["peak_time_s"] == pytest.approx(20.5)
    expected = 0.5 + math.log(0.5 / 0.08)                             # 0.02 + 0.5 exp(-t) < 0.1
    assert p1["recovered"] and p1["recovery_time_s"] == pytest.approx(expected, abs=1 / 120 + 1e-9)
    # the factor wins when the floor is lower: threshold 1.5 x 0.02 = 0.03 m
    r2 = analyze_run(rd, Options(f_max=5.4, recovery_floor_m=0.001))
    p1 = r2["fault_phases"][1]
    assert p1["recovery_threshold_m"] == pytest.approx(0.03)
    assert p1["recovery_time_s"] == pytest.approx(0.5 + math.log(0.5 / 0.01), abs=1 / 120 + 1e-9)
    # a run that had no steady state before the fault (|e| of metres): the cap applies
    rd = synthetic_run(err=lambda t: step_fault_error(t, base=3.0), faults=faults)
    p1 = analyze_run(rd, Options(f_max=5.4))["fault_phases"][1]
    assert p1["pre_fault_rmse_m"] == pytest.approx(3.0) and p1["recovery_threshold_m"] == 1.0
    assert p1["recovered"] is False
    assert S.recovery_threshold(None) == 0.1 and S.recovery_threshold(0.5) == 0.75
    # a fault that never leaves the band: recovery 0; one that never comes back: not recovered
    rec = S.recovery([0, 1, 2, 3], [0.01, 0.05, 0.02, 0.01], 0.0, 0.1, 1.0)
    assert rec["recovery_time_s"] == 0.0 and rec["exceeded"] is False
    rec = S.recovery([0, 1, 2, 3], [0.01, 0.5, 0.4, 0.3], 0.0, 0.1, 1.0)
    assert rec["recovered"] is False and rec["recovery_time_s"] is None and rec["peak_error_m"] == 0.5


def test_saturation_fraction_synthetic_command():
    def cmd(t):
        c = np.full((len(t), 4), 2.5)
        c[t < 10.0, 0] = 5.4          # rotor 1 at f_max for 10 of 40 s
        c[(t >= 30.0), 1] = 0.0       # rotor 2 at 0 for the last 10 s
        c[(t >= 20.0) & (t < 24.0), 2] = 5.4 - 1e-9   # within the tolerance
        return c
    faults = [(0.0, (0.0,) * 4), (20.0, (0.0, 0.0, 0.2, 0.0))]
    r = analyze_run(synthetic_run(cmd=cmd, faults=faults), Options(f_max=5.4))
    sat = r["saturation"]["per_rotor"]
    assert sat[0] == {"low": 0.0, "high": 0.25, "total": 0.25}
    assert sat[1]["low"] == pytest.approx(0.25) and sat[1]["high"] == 0.0
    assert sat[2]["high"] == pytest.approx(0.1) and sat[3]["total"] == 0.0
    ph1 = r["fault_phases"][1]["saturation"]          # phase from 20 s to the end
    assert ph1[0]["total"] == 0.0 and ph1[1]["low"] == pytest.approx(0.5) and ph1[2]["high"] == pytest.approx(0.2)
    assert r["fault_phases"][0]["saturation"][0]["high"] == pytest.approx(0.5)
    assert S.saturation_fractions(np.full((3, 4), np.nan), 5.4) is None


def _smooth_signal(t):
    return (0.8 * np.sin(2 * math.pi * 0.31 * t + 0.4) + 0.5 * np.sin(2 * math.pi * 0.83 * t + 1.1)
            + 0.3 * np.sin(2 * math.pi * 1.7 * t + 2.0))


@pytest.mark.parametrize("delay", [0.0, 0.05, 0.137, 0.4])
def test_estimator_lag_recovered_from_delayed_copy(delay):
    t = np.arange(0, 40, 1 / 200)
    lag, corr = S.xcorr_lag(_smooth_signal(t - delay), _smooth_signal(t), 1 / 200, 2.0)
    assert lag == pytest.approx(delay, abs=1 / 200)
    assert corr > 0.95
    # a leading estimate gives a negative lag
    lag, _ = S.xcorr_lag(_smooth_signal(t + delay), _smooth_signal(t), 1 / 200, 2.0)
    assert lag == pytest.approx(-delay, abs=1 / 200)


def test_estimator_quality_through_analysis():
    """u_hat at 120 Hz = truth (at 200 Hz) delayed by 0.1 s: lag 0.1 s, RMSE of the difference."""
    d = 0.1
    rd = synthetic_run(u_hat=lambda t: np.column_stack([_smooth_signal(t - d)] * 3),
                       dist_force=lambda t: np.column_stack([_smooth_signal(t)] * 3))
    r = analyze_run(rd, Options(f_max=5.4))
    est = r["estimator"]["position"]
    tt = rd.pos["t"][rd.pos["t"] >= 10.0]
    want = float(np.sqrt(np.mean((_smooth_signal(tt - d) - _smooth_signal(tt)) ** 2)))
    for ax in "xyz":
        assert est["axes"][ax]["lag_s"] == pytest.approx(d, abs=1 / 120)
        assert est["axes"][ax]["rmse"] == pytest.approx(want, rel=2e-3)   # truth linearly interpolated
    assert est["t_start_s"] == pytest.approx(10.0)
    # constant truth: no lag, but RMSE still there
    q = S.estimate_quality(rd.att["t"], np.ones((len(rd.att["t"]), 3)), rd.att["t"],
                           np.zeros((len(rd.att["t"]), 3)), 10.0)
    assert q["axes"]["x"]["lag_s"] is None and q["axes"]["x"]["rmse"] == pytest.approx(1.0)


def test_which_is_better_lines():
    from vtolft_ros.analysis.compare import better_lines
    base = {"md_m": 0.01, "sd_m": 0.02, "ct_s": 5.0, "ec_n": 10.3, "rmse_m": 0.03, "max_error_m": 0.1,
            "mt_position_us": 5.0, "mt_attitude_us": 8.0, "crashed": False}
    rows = [base | {"label": "proposed"},
            base | {"label": "pid", "md_m": -0.005, "sd_m": 0.0644, "ct_s": None, "ec_n": 9.9, "rmse_m": 0.1}]
    b = better_lines(rows)
    assert b["sd_m"]["ranking"] == ["proposed", "pid"] and "68.9 % lower" in b["sd_m"]["line"]
    assert b["md_m"]["ranking"] == ["pid", "proposed"]           # |MD| 0.005 < 0.01
    assert b["ct_s"]["ranking"] == ["proposed", "pid"] and "never" in b["ct_s"]["line"]
    assert b["ec_n"]["ranking"] == ["pid", "proposed"]           # lower EC is better
    assert b["max_error_m"]["line"].startswith("**max**: equal")
    crashed = [rows[0] | {"label": "a", "sd_m": 0.001, "crashed": True}, rows[0] | {"label": "b"}]
    assert better_lines(crashed)["sd_m"]["ranking"] == ["b", "a"]


def test_default_report_dir(tmp_path):
    (tmp_path / "runA" / "bag").mkdir(parents=True)
    (tmp_path / "runA" / "summary.json").write_text("{}")
    assert default_report_dir(tmp_path / "runA" / "bag") == (tmp_path / "runA" / "report").resolve()
    (tmp_path / "x" / "bag").mkdir(parents=True)
    assert default_report_dir(tmp_path / "x" / "bag") == tmp_path / "x" / "bag_report"
    assert default_report_dir(tmp_path / "y.mcap") == tmp_path / "y_report"


# ------------------------------------------------------------------------------ a real bag (vtolft sim)

@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    r = cli("sim", "case3-ex1", "--json", "--out", d / "bag")
    assert r.returncode == 0, r.stderr
    return d / "bag", json.loads(r.stdout)


@pytest.fixture(scope="module")
def analyzed(sim_bag):
    bag, _ = sim_bag
    out = bag.parent / "rep"
    r = cli("analyze", bag, "--json", "--out", out)
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.strip().splitlines()) == 1          # ONE JSON object
    return json.loads(r.stdout), out


def _close(a, b, tol):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= tol
    return a == b


def test_analyze_equals_what_sim_printed(sim_bag, analyzed):
    _, printed = sim_bag
    res, _ = analyzed
    for k in SIM_KEYS:
        assert k in res
        if k in ("mt_position_us", "mt_attitude_us"):
            # the sim bag's /diagnostics carry MT with 3 decimals ("%.3f"), so only to 5e-4 us
            assert res[k] == pytest.approx(printed[k], abs=5e-4 + 1e-12), k
        else:
            assert _close(res[k], printed[k], 1e-9), (k, res[k], printed[k])
    for k in ("fault_phases", "estimator", "partial", "warnings", "bag", "real_time_factor"):
        assert k in res
    assert res["partial"] is False and res["warnings"] == []
    assert [(p["onset_s"], p["fault"]) for p in res["fault_phases"]] == [
        (0.0, [0, 0, 0, 0]), (10.0, [0, 0, 0.1, 0.15]), (20.0, [0.35, 0, 0, 0])]
    assert res["settings"]["f_max_n"] == 5.4
    for loop in ("position", "attitude"):
        axes = res["estimator"][loop]["axes"]
        assert set(axes) == {"x", "y", "z"} and all(a["rmse"] >= 0 for a in axes.values())
    # the proposed estimator tracks: well below the truth's own RMS
    assert all(a["rmse"] < 0.3 * a["truth_rms"] for a in res["estimator"]["attitude"]["axes"].values())


def test_report_contents(analyzed):
    res, out = analyzed
    md = (out / "report.md").read_text()
    for head in ("## Metrics", "## Fault phases", "## Rotor saturation", "## Estimators", "## Figures",
                 "## Definitions", "case3-ex1 / proposed", "Recovery threshold", "max(1.5 x pre-fault RMSE"):
        assert head in md, head
    for png in ("trajectory.png", "position.png", "error.png", "attitude.png", "estimates.png", "rotors.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000, png
        assert f"]({png})" in md
    assert json.loads((out / "analysis.json").read_text())["md_m"] == res["md_m"]
    assert res["report"] == str(out / "report.md")


def test_write_report_api(sim_bag, tmp_path):
    from vtolft_ros.analysis import write_report
    bag, _ = sim_bag
    md = write_report(bag, tmp_path / "r", figures=False)
    assert md == tmp_path / "r" / "report.md" and "## Fault phases" in md.read_text()


def test_fast_decoder_matches_schema_decoder(sim_bag, monkeypatch):
    """The CDR layout parser gives what the schema decoder gives; a topic it gets wrong falls back."""
    from vtolft_ros.analysis import rundata
    from vtolft_ros.bag.reader import BagReader
    bag, _ = sim_bag
    rd = BagReader(bag)
    for key, (fast, generic, _w) in rundata._KINDS.items():
        topic = "/diagnostics" if key == "diagnostics" else f"/vtol/{key}"
        if topic not in rd.topics:
            continue
        raw = rd.messages([topic], raw=True)
        dec = rd.messages([topic])
        for _ in range(3):
            try:
                (_, _, data), (_, _, msg) = next(raw), next(dec)
            except StopIteration:
                break
            assert rundata._same(fast(data), generic(msg)), topic
    # break the odometry parser: the first-message check notices and the schema decoder takes over
    good = rundata.load_run(bag)
    bad = rundata._KINDS["odometry"]
    monkeypatch.setitem(rundata._KINDS, "odometry",
                        (lambda d: (lambda s, v: (s, ((9.0, 9.0, 9.0),) + v[1:]))(*bad[0](d)), bad[1], bad[2]))
    slow = rundata.load_run(bag)
    assert any("decoded with the bag's schema" in w for w in slow.warnings)
    for part in ("pos", "att"):
        for k, v in getattr(good, part).items():
            assert np.array_equal(v, getattr(slow, part)[k], equal_nan=True), (part, k)


def test_compare_cli(sim_bag, tmp_path):
    bag, printed = sim_bag
    mcap = next(bag.glob("*.mcap"))
    r = cli("compare", bag, mcap, "--out", tmp_path / "cmp", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert len(res["runs"]) == 2 and res["runs"][0]["label"] != res["runs"][1]["label"]
    assert res["runs"][0]["sd_m"] == pytest.approx(printed["sd_m"], abs=1e-9)
    assert res["better"]["sd_m"]["line"].startswith("**SD**: equal")
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "| Strategy | MD, m | SD, m | CT, s | EC, N | RMSE, m | max, m |" in md
    assert (tmp_path / "cmp" / "compare_error.png").read_bytes()[:4] == b"\x89PNG"
    r = cli("compare", bag, mcap)
    assert r.returncode == 0 and r.stdout.startswith("| Strategy |") and "Which is better" in r.stdout


# ------------------------------------------------------------------------------ streaming / memory

LONG_BAG = r'''
import struct, sys
from rclpy.serialization import serialize_message
from vtolft_ros.nodes import convert as C
from vtolft_ros.bag.writer import BagWriter
out, dur = sys.argv[1], float(sys.argv[2])
tmpl = {
 "/vtol/odometry": ("nav_msgs/msg/Odometry",
                    C.odometry(0, (0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))),
 "/vtol/reference": ("trajectory_msgs/msg/MultiDOFJointTrajectory",
                     C.reference(0, ((0.5, 0.0, 1.01), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))),
 "/vtol/rotor_thrust": ("sensor_msgs/msg/JointState", C.joint_state(0, effort=(2.5, 2.5, 2.5, 2.5))),
 "/vtol/rotor_thrust_cmd": ("sensor_msgs/msg/JointState", C.joint_state(0, effort=(2.5, 2.5, 2.5, 2.5))),
}
tmpl = {k: (ty, bytearray(serialize_message(m))) for k, (ty, m) in tmpl.items()}
with BagWriter(out) as w:
    for t, (ty, _) in tmpl.items():
        w.add_topic(t, ty)
    def put(topic, ns):
        b = tmpl[topic][1]
        struct.pack_into("<iI", b, 4, ns // 1_000_000_000, ns % 1_000_000_000)
        w.write(topic, bytes(b), ns)
    for k in range(int(round(dur * 600))):      # 600 Hz plant: position every 5th, attitude every 3rd step
        pos, att = k % 5 == 0, k % 3 == 0
        if pos or att:
            ns = k * 1_000_000_000 // 600
            put("/vtol/odometry", ns)
            if pos:
                put("/vtol/reference", ns)
            if att:
                put("/vtol/rotor_thrust", ns)
                put("/vtol/rotor_thrust_cmd", ns)
'''

MEASURE = r'''
import json, resource, sys
import numpy, mcap_ros2.decoder, vtolft_ros.bag.reader, vtolft_ros.core.simulation
from vtolft_ros.analysis.analyze import analyze_bag, Options
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
res, rd = analyze_bag(sys.argv[1], Options(f_max=5.4))
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"base_mb": base / 1024, "peak_mb": peak / 1024, "n_pos": len(rd.pos["t"]),
                  "n_att": len(rd.att["t"]), "rmse": res["rmse_m"], "ec": res["ec_n"]}))
'''


@pytest.mark.slow
def test_ten_minute_bag_memory_bounded(tmp_path):
    """A 10-minute bag (480 k messages, ~190 MB) is analysed with a bounded memory increase.

    Keeping every message (or even the old per-stamp dicts of tuples) costs ~300 MB here; the
    streaming loader with flat buffers needs ~90 MB, the bound is 200 MB."""
    bag = tmp_path / "long"
    r = subprocess.run([PY, "-c", LONG_BAG, str(bag), "600"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([PY, "-c", MEASURE, str(bag)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["n_pos"] == 72000 and m["n_att"] == 120000
    assert m["rmse"] == pytest.approx(0.01, abs=1e-12) and m["ec"] == pytest.approx(10.0)
    assert m["peak_mb"] - m["base_mb"] < 200, m
