#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Reproduce the known defect of a recorder stopped early (README, "What happens when", the recorder is stopped).

Runs ``vtolft run hover --duration 15 --no-composed`` N times; each time the recorder is stopped (SIGSTOP) as
soon as the plant logs ``starting`` (or ``--delay`` s later) and continued 5 s later. Prints, per run, the exit
status, the bag's odometry / attitude_setpoint / rotor_thrust_cmd counts (complete: 4200 / 1800 / 3000) and the
bag state (and the run's last error lines if it failed); then how many runs lost messages. Measured 2026-12-22
with the recorder on shared memory: 2 of 8 with no delay, 0 of 8 with 0.5 s; later that day 1 of 8, then,
interleaved with runs on UDP under the same load, 2 of 22 (shared memory) against 0 of 22 (every process on UDP);
with the recorder alone on UDP (config/fastdds_recorder.xml, the default since) 0 of 10.

    .venv/bin/python scripts/repro_recorder_early_stop.py 8 [--delay 0.5] [--out /tmp/early]
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=int)
    ap.add_argument("--delay", type=float, default=0.0, help="s after the plant's start before the stop")
    ap.add_argument("--out", default="/tmp/vtolft-early-stop")
    a = ap.parse_args()
    root = Path(a.out)
    shutil.rmtree(root, ignore_errors=True)
    lost = 0
    for i in range(a.runs):
        out = root / str(i)
        proc = subprocess.Popen([sys.executable, "-m", "vtolft_ros.cli", "run", "hover", "--duration", "15", "--out",
                                 str(out), "--json", "--no-progress", "--no-report", "--no-composed"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        log = out / "logs" / "plant_simulator.log"
        while not (log.is_file() and "starting" in log.read_text(errors="replace")) and proc.poll() is None:
            time.sleep(0.002)
        time.sleep(a.delay)
        pids = subprocess.run(["pgrep", "-f", f"{out}/params/recorder.yaml"], capture_output=True, text=True)
        pid = int(pids.stdout.split()[0])
        os.kill(pid, signal.SIGSTOP)
        time.sleep(5.0)
        os.kill(pid, signal.SIGCONT)
        err = proc.communicate(timeout=240)[1]
        meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        c = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
        got = tuple(c.get(f"/vtol/{t}") for t in ("odometry", "attitude_setpoint", "rotor_thrust_cmd"))
        lost += got != (4200, 1800, 3000)
        state = json.loads((out / "bag" / "vtolft_run.json").read_text())["bag_state"]
        print(f"{i}: exit {proc.returncode}, odometry/attitude_setpoint/rotor_thrust_cmd {got}, bag {state[:60]}",
              flush=True)
        if proc.returncode:
            print("   " + "\n   ".join(err.strip().splitlines()[-6:]), flush=True)
    print(f"messages lost in {lost} of {a.runs} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
