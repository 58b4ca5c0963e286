# SPDX-License-Identifier: Apache-2.0
"""SIGINT while the realtime loop runs: every process exits cleanly (no traceback, no warning storm).

The plant's realtime loop runs in a thread of its own; before the fix, SIGINT ended the executor
and destroyed the node while that thread kept publishing (``InvalidHandle: cannot use Destroyable
because destruction was requested`` from ``realtime_loop -> begin_tick -> flush_outputs ->
pub.publish``), and during the drain it cut thrust for lack of commands ("no valid
rotor_thrust_cmd ... thrust cut"). `ros2 launch` (test_ros2_cli.py) signals every node the same way.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

#: what must never appear in a node's log
BAD = re.compile(r"Traceback|InvalidHandle|Exception in thread|RCLError|Segmentation")
#: what must not happen after the SIGINT (before it, a loaded machine may delay a controller: that is
#: the realtime failsafe working, not the shutdown)
BAD_AFTER_SIGINT = re.compile(r"thrust cut|no valid|no fresh|failsafe")
_STAMP = re.compile(r"^\[\w+\] \[(\d+\.\d+)\]")


def _lines_after(body: str, t_wall: float) -> list:
    out = []
    for line in body.splitlines():
        m = _STAMP.match(line)
        if m and float(m.group(1)) >= t_wall:
            out.append(line)
    return out


def _wait_for(path: Path, needle: str, timeout: float, proc) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.is_file() and needle in path.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


# the three-process case is also checked, with the real ros2 CLI, by test_ros2_cli.py (its live run
# ends with a SIGINT) and under ros2 launch
@pytest.mark.parametrize("composed", [True], ids=["composed"])
def test_sigint_during_a_realtime_run_stops_every_node_cleanly(tmp_path, composed):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "vtolft_ros.cli", "run", "hover", "--mode", "realtime", "--out", str(out),
           "--no-report", "--no-progress"] + (["--composed"] if composed else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    plant_log = out / "logs" / ("loop.log" if composed else "plant_simulator.log")
    try:
        assert _wait_for(plant_log, "starting", 60, proc), proc.communicate(timeout=30)[0]
        time.sleep(1.5)          # the realtime thread is publishing now
        t_sigint = time.time()
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, text
    assert "interrupted (SIGINT)" in text
    assert "(complete)" in text, text
    logs = sorted((out / "logs").glob("*.log"))
    assert logs
    for log in logs:
        body = log.read_text(errors="replace")
        assert not BAD.search(body), f"{log.name}:\n{body[-3000:]}"
        late = [ln for ln in _lines_after(body, t_sigint) if BAD_AFTER_SIGINT.search(ln)]
        assert not late, f"{log.name} after the SIGINT: {late}"
    assert (out / "bag" / "metadata.yaml").is_file()
