# SPDX-License-Identifier: Apache-2.0
"""A run's summary (the dict ``vtolft sim``, ``vtolft run`` and ``vtolft analyze`` print): its JSON-safe
form, its text for the terminal and the exit status it maps to. Plain Python (no ROS, no numpy).
"""

from __future__ import annotations

import json
import math
import sys

from .errors import EXIT_CRASHED


def na(x, fmt="{:.4f}", unit="") -> str:
    """``fmt.format(x) + unit``, or "n/a" for None (a table's or a summary's figure)."""
    return "n/a" if x is None else fmt.format(x) + unit


def vec(v) -> str:
    """A fault (or any) vector as ``[0, 0.3, 0, 0]``."""
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def json_safe(obj):
    """JSON-safe: non-finite floats become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    return [json_safe(v) for v in obj] if isinstance(obj, (list, tuple)) else obj


def print_summary(summary: dict, as_json: bool, stream=None):
    stream = stream or sys.stdout
    if as_json:
        stream.write(json.dumps(json_safe(summary)) + "\n")
        return
    f = lambda v, unit="", fmt="{:.4f}": na(v, fmt, unit)
    lines = [
        f"scenario     {summary['scenario']}   controller {summary['controller']}",
        f"duration     {f(summary['duration_s'], ' s', '{:.2f}')}   end: {summary.get('end_reason', '')}",
        f"MD / SD      {f(summary['md_m'], ' m')} / {f(summary['sd_m'], ' m')}   (pooled signed error components, "
        f"t >= steady-state start)",
        f"RMSE / max   {f(summary['rmse_m'], ' m')} / {f(summary['max_error_m'], ' m')}   (of |p - p0|)",
        f"CT           {f(summary['ct_s'], ' s', '{:.2f}')}   EC {f(summary['ec_n'], ' N', '{:.3f}')}   "
        f"crashed: {summary['crashed']}",
    ]
    if summary.get("mt_position_us") is not None:
        lines.append(f"MT           position {f(summary['mt_position_us'], ' us', '{:.1f}')}, attitude "
                     f"{f(summary.get('mt_attitude_us'), ' us', '{:.1f}')}")
    if summary.get("sensors") or summary.get("model_error", "none") != "none":
        lines.append(f"realism      sensors: {summary.get('sensors') or 'off (true state)'}; controller model "
                     f"error: {summary.get('model_error', 'none')}")
    if summary.get("real_time_factor"):
        lines.append(f"speed        {summary['real_time_factor']:.1f}x real time")
    if summary.get("bag"):
        lines.append(f"bag          {summary['bag']}")
    stream.write("\n".join(lines) + "\n")


def realism_summary(sc) -> dict:
    """The summary lines about the measured state and the controllers' model error."""
    return {"sensors": sc.sensors.describe() if sc.sensors is not None else None,
            "model_error": sc.describe_model_error()}


def crash_exit(summary: dict) -> int:
    """0, or EXIT_CRASHED (3) with a line on stderr if the vehicle crashed or left the envelope."""
    if summary.get("crashed"):
        print(f"vtolft: the vehicle crashed ({summary.get('crash_reason') or summary.get('end_reason')}) at "
              f"t = {summary.get('duration_s')} s: exit {EXIT_CRASHED}", file=sys.stderr, flush=True)
        return EXIT_CRASHED
    return 0
