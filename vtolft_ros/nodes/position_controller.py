"""position_controller node: the paper's position loop at 120 Hz (eqs. 11-15, 17).

Subscribes: ``odometry`` (nav_msgs/Odometry), ``reference_in`` (MultiDOFJointTrajectory, optional
external reference; the built-in trajectory of the scenario is used until one arrives).
Publishes: ``attitude_setpoint`` (QuaternionStamped q_c) and ``thrust_setpoint`` (Vector3Stamped,
[0, 0, T0] N) with the same stamp, ``reference`` (the reference used), ``position_controller/estimate``
(u_u^, m/s^2, world), ``/diagnostics``.

lockstep mode: computes on each odometry message whose stamp is a multiple of the loop period
(the plant publishes one per tick). realtime mode: a 120 Hz timer on the (sim-time) clock, using
the latest odometry.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.controllers import make_position_controller
from ..core.trajectory import make_trajectory
from . import convert as C
from .common import LOOP_QOS, StepTimer, VtolftNode, run_node


def is_tick(t_ns: int, rate_hz: float) -> bool:
    """True if the stamp falls on a tick of a loop at ``rate_hz`` (within 1 us)."""
    x = t_ns * 1e-9 * rate_hz
    return abs(x - round(x)) * 1e9 / rate_hz < 1000.0


class PositionControllerNode(VtolftNode):
    def __init__(self):
        super().__init__("position_controller")
        self.rate = self.params.position.rate_hz
        self.traj = make_trajectory(self.scenario.trajectory_spec)
        self.ctrl = make_position_controller(self.controller_name, self.params)
        self.ext_ref = None
        self.last_odom = None
        self.timer_stats = StepTimer()
        self.next_diag_ns = 0
        self.pub_att = self.create_publisher(QuaternionStamped, "attitude_setpoint", LOOP_QOS)
        self.pub_thr = self.create_publisher(Vector3Stamped, "thrust_setpoint", LOOP_QOS)
        self.pub_ref = self.create_publisher(MultiDOFJointTrajectory, "reference", LOOP_QOS)
        self.pub_est = self.create_publisher(Vector3Stamped, "position_controller/estimate", LOOP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", LOOP_QOS)
        self.create_subscription(MultiDOFJointTrajectory, "reference_in", self.on_reference, LOOP_QOS)
        self.when_outputs_matched([(self.pub_att, 1), (self.pub_thr, 1), (self.pub_ref, 0), (self.pub_est, 0),
                                   (self.pub_diag, 0)], self._start)

    def _start(self):
        self.create_subscription(Odometry, "odometry", self.on_odometry, LOOP_QOS)
        if self.mode == "realtime":
            self.create_loop_timer(self.rate, self.on_timer)
        self.get_logger().info(f"position controller '{self.controller_name}' at {self.rate:g} Hz, mode {self.mode}, "
                               f"scenario {self.scenario.name}")

    def on_reference(self, msg):
        try:
            self.ext_ref = C.from_reference(msg)
        except ValueError as exc:
            self.get_logger().warning(f"reference_in rejected: {exc}")

    def on_odometry(self, msg):
        self.last_odom = msg
        if self.mode != "lockstep":
            return
        t_ns = C.stamp_ns(msg.header.stamp)
        if is_tick(t_ns, self.rate):
            self.compute(t_ns, msg)

    def on_timer(self):
        if self.last_odom is None:
            return
        self.timer_stats.mark_period()
        self.compute(self.get_clock().now().nanoseconds, self.last_odom)

    def compute(self, t_ns: int, odom):
        if self.take_pending_params() is not None:
            self.ctrl = make_position_controller(self.controller_name, self.params)
            self.get_logger().info("parameters changed: controller rebuilt (estimator reset)")
        p, v, _q, _w = C.from_odometry(odom)
        ref = self.ext_ref if self.ext_ref is not None else self.traj(t_ns * 1e-9)
        c0 = time.perf_counter()
        out = self.ctrl.step(p, v, ref[0], ref[1], ref[2])
        self.timer_stats.add(time.perf_counter() - c0)
        q_c, thrust, _u0, u_hat = out[0], out[1], out[2], out[3]
        self.pub_att.publish(C.quaternion_stamped(t_ns, q_c))
        self.pub_thr.publish(C.vector3_stamped(t_ns, (0.0, 0.0, thrust), C.BODY))
        self.pub_ref.publish(C.reference(t_ns, ref))
        self.pub_est.publish(C.vector3_stamped(t_ns, u_hat, C.WORLD))
        if t_ns >= self.next_diag_ns:
            self.publish_diagnostics(t_ns)
            self.next_diag_ns = t_ns + 1_000_000_000

    def publish_diagnostics(self, t_ns):
        vals = self.timer_stats.values()
        vals["controller"] = self.controller_name
        self.pub_diag.publish(C.diagnostics(t_ns, "vtolft/position_controller", 0, "running", vals))

    def on_shutdown(self):
        vals = self.timer_stats.values()
        print(f"[position_controller] steps={vals['steps']} compute_mean_us={vals['compute_time_mean_us']}",
              file=sys.stderr, flush=True)


def main(args=None) -> int:
    return run_node(PositionControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
