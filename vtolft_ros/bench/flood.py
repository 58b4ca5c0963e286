# SPDX-License-Identifier: Apache-2.0
"""Test publisher for the recorder benchmark: N messages at increasing aggregate rates.

``python -m vtolft_ros.bench.flood --prefix /bench --step RATE:COUNT [--step ...]``: step i publishes COUNT
messages at RATE msg/s round-robin on ``PREFIX/s<i>/<kind>`` (the loop's four message types and QoS), so
the bag's per-topic counts give each step's loss. It starts once the recorder subscribed to every topic,
pauses 0.5 s between steps, and writes to ``--result`` (and logs ``FLOOD_END {json}``) per step the target
and achieved rates, the messages published and the publish errors.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import suppress

KINDS = (("odometry", "nav_msgs/msg/Odometry"), ("vector", "geometry_msgs/msg/Vector3Stamped"),
         ("quaternion", "geometry_msgs/msg/QuaternionStamped"), ("joint", "sensor_msgs/msg/JointState"))


def topics(prefix: str, n_steps: int):
    """[(topic, type)] of every step, in step order."""
    return [(f"{prefix}/s{i}/{k}", ty) for i in range(n_steps) for k, ty in KINDS]


def _messages(C, t_ns):
    x = (0.1, 0.2, 1.0, 0.3, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.01, 0.02, 0.03)
    return [C.odometry(t_ns, x), C.vector3_stamped(t_ns, (1.0, 2.0, 3.0), C.WORLD),
            C.quaternion_stamped(t_ns, (1.0, 0.0, 0.0, 0.0)), C.joint_state(t_ns, effort=(4.0, 4.0, 4.0, 4.0))]


def _write(path, out: dict):
    print("FLOOD_END " + json.dumps(out), flush=True)     # the log, for people
    if path:
        from ..bag.writer import atomic_write_text
        atomic_write_text(path, json.dumps(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vtolft_ros.bench.flood")
    ap.add_argument("--prefix", default="/bench")
    ap.add_argument("--step", action="append", required=True, help="RATE:COUNT (repeatable, in order)")
    ap.add_argument("--timeout", type=float, default=30.0, help="s to wait for the recorder to subscribe")
    ap.add_argument("--result", help="JSON file to write the result to")
    a = ap.parse_args(argv)
    steps = [(float(r), int(c)) for r, c in (s.split(":") for s in a.step)]

    import rclpy
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from ..nodes import convert as C
    from ..nodes.common import LOOP_QOS
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_flood", enable_rosout=False, start_parameter_services=False)
    classes = (Odometry, Vector3Stamped, QuaternionStamped, JointState)
    pubs = [[node.create_publisher(cls, f"{a.prefix}/s{i}/{k}", LOOP_QOS) for cls, (k, _t) in zip(classes, KINDS)]
            for i in range(len(steps))]
    out = {"steps": []}
    try:
        end = time.monotonic() + a.timeout
        while not all(p.get_subscription_count() >= 1 for ps in pubs for p in ps):
            if time.monotonic() > end:
                out["error"] = "the recorder did not subscribe to every topic"
                _write(a.result, out)
                return 3
            time.sleep(0.05)
        time.sleep(0.3)
        for i, (rate, count) in enumerate(steps):
            msgs, ps = _messages(C, 0), pubs[i]
            errors = sent = 0
            t0 = time.perf_counter()
            while sent < count:
                due = min(count, int((time.perf_counter() - t0) * rate) + 1)
                while sent < due:
                    j = sent % 4
                    m = msgs[j]
                    m.header.stamp.sec, m.header.stamp.nanosec = sent // 1000, (sent % 1000) * 1000
                    try:
                        ps[j].publish(m)
                    except Exception:
                        errors += 1
                    sent += 1
                d = t0 + sent / rate - time.perf_counter()      # until the next message is due
                if sent < count and d > 0.0002:
                    time.sleep(d)
            wall = time.perf_counter() - t0
            out["steps"].append({"rate_target": rate, "published": sent, "errors": errors, "wall_s": wall,
                                 "rate_achieved": sent / wall if wall > 0 else None})
            time.sleep(0.5)
        _write(a.result, out)
        return 0
    finally:
        node.destroy_node()
        with suppress(Exception):
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
