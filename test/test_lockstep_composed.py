# SPDX-License-Identifier: Apache-2.0
"""Lockstep `vtolft run` composes the three nodes in one process by default (issue 16): the bag and
the results are the same, message for message, as with one process per node (``--no-composed``)."""

import json
import struct
import subprocess
import sys
from collections import defaultdict

import pytest

from vtolft_ros.bag.reader import BagReader

PY = sys.executable
pytestmark = pytest.mark.slow

#: topics whose content depends on wall time or process layout (compute times, log lines, the graph)
NONDETERMINISTIC = {"/diagnostics", "/rosout", "/parameter_events"}


def _run(out, *args):
    r = subprocess.run([PY, "-m", "vtolft_ros.cli", "run", "case1", "--duration", "10.5", "--out", str(out), "--json",
                        "--no-progress", "--no-report", *args], capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _stamp(data):
    return struct.unpack_from("<iI", data, 4)    # little-endian CDR: the header stamp first


def _by_stamp(msgs):
    return sorted((d for _t, d in msgs), key=lambda d: (_stamp(d), d))


def _by_topic(bag):
    msgs = defaultdict(list)
    for topic, log_ns, data in BagReader(bag).messages(raw=True):
        if topic not in NONDETERMINISTIC:
            msgs[topic].append((log_ns, bytes(data)))
    return msgs


def test_composed_default_gives_the_same_bag_and_results_as_one_process_per_node(tmp_path):
    """case1 over 10.5 s: the first fault (t = 10 s) is inside the run."""
    composed = _run(tmp_path / "default")
    procs = _run(tmp_path / "procs", "--no-composed")
    assert composed["composed"] is True and procs["composed"] is False
    assert (tmp_path / "default" / "logs" / "loop.log").is_file()
    assert (tmp_path / "procs" / "logs" / "plant_simulator.log").is_file()
    for key in ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s", "duration_s", "end_reason", "crashed"):
        assert composed[key] == procs[key], key
    a, b = _by_topic(tmp_path / "default" / "bag"), _by_topic(tmp_path / "procs" / "bag")
    assert set(a) == set(b)
    assert len(a["/vtol/odometry"]) == 2940 and len(a["/vtol/fault"]) >= 1
    for topic in a:
        if topic == "/clock":
            # the plant repeats /clock when it waits at an input barrier: whether it had to wait depends on
            # timing, the times it published do not
            assert sorted({d for _t, d in a[topic]}) == sorted({d for _t, d in b[topic]})
            continue
        if topic == "/vtol/fault":     # no header: in the order played
            assert [d for _t, d in a[topic]] == [d for _t, d in b[topic]], topic
            continue
        # every message's bytes are identical, stamp for stamp. (Log times are the stamps while the recorder
        # lags the loop by less than 1 s, else its receive times: under load they may differ, and the
        # reader's log-time order with them; the analysis reads the stamps.)
        assert _by_stamp(a[topic]) == _by_stamp(b[topic]), topic
