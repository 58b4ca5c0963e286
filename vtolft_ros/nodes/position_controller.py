# SPDX-License-Identifier: Apache-2.0
"""position_controller node: the paper's position loop at 120 Hz (eqs. 11-15, 17).

Subscribes: ``odometry`` (nav_msgs/Odometry), ``reference_in`` (MultiDOFJointTrajectory, optional
external reference; the built-in trajectory of the scenario is used until one arrives).
Publishes: ``attitude_setpoint`` (QuaternionStamped q_c) and ``thrust_setpoint`` (Vector3Stamped,
[0, 0, T0] N) with the same stamp, ``reference`` (the reference used), ``position_controller/estimate``
(u_u^, m/s^2, world), ``/diagnostics``.

lockstep mode: computes on each odometry message whose stamp is a multiple of the loop period
(the plant publishes one per tick). realtime mode: a 120 Hz timer on the (sim-time) clock, using
the latest odometry.

Inputs are validated (:mod:`vtolft_ros.nodes.guard`). realtime: without odometry for
``odometry_timeout`` s the controller stops commanding (the attitude controller's failsafe takes
over). What each case does and logs (rejections, stalls, non-finite outputs): docs/what_happens_when.md.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core import params as P
from ..core.controllers import make_position_controller
from ..core.trajectory import make_trajectory
from .. import wire as O
from . import convert as C
from . import guard as G
from .common import LOOP_QOS, ControllerNode, run_node, safe_publisher
from ..core.failsafe import LEVEL
from ..core.loop_schedule import is_tick


class PositionControllerNode(ControllerNode):
    DIAG_NAME = "vtolft/position_controller"
    STALE_CONSEQUENCE = "the attitude controller's failsafe takes over"

    def __init__(self, **kw):
        super().__init__("position_controller", **kw)
        self.odometry_timeout = self.declare_options(P.PositionOptions).odometry_timeout
        self.init_loop(self.params.position.rate_hz)
        self.traj = make_trajectory(self.scenario.trajectory_spec)
        self.ctrl = make_position_controller(self.controller_name, self.params)
        veh = self.params.vehicle
        self.hover_thrust = veh.mass * veh.gravity
        self.ext_ref = None
        self.ext_ref_stamp = -1
        self.guard = G.InputGuard(self, ("odometry", "reference_in"))
        self.pub_att = safe_publisher(self, QuaternionStamped, "attitude_setpoint", LOOP_QOS)
        self.pub_thr = safe_publisher(self, Vector3Stamped, "thrust_setpoint", LOOP_QOS)
        self.pub_ref = safe_publisher(self, MultiDOFJointTrajectory, "reference", LOOP_QOS)
        self.pub_est = safe_publisher(self, Vector3Stamped, "position_controller/estimate", LOOP_QOS)
        self.create_subscription(MultiDOFJointTrajectory, "reference_in", self.on_reference, LOOP_QOS)
        self.when_outputs_matched([(self.pub_att, 1), (self.pub_thr, 1), (self.pub_ref, 0), (self.pub_est, 0),
                                   (self.pub_diag, 0)], self._start)

    def start_message(self) -> str:
        return (f"position controller '{self.controller_name}' at {self.rate:g} Hz, mode {self.mode}, "
                f"scenario {self.scenario.name}")

    def on_reference(self, msg):
        try:
            s = G.check_stamp(msg.header.stamp)
            self.check_stamp_not_ahead(s)
            if s < self.ext_ref_stamp:
                raise G.Rejected(f"stamp {s * 1e-9:.6f} s is older than the reference in force "
                                 f"({self.ext_ref_stamp * 1e-9:.6f} s)")
            ref = G.check_reference(msg, self.params.vehicle.gravity)
        except G.Rejected as exc:
            self.guard.reject("reference_in", str(exc))
            return
        self.ext_ref, self.ext_ref_stamp = ref, s

    def on_odometry(self, msg):
        st = self.accept_odometry(msg, "; lockstep: no setpoint for this tick, the loop waits for a valid odometry "
                                       "(the plant's stall timeout ends the run)")
        if st is not None and self.mode == "lockstep" and is_tick(st[0], self.rate):
            self.compute(st[0], st[1], st[2])

    def on_timer(self):
        t_ns = self.get_clock().now().nanoseconds
        if not self.odometry_fresh(self.wall_sim_s(), t_ns):
            return
        self.stats.mark_period()
        self.ctrl.set_dt(self.rt.measured_dt())     # the laws take the measured period (sim s)
        self.compute(t_ns, self.state[1], self.state[2])

    def compute(self, t_ns: int, p, v):
        if self.take_pending_params() is not None:
            self.ctrl = make_position_controller(self.controller_name, self.params)
            self.get_logger().info("parameters changed: controller rebuilt (estimator reset)")
        ref = self.ext_ref if self.ext_ref is not None else self.traj(t_ns * 1e-9)
        c0 = time.perf_counter()
        out = self.ctrl.step(p, v, ref[0], ref[1], ref[2])
        self.stats.add(time.perf_counter() - c0)
        q_c, thrust, _u0, u_hat = out[0], out[1], out[2], out[3]
        if not G.all_finite(q_c, thrust, u_hat):
            self.guard.nonfinite_outputs += 1
            self.get_logger().error(
                f"non-finite controller output at t = {t_ns * 1e-9:.4f} s (q_c {q_c}, T0 {thrust}): published level "
                f"attitude at hover thrust {self.hover_thrust:.3f} N instead; controller rebuilt (estimator reset)",
                throttle_duration_sec=2.0)
            self.ctrl = make_position_controller(self.controller_name, self.params)
            q_c, thrust, u_hat = LEVEL, self.hover_thrust, None
        self.pub_att.publish(O.quaternion_stamped(t_ns, q_c))
        self.pub_thr.publish(O.vector3_stamped(t_ns, (0.0, 0.0, thrust), C.BODY))
        self.pub_ref.publish(O.reference(t_ns, ref))
        if u_hat is not None:
            self.pub_est.publish(O.vector3_stamped(t_ns, u_hat, C.WORLD))
        if t_ns >= self.next_diag_ns:
            self.publish_diagnostics(t_ns)
            self.next_diag_ns = t_ns + 1_000_000_000


def main(args=None) -> int:
    return run_node(PositionControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
