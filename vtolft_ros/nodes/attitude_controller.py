# SPDX-License-Identifier: Apache-2.0
"""attitude_controller node: the paper's attitude loop at 200 Hz (eqs. 20-27) and the mixer (Remark 1).

Subscribes: ``odometry``, ``attitude_setpoint`` + ``thrust_setpoint`` (paired by stamp).
Publishes: ``rotor_thrust_cmd`` (JointState, effort = N per rotor), ``attitude_controller/estimate``
(tau_u^, N m, body), ``attitude_controller/q_c_filtered`` (QuaternionStamped, the command filter's
output), ``/diagnostics``.

lockstep mode: on each odometry message at an attitude tick t, waits for the setpoint pair of the
latest position tick <= t (position before attitude, as in the in-process loop), then computes
and publishes the rotor commands stamped t. realtime mode: a 200 Hz timer using the latest data.

Inputs are validated (:mod:`vtolft_ros.nodes.guard`; a setpoint pair older than the one in force is
rejected). Realtime failsafe (PX4's offboard loss -> *Descend*, :mod:`vtolft_ros.core.failsafe`): without
a fresh setpoint pair for ``setpoint_timeout`` s, level attitude at hover thrust for ``failsafe_hold`` s,
then a descent at ``failsafe_descent_rate`` m/s, thrust cut on the ground; without odometry for
``odometry_timeout`` s no command. What each case does and logs: docs/what_happens_when.md.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from sensor_msgs.msg import JointState

from ..core import params as P
from ..core.controllers import make_attitude_controller
from .. import wire as O
from . import convert as C
from . import guard as G
from .common import LOOP_QOS, ControllerNode, run_node, safe_publisher, subscribe_fast
from ..core.failsafe import LEVEL, failsafe_phase, failsafe_thrust, hover_rotor_thrusts
from ..core.loop_schedule import is_tick, last_tick_stamp

#: setpoints waiting for their partner (attitude or thrust) are bounded: a publisher of only one
#: half (or of random stamps) cannot grow memory
MAX_UNPAIRED = 64


class AttitudeControllerNode(ControllerNode):
    DIAG_NAME = "vtolft/attitude_controller"
    STALE_CONSEQUENCE = "the plant holds the last command, then cuts thrust"

    def __init__(self, **kw):
        super().__init__("attitude_controller", **kw)
        o = self.declare_options(P.AttitudeOptions)     # runtime options (core.params.AttitudeOptions)
        self.setpoint_timeout, self.failsafe_hold = o.setpoint_timeout, o.failsafe_hold
        self.descent_rate, self.odometry_timeout = o.failsafe_descent_rate, o.odometry_timeout
        self.init_loop(self.params.attitude.rate_hz)
        self.pos_rate = self.params.position.rate_hz
        self.ctrl = make_attitude_controller(self.controller_name, self.params)
        veh = self.params.vehicle
        self.t_max = 4.0 * veh.rotor_thrust_max
        self.sp_t_limit = 10.0 * self.t_max
        self.sp_q = {}        # stamp -> q_c
        self.sp_t = {}        # stamp -> thrust
        self.setpoint = None  # (stamp, q_c, thrust) latest complete pair
        self.setpoint_rx = None  # wall_sim_s() when it was completed (realtime staleness)
        self.pending = None   # (t_ns, state) waiting for its setpoint (lockstep)
        self.first_state_rx = None   # realtime: when the first odometry arrived (the setpoint age starts there)
        self.failsafe = None  # (entered at wall_sim_s, phase) while in failsafe
        self.failsafe_count = 0
        self.guard = G.InputGuard(self, ("odometry", "attitude_setpoint", "thrust_setpoint"))
        self.pub_cmd = safe_publisher(self, JointState, "rotor_thrust_cmd", LOOP_QOS)
        self.pub_est = safe_publisher(self, Vector3Stamped, "attitude_controller/estimate", LOOP_QOS)
        self.pub_qcf = safe_publisher(self, QuaternionStamped, "attitude_controller/q_c_filtered", LOOP_QOS)
        subscribe_fast(self, QuaternionStamped, "attitude_setpoint", self.on_att_sp)
        subscribe_fast(self, Vector3Stamped, "thrust_setpoint", self.on_thr_sp)
        self.when_outputs_matched([(self.pub_cmd, 1), (self.pub_est, 0), (self.pub_qcf, 0), (self.pub_diag, 0)],
                                  self._start)

    def start_message(self) -> str:
        return f"attitude controller '{self.controller_name}' at {self.rate:g} Hz, mode {self.mode}"

    # -- setpoint pairing -----------------------------------------------------------------------
    def _sp_stamp(self, msg):
        s = G.check_stamp(msg.header.stamp)
        self.check_stamp_not_ahead(s)
        sp = self.setpoint
        if sp is not None and s < sp[0]:
            raise G.Rejected(f"stamp {s * 1e-9:.6f} s is older than the setpoint in force ({sp[0] * 1e-9:.6f} s)")
        return s

    def _lockstep_note(self):
        return ("; lockstep: the loop waits for a valid setpoint (the plant's stall timeout ends the run)"
                if self.mode == "lockstep" else "")

    def on_att_sp(self, msg):
        try:
            s = self._sp_stamp(msg)
            o = msg.quaternion
            q, renorm = G.check_quaternion(o.w, o.x, o.y, o.z, "quaternion")
        except G.Rejected as exc:
            self.guard.reject("attitude_setpoint", str(exc), self._lockstep_note())
            return
        if renorm:
            self.guard.renormalised += 1
        self._store(self.sp_q, s, q)

    def on_thr_sp(self, msg):
        try:
            s = self._sp_stamp(msg)
            t = G.check_thrust_setpoint(msg, self.sp_t_limit)
        except G.Rejected as exc:
            self.guard.reject("thrust_setpoint", str(exc), self._lockstep_note())
            return
        self._store(self.sp_t, s, t)

    def _store(self, d, s, value):
        d[s] = value
        if len(d) > MAX_UNPAIRED:
            del d[min(d)]
        self._pair(s)

    def _pair(self, s):
        if s in self.sp_q and s in self.sp_t:
            if self.setpoint is None or s >= self.setpoint[0]:
                self.setpoint = (s, self.sp_q.pop(s), self.sp_t.pop(s))
                if self.mode == "realtime":
                    self.setpoint_rx = self.wall_sim_s()
            for d in (self.sp_q, self.sp_t):     # drop anything older than the pair in force
                for k in [k for k in d if k <= s]:
                    del d[k]
            if self.pending is not None:
                self._try_pending()

    # -- lockstep ---------------------------------------------------------------------------------
    def on_odometry(self, msg):
        st = self.accept_odometry(msg, "; lockstep: no rotor command for this tick, the loop waits (the plant's "
                                       "stall timeout ends the run)")
        if st is None:
            return
        t_ns = st[0]
        if self.mode != "lockstep":
            if self.first_state_rx is None:
                self.first_state_rx = self.state_rx
            return
        if is_tick(t_ns, self.rate):
            if self.pending is not None:
                self.get_logger().warning(
                    f"odometry at {t_ns * 1e-9:.6f} s replaces the tick {self.pending[0] * 1e-9:.6f} s still waiting "
                    "for its setpoint (lockstep expects one odometry per tick: is another node publishing odometry?)",
                    throttle_duration_sec=2.0)
            self.pending = (t_ns, self.state)
            self._try_pending()

    def _try_pending(self):
        t_ns, st = self.pending
        need = last_tick_stamp(t_ns, self.pos_rate)
        sp = self.setpoint
        if sp is None or abs(sp[0] - need) > 1000:
            return   # wait for the position controller's output for this tick
        self.pending = None
        self.compute(t_ns, st, sp[1], sp[2])

    # -- realtime ---------------------------------------------------------------------------------
    def on_timer(self):
        now = self.wall_sim_s()
        t_ns = self.get_clock().now().nanoseconds
        if not self.odometry_fresh(now, t_ns):
            return
        st = self.state
        sp = self.setpoint
        # before the first setpoint, its age counts from the first odometry (the plant's start), not from
        # when this node's outputs matched: the plant may start well after that (it waits for everyone)
        age = now - (self.setpoint_rx if sp is not None else self.first_state_rx)
        self.stats.mark_period()
        self.ctrl.set_dt(self.rt.measured_dt())     # the laws take the measured period (sim s)
        if sp is not None and age <= self.setpoint_timeout:
            if self.failsafe is not None:
                self.get_logger().info(f"fresh setpoints again: leaving the failsafe (was in it for "
                                       f"{now - self.failsafe[0]:.2f} s)")
                self.failsafe = None
            self.compute(t_ns, st, sp[1], sp[2])
            return
        if sp is None and age <= self.setpoint_timeout:
            return   # starting: the first setpoint is on its way
        self.compute_failsafe(t_ns, st, now, age)

    def compute_failsafe(self, t_ns, st, now, age):
        if self.failsafe is None:
            self.failsafe = (now, "hold")
            self.failsafe_count += 1
            self.get_logger().warning(
                f"no fresh setpoint for {age:.2f} s (setpoint_timeout {self.setpoint_timeout:g} s): failsafe, level "
                f"attitude at hover thrust for {self.failsafe_hold:g} s, then descent at {self.descent_rate:g} m/s")
        entered, old_phase = self.failsafe
        phase = failsafe_phase(now - entered, self.failsafe_hold, st[1][2])
        if phase != old_phase:
            self.get_logger().warning(f"failsafe: {phase}" + (" (thrust cut)" if phase == "landed" else ""))
            self.failsafe = (entered, phase)
        veh = self.params.vehicle
        thrust = failsafe_thrust(phase, veh.mass, veh.gravity, st[2][2], self.descent_rate, self.t_max)
        self.compute(t_ns, st, LEVEL, thrust)

    def compute(self, t_ns, st, q_c, thrust):
        if self.take_pending_params() is not None:
            self.ctrl = make_attitude_controller(self.controller_name, self.params)
            self.get_logger().info("parameters changed: controller rebuilt (estimator and filter reset)")
        q, w = st[3], st[4]
        c0 = time.perf_counter()
        out = self.ctrl.step(q, w, q_c, thrust)
        self.stats.add(time.perf_counter() - c0)
        cmd, tau_hat, qcf = out[0], out[2], out[3]
        if not G.all_finite(cmd, tau_hat, qcf):
            self.guard.nonfinite_outputs += 1
            self.ctrl = make_attitude_controller(self.controller_name, self.params)
            veh = self.params.vehicle
            out = self.ctrl.step(q, w, LEVEL, veh.mass * veh.gravity)
            cmd, tau_hat, qcf = out[0], out[2], out[3]
            if not G.all_finite(cmd, tau_hat, qcf):
                cmd, tau_hat, qcf = hover_rotor_thrusts(veh.mass, veh.gravity, veh.rotor_thrust_max), None, None
            self.get_logger().error(
                f"non-finite controller output at t = {t_ns * 1e-9:.4f} s: controller rebuilt (estimator and filter "
                f"reset), published the level-hover command {tuple(round(f, 4) for f in cmd)} N instead",
                throttle_duration_sec=2.0)
        self.pub_cmd.publish(O.joint_state(t_ns, effort=cmd))
        if tau_hat is not None:
            self.pub_est.publish(O.vector3_stamped(t_ns, tau_hat, C.BODY))
            self.pub_qcf.publish(O.quaternion_stamped(t_ns, qcf))
        if t_ns >= self.next_diag_ns:
            if self.failsafe is not None:
                self.publish_diagnostics(t_ns, G.WARN, f"failsafe ({self.failsafe[1]}): no fresh setpoint for "
                                         f"{self.wall_sim_s() - (self.setpoint_rx or self.first_state_rx or self.started_at):.1f} s")
            else:
                self.publish_diagnostics(t_ns)
            self.next_diag_ns = t_ns + 1_000_000_000

    def diagnostic_values(self) -> dict:
        return {"failsafe": self.failsafe[1] if self.failsafe is not None else "off",
                "failsafe_entries": self.failsafe_count}


def main(args=None) -> int:
    return run_node(AttitudeControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
