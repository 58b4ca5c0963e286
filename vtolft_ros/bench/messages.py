"""Per-message CPU cost of the loop's message types, without DDS: build (the nodes' converters),
serialize (Python -> CDR, what ``publish`` does first) and deserialize (CDR -> Python, what a
subscription does before the callback), and what that adds up to per simulated second at the
lockstep loop's message rates.
"""

from __future__ import annotations

import time

import numpy as np

# messages per simulated second in the lockstep loop (120 Hz position, 200 Hz attitude, 600 Hz plant)
# and how many subscribers deserialize each (the recorder takes raw bytes; /clock: the three nodes'
# time sources and the orchestrator)
RATES = {
    "odometry": (280, 2), "clock": (120, 4), "attitude_setpoint": (120, 1), "thrust_setpoint": (120, 1),
    "reference": (120, 0), "position_estimate": (120, 0), "wind_active": (120, 0), "rotor_thrust_cmd": (200, 1),
    "rotor_thrust": (200, 0), "attitude_estimate": (200, 0), "q_c_filtered": (200, 0), "disturbance_force": (200, 0),
    "disturbance_torque": (200, 0),
}


def _builders():
    from rosgraph_msgs.msg import Clock
    from ..nodes import convert as C
    x = (0.1, 0.2, 1.0, 0.3, -0.1, 0.05, 0.99, 0.01, 0.02, 0.1, 0.01, 0.02, 0.03)
    ref = ((0.5, 0.0, 1.0), (0.0, 0.25, 0.0), (-0.125, 0.0, 0.0))
    v3 = lambda frame: (lambda t: C.vector3_stamped(t, (1.0, 2.0, 3.0), frame))
    return {
        "odometry": lambda t: C.odometry(t, x),
        "clock": lambda t: Clock(clock=C.stamp(t)),
        "attitude_setpoint": lambda t: C.quaternion_stamped(t, (0.99, 0.01, 0.02, 0.1)),
        "thrust_setpoint": v3(C.BODY),
        "reference": lambda t: C.reference(t, ref),
        "position_estimate": v3(C.WORLD),
        "wind_active": v3(C.WORLD),
        "rotor_thrust_cmd": lambda t: C.joint_state(t, effort=(4.0, 4.1, 4.2, 4.3)),
        "rotor_thrust": lambda t: C.joint_state(t, effort=(4.0, 4.1, 4.2, 4.3)),
        "attitude_estimate": v3(C.BODY),
        "q_c_filtered": lambda t: C.quaternion_stamped(t, (0.99, 0.01, 0.02, 0.1)),
        "disturbance_force": v3(C.WORLD),
        "disturbance_torque": v3(C.BODY),
    }


def _median_us(fn, n):
    pc = time.perf_counter_ns
    ts = []
    for i in range(n):
        c0 = pc()
        fn(i)
        ts.append(pc() - c0)
    return float(np.median(ts)) * 1e-3


def bench_messages(quick: bool) -> dict:
    from rclpy.serialization import deserialize_message, serialize_message
    n = 500 if quick else 3000
    out = {"per_message_us": {}, "notes": [
        "build: the nodes' vtolft_ros.nodes.convert builder; serialize/deserialize: rclpy.serialization "
        "(the same conversions publish and a subscription do, without DDS); loop_ms_per_sim_s: "
        "rate x (build + serialize + subscribers x deserialize)"]}
    total = 0.0
    for name, build in _builders().items():
        cls = type(build(0))
        data = serialize_message(build(0))
        b = _median_us(lambda i: build(i * 1000), n)
        s_msg = build(0)
        s = _median_us(lambda i: serialize_message(s_msg), n)
        d = _median_us(lambda i: deserialize_message(data, cls), n)
        rate, subs = RATES[name]
        ms = rate * (b + s + subs * d) * 1e-3
        total += ms
        out["per_message_us"][name] = {"type": f"{cls.__module__.split('.')[0]}/{cls.__name__}", "bytes": len(data),
                                       "build_us": b, "serialize_us": s, "deserialize_us": d, "per_sim_s": rate,
                                       "deserializing_subscribers": subs, "loop_ms_per_sim_s": ms}
    out["loop_ms_per_sim_s"] = total
    out["messages_per_sim_s"] = sum(r for r, _ in RATES.values())
    crit = ("odometry", "attitude_setpoint", "thrust_setpoint", "rotor_thrust_cmd")
    out["critical_path_messages_per_sim_s"] = sum(RATES[k][0] for k in crit)
    return out
