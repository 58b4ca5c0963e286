"""attitude_controller node: the paper's attitude loop at 200 Hz (eqs. 20-27) and the mixer (Remark 1).

Subscribes: ``odometry``, ``attitude_setpoint`` + ``thrust_setpoint`` (paired by stamp).
Publishes: ``rotor_thrust_cmd`` (JointState, effort = N per rotor), ``attitude_controller/estimate``
(tau_u^, N m, body), ``attitude_controller/q_c_filtered`` (QuaternionStamped, the command filter's
output), ``/diagnostics``.

lockstep mode: on each odometry message at an attitude tick t, waits for the setpoint pair of the
latest position tick <= t (position before attitude, as in the in-process loop), then computes
and publishes the rotor commands stamped t. realtime mode: a 200 Hz timer using the latest data.
"""

from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from ..core.controllers import make_attitude_controller
from . import convert as C
from .common import LOOP_QOS, StepTimer, VtolftNode, run_node
from .position_controller import is_tick


class AttitudeControllerNode(VtolftNode):
    def __init__(self):
        super().__init__("attitude_controller")
        self.rate = self.params.attitude.rate_hz
        self.pos_rate = self.params.position.rate_hz
        self.ctrl = make_attitude_controller(self.controller_name, self.params)
        self.sp_q = {}        # stamp -> q_c
        self.sp_t = {}        # stamp -> thrust
        self.setpoint = None  # (stamp, q_c, thrust) latest complete pair
        self.pending = None   # odometry waiting for its setpoint (lockstep)
        self.last_odom = None
        self.stats = StepTimer()
        self.next_diag_ns = 0
        self.pub_cmd = self.create_publisher(JointState, "rotor_thrust_cmd", LOOP_QOS)
        self.pub_est = self.create_publisher(Vector3Stamped, "attitude_controller/estimate", LOOP_QOS)
        self.pub_qcf = self.create_publisher(QuaternionStamped, "attitude_controller/q_c_filtered", LOOP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", LOOP_QOS)
        self.create_subscription(QuaternionStamped, "attitude_setpoint", self.on_att_sp, LOOP_QOS)
        self.create_subscription(Vector3Stamped, "thrust_setpoint", self.on_thr_sp, LOOP_QOS)
        self.when_outputs_matched([(self.pub_cmd, 1), (self.pub_est, 0), (self.pub_qcf, 0), (self.pub_diag, 0)],
                                  self._start)

    def _start(self):
        self.create_subscription(Odometry, "odometry", self.on_odometry, LOOP_QOS)
        if self.mode == "realtime":
            self.create_loop_timer(self.rate, self.on_timer)
        self.get_logger().info(f"attitude controller '{self.controller_name}' at {self.rate:g} Hz, mode {self.mode}")

    # -- setpoint pairing -----------------------------------------------------------------------
    def on_att_sp(self, msg):
        o = msg.quaternion
        self.sp_q[C.stamp_ns(msg.header.stamp)] = (o.w, o.x, o.y, o.z)
        self._pair(C.stamp_ns(msg.header.stamp))

    def on_thr_sp(self, msg):
        self.sp_t[C.stamp_ns(msg.header.stamp)] = msg.vector.z
        self._pair(C.stamp_ns(msg.header.stamp))

    def _pair(self, s):
        if s in self.sp_q and s in self.sp_t:
            if self.setpoint is None or s >= self.setpoint[0]:
                self.setpoint = (s, self.sp_q.pop(s), self.sp_t.pop(s))
            for d in (self.sp_q, self.sp_t):     # drop anything older than the pair in force
                for k in [k for k in d if k <= s]:
                    del d[k]
            if self.pending is not None:
                self._try_pending()

    def required_setpoint_stamp(self, t_ns: int) -> int:
        """Stamp of the latest position tick at or before t_ns."""
        k = math.floor(t_ns * 1e-9 * self.pos_rate + 1e-6)
        return int(round(k * 1e9 / self.pos_rate))

    # -- lockstep ---------------------------------------------------------------------------------
    def on_odometry(self, msg):
        self.last_odom = msg
        if self.mode != "lockstep":
            return
        t_ns = C.stamp_ns(msg.header.stamp)
        if is_tick(t_ns, self.rate):
            self.pending = (t_ns, msg)
            self._try_pending()

    def _try_pending(self):
        t_ns, msg = self.pending
        need = self.required_setpoint_stamp(t_ns)
        sp = self.setpoint
        if sp is None or abs(sp[0] - need) > 1000:
            return   # wait for the position controller's output for this tick
        self.pending = None
        self.compute(t_ns, msg, sp)

    # -- realtime ---------------------------------------------------------------------------------
    def on_timer(self):
        if self.last_odom is None or self.setpoint is None:
            return
        self.stats.mark_period()
        self.compute(self.get_clock().now().nanoseconds, self.last_odom, self.setpoint)

    def compute(self, t_ns, odom, sp):
        if self.take_pending_params() is not None:
            self.ctrl = make_attitude_controller(self.controller_name, self.params)
            self.get_logger().info("parameters changed: controller rebuilt (estimator and filter reset)")
        _p, _v, q, w = C.from_odometry(odom)
        c0 = time.perf_counter()
        out = self.ctrl.step(q, w, sp[1], sp[2])
        self.stats.add(time.perf_counter() - c0)
        self.pub_cmd.publish(C.joint_state(t_ns, effort=out[0]))
        self.pub_est.publish(C.vector3_stamped(t_ns, out[2], C.BODY))
        self.pub_qcf.publish(C.quaternion_stamped(t_ns, out[3]))
        if t_ns >= self.next_diag_ns:
            vals = self.stats.values()
            vals["controller"] = self.controller_name
            self.pub_diag.publish(C.diagnostics(t_ns, "vtolft/attitude_controller", 0, "running", vals))
            self.next_diag_ns = t_ns + 1_000_000_000

    def on_shutdown(self):
        vals = self.stats.values()
        print(f"[attitude_controller] steps={vals['steps']} compute_mean_us={vals['compute_time_mean_us']}",
              file=sys.stderr, flush=True)


def main(args=None) -> int:
    return run_node(AttitudeControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
