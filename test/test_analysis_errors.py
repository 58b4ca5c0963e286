# SPDX-License-Identifier: Apache-2.0
"""Bad input to vtolft analyze / compare: a one-line error (exit 2) or a clearly marked partial analysis."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PY = sys.executable
NS = "/vtol"


def cli(*args):
    return subprocess.run([PY, "-m", "vtolft_ros.cli", *map(str, args)], capture_output=True, text=True, timeout=120)


def assert_one_line_error(r, *fragments):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vtolft: error: "), r.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def assert_partial(r):
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    out = r.stdout.strip().splitlines()
    assert len(out) == 1
    res = json.loads(out[0])
    assert res["partial"] is True
    return res


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A short in-process run (both faults of case3-ex1, past the steady-state start) as a bag."""
    from vtolft_ros.bag.sim_bag import write_sim_bag
    from vtolft_ros.core.scenario import load_scenario
    from vtolft_ros.core.simulation import simulate
    sc = load_scenario("case3-ex1")
    res = simulate(sc, duration=22.0)
    return write_sim_bag(res, sc, tmp_path_factory.mktemp("errs") / "bag")


def copy_bag(src: Path, dst: Path, drop: set, rename: dict | None = None) -> Path:
    """The bag ``src`` without the topics ``drop`` (raw copy, same stamps), with its vtolft_run.json;
    ``rename``: {old topic: new topic} (keeps the old topic's type)."""
    from vtolft_ros.bag.reader import BagReader
    from vtolft_ros.bag.writer import BagWriter
    r = BagReader(src)
    rename = rename or {}
    keep = [t for t in r.topics if t not in drop]
    with BagWriter(dst) as w:
        for t in keep:
            w.add_topic(rename.get(t, t), r.topics[t])
        for topic, ts, data in r.messages(keep, raw=True):
            w.write(rename.get(topic, topic), data, ts)
    shutil.copy(src / "vtolft_run.json", dst / "vtolft_run.json")
    return dst


def test_nonexistent_path(tmp_path):
    assert_one_line_error(cli("analyze", tmp_path / "nope"), "does not exist")


def test_directory_that_is_not_a_bag(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("hello")
    assert_one_line_error(cli("analyze", tmp_path / "d", "--json"), "is not a bag")


def test_text_file_named_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("this is not a bag\n")
    assert_one_line_error(cli("analyze", p), "not an MCAP file")
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert_one_line_error(cli("analyze", tmp_path / "empty.mcap"), "empty")


def test_truncated_bag_is_partial(bag, tmp_path):
    t = tmp_path / "trunc"
    t.mkdir()
    for f in ("metadata.yaml", "vtolft_run.json"):
        shutil.copy(bag / f, t / f)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    (t / mcap.name).write_bytes(data[: len(data) * 3 // 4])   # cut in the middle of a chunk
    res = assert_partial(cli("analyze", t, "--json", "--no-report"))
    assert any(w.startswith("truncated") for w in res["warnings"])
    assert res["data"]["truncated"] and 11.0 < res["data"]["t_end_s"] < 21.0
    assert res["md_m"] is not None and res["ec_n"] > 0            # the recovered part is analysed
    # a bare .mcap.part (a killed writer), no run description beside it
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(data[: len(data) // 2])
    res = assert_partial(cli("analyze", part, "--json", "--no-report"))
    assert any("truncated" in w for w in res["warnings"]) and any("no run description" in w for w in res["warnings"])
    # the report says so at the top
    from vtolft_ros.analysis import write_report
    md = write_report(t, tmp_path / "rep", figures=False).read_text()
    assert "Partial analysis" in md and "truncated" in md.split("## Metrics")[0]


def test_truncated_before_any_data(bag, tmp_path):
    p = tmp_path / "head.mcap"
    p.write_bytes(next(bag.glob("*.mcap")).read_bytes()[:200])
    assert_one_line_error(cli("analyze", p), "truncated")


def test_missing_optional_topics(bag, tmp_path):
    b = copy_bag(bag, tmp_path / "noest", {f"{NS}/position_controller/estimate", f"{NS}/attitude_controller/estimate",
                                          f"{NS}/rotor_thrust_cmd"})
    res = assert_partial(cli("analyze", b, "--json", "--no-report"))
    full = json.loads(cli("analyze", bag, "--json", "--no-report").stdout)
    for k in ("md_m", "sd_m", "rmse_m", "max_error_m", "ct_s", "ec_n"):
        assert res[k] == full[k], k                              # metrics unaffected
    for loop in ("position", "attitude"):
        sec = res["estimator"][loop]
        assert sec["missing"] == [f"{NS}/{loop}_controller/estimate"] and "not computed" in sec["note"]
    assert res["saturation"]["per_rotor"] is None
    assert any("rotor_thrust_cmd" in w for w in res["warnings"])


def test_missing_required_topics(bag, tmp_path):
    b = copy_bag(bag, tmp_path / "noref", {f"{NS}/reference"})
    assert_one_line_error(cli("analyze", b), f"{NS}/reference")
    b = copy_bag(bag, tmp_path / "noodom", {f"{NS}/reference", f"{NS}/odometry"})
    line = assert_one_line_error(cli("analyze", b, "--json"), f"{NS}/odometry", f"{NS}/reference")
    assert "namespace" in line
    # a foreign bag whose odometry topic has another type
    b = copy_bag(bag, tmp_path / "wrongtype", {f"{NS}/odometry"}, {f"{NS}/wind_active": f"{NS}/odometry"})
    assert_one_line_error(cli("analyze", b), f"{NS}/odometry has type geometry_msgs/msg/Vector3Stamped")
    # the wrong namespace names what it looked for
    assert_one_line_error(cli("analyze", bag, "--namespace", "/other"), "/other/odometry")


def test_bad_options_and_output(bag, tmp_path):
    assert_one_line_error(cli("analyze", bag, "--ct-threshold", "-1"), "--ct-threshold")
    f = tmp_path / "file"
    f.write_text("x")
    assert_one_line_error(cli("analyze", bag, "--out", f / "sub"), "cannot write the report")


def test_compare_errors(bag, tmp_path):
    assert_one_line_error(cli("compare", bag), "at least two bags")
    assert_one_line_error(cli("compare", bag, tmp_path / "missing"), str(tmp_path / "missing"))
