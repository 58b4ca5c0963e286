# SPDX-License-Identifier: Apache-2.0
"""Per-message CPU cost of the loop's message types, without DDS, on the nodes' paths beside rclpy's.

The nodes publish :mod:`vtolft_ros.wire` bytes and read their critical-path inputs with the fast readers
of :mod:`vtolft_ros.nodes.common` (``/clock``: rclpy deserialization, every node's time source); the rclpy
path is a :mod:`vtolft_ros.nodes.convert` message, ``serialize_message`` and ``deserialize_message``.
``loop_ms_per_sim_s`` adds the nodes' path up at the lockstep loop's message rates.
"""

from __future__ import annotations

import numpy as np

from .compute import time_steps

# messages per simulated second in the lockstep loop (120 Hz position, 200 Hz attitude, 600 Hz plant,
# /clock at 40 Hz) and how many subscribers read each (the recorder takes raw bytes and parses
# nothing; /clock: the three nodes' time sources and the orchestrator)
RATES = {
    "odometry": (280, 2), "clock": (40, 4), "attitude_setpoint": (120, 1), "thrust_setpoint": (120, 1),
    "reference": (120, 0), "position_estimate": (120, 0), "wind_active": (120, 0), "rotor_thrust_cmd": (200, 1),
    "rotor_thrust": (200, 0), "attitude_estimate": (200, 0), "q_c_filtered": (200, 0), "disturbance_force": (200, 0),
    "disturbance_torque": (200, 0),
}
CRITICAL = ("odometry", "attitude_setpoint", "thrust_setpoint", "rotor_thrust_cmd")


def _builders():
    """name -> (wire encoder, convert builder), both taking a stamp in ns."""
    from rosgraph_msgs.msg import Clock
    from .. import wire as O
    from ..nodes import convert as C
    x = (0.1, 0.2, 1.0, 0.3, -0.1, 0.05, 0.99, 0.01, 0.02, 0.1, 0.01, 0.02, 0.03)
    ref = ((0.5, 0.0, 1.0), (0.0, 0.25, 0.0), (-0.125, 0.0, 0.0))
    q = (0.99, 0.01, 0.02, 0.1)
    r = (4.0, 4.1, 4.2, 4.3)

    def v3(frame):
        return (lambda t: O.vector3_stamped(t, (1.0, 2.0, 3.0), frame),
                lambda t: C.vector3_stamped(t, (1.0, 2.0, 3.0), frame))
    return {
        "odometry": (lambda t: O.odometry(t, x), lambda t: C.odometry(t, x)),
        "clock": (O.clock, lambda t: Clock(clock=C.stamp(t))),
        "attitude_setpoint": (lambda t: O.quaternion_stamped(t, q), lambda t: C.quaternion_stamped(t, q)),
        "thrust_setpoint": v3(C.BODY),
        "reference": (lambda t: O.reference(t, ref), lambda t: C.reference(t, ref)),
        "position_estimate": v3(C.WORLD),
        "wind_active": v3(C.WORLD),
        "rotor_thrust_cmd": (lambda t: O.joint_state(t, effort=r), lambda t: C.joint_state(t, effort=r)),
        "rotor_thrust": (lambda t: O.joint_state(t, effort=r), lambda t: C.joint_state(t, effort=r)),
        "attitude_estimate": v3(C.BODY),
        "q_c_filtered": (lambda t: O.quaternion_stamped(t, q), lambda t: C.quaternion_stamped(t, q)),
        "disturbance_force": v3(C.WORLD),
        "disturbance_torque": v3(C.BODY),
    }


def _reader(name, cls):
    """The nodes' reader of a subscribed message (None: nobody in the loop parses it)."""
    from rclpy.serialization import deserialize_message
    from ..nodes.common import FAST_READERS, fast_odometry
    if name == "odometry":
        return fast_odometry
    if name == "clock":
        return lambda data: deserialize_message(data, cls)
    if name in ("attitude_setpoint", "thrust_setpoint", "rotor_thrust_cmd"):
        return FAST_READERS[f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"]
    return None


def _median_us(fn, n):
    ts = []
    time_steps(fn, [(i,) for i in range(n)], ts)
    return float(np.median(ts)) * 1e-3


def bench_messages(quick: bool) -> dict:
    from rclpy.serialization import deserialize_message, serialize_message
    n = 500 if quick else 3000
    out = {"per_message_us": {}, "notes": [
        "build_us: the nodes' vtolft_ros.wire encoder (bytes, published as they are); read_us: the "
        "subscribers' reader (fast CDR reader; /clock: rclpy deserialization); rclpy_*: a vtolft_ros.nodes.convert "
        "message object with rclpy.serialization, for comparison; loop_ms_per_sim_s: rate x (build + readers x read)"]}
    total = generic = 0.0
    for name, (fast, slow) in _builders().items():
        msg = slow(0)
        cls = type(msg)
        data = fast(0)
        b = _median_us(lambda i: fast(i * 1000), n)
        gb = _median_us(lambda i: serialize_message(slow(i * 1000)), n)
        gd = _median_us(lambda i: deserialize_message(data, cls), n)
        reader = _reader(name, cls)
        rd = _median_us(lambda i: reader(data), n) if reader is not None else 0.0
        rate, subs = RATES[name]
        ms = rate * (b + subs * rd) * 1e-3
        total += ms
        generic += rate * (gb + subs * gd) * 1e-3
        out["per_message_us"][name] = {"type": f"{cls.__module__.split('.')[0]}/{cls.__name__}", "bytes": len(data),
                                       "build_us": b, "read_us": rd, "rclpy_build_serialize_us": gb,
                                       "rclpy_deserialize_us": gd, "per_sim_s": rate, "reading_subscribers": subs,
                                       "loop_ms_per_sim_s": ms}
    out["loop_ms_per_sim_s"] = total
    out["rclpy_loop_ms_per_sim_s"] = generic
    out["messages_per_sim_s"] = sum(r for r, _ in RATES.values())
    out["critical_path_messages_per_sim_s"] = sum(RATES[k][0] for k in CRITICAL)
    return out
