# SPDX-License-Identifier: Apache-2.0
"""fault_estimator node: which rotor lost how much, from the controllers' estimates (a diagnostic only).

Subscribes: ``rotor_thrust_cmd`` (after the mixer's saturation), ``attitude_controller/estimate``
(tau_u^), ``position_controller/estimate`` (u_u^), ``odometry`` (attitude, for the body z axis).
It reads no fault topic and publishes nothing a controller reads: the passive scheme of the
paper stays exactly as it is.
Publishes: ``fault_estimate`` (sensor_msgs/JointState like ``fault_active``: position[i] = the
estimated v_i, effort[i] = its confidence 0..1) at ``diagnosis.publish_rate_hz``, and on
``/diagnostics`` (status ``vtolft/fault_estimator``) every detector event when it happens (level
WARN for an onset, OK for a clearance; key/values event, rotor, t_confirmed, t_start, v) plus a
1 Hz status with the current estimate.

The estimate is :class:`vtolft_ros.core.fault_estimator.FaultEstimator`, the same object the
in-process loop steps. It is computed for each attitude tick once the tick's rotor command and
attitude estimate (same stamp), the odometry of that stamp (lockstep; realtime: the latest) and
the position estimate of the latest position tick at or before it (lockstep; realtime: the
latest) have all arrived, in stamp order, so in lockstep it is the in-process estimate exactly.
It joins no lockstep barrier: the loop never waits for it (``vtolft run`` only waits, at the start,
until it listens, as it waits for the recorder).
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState

from ..core import fault_estimator as FE
from . import convert as C
from . import guard as G
from ..core.loop_schedule import last_tick_stamp
from .common import LOOP_QOS, StepTimer, VtolftNode, run_node, safe_publisher, subscribe_fast, subscribe_odometry

#: ticks waiting for their inputs are bounded (a missing message cannot grow memory): beyond this
#: many the oldest is computed with the newest inputs there are, or dropped, and counted. Generous: the
#: loop never waits for this node, so on a loaded machine it may lag seconds behind (its queued inputs
#: then arrive per topic in bursts), and a bound that drops inputs it still needs stalls every later tick
MAX_PENDING = 4000          # 20 s of attitude ticks; the same bound for the odometry kept per stamp
MAX_POSITION_ESTIMATES = 2400   # 20 s of position ticks


def _finite_vector(msg):
    """A Vector3Stamped's vector as floats, or Rejected if not finite."""
    v = msg.vector
    vec = (float(v.x), float(v.y), float(v.z))
    if not G.all_finite(vec):
        raise G.Rejected(f"vector {vec}: not finite")
    return vec


class FaultEstimatorNode(VtolftNode):
    def __init__(self, **kw):
        super().__init__("fault_estimator", **kw)
        prm = self.params
        self.att_rate = prm.attitude.rate_hz
        self.pos_rate = prm.position.rate_hz
        self.publish_rate_hz = prm.diagnosis.publish_rate_hz
        self.fe = FE.make_fault_estimator(self.controller_name, prm)
        self.guard = G.InputGuard(self, ("rotor_thrust_cmd", "attitude_controller/estimate",
                                         "position_controller/estimate", "odometry"))
        self.f_limit = prm.vehicle.rotor_thrust_max
        self.pending = {}      # stamp -> [f, tau_hat] of an attitude tick
        self.u_hats = []       # [(stamp, u_hat)] of the last position ticks, in stamp order
        self.odom = {}         # stamp -> q (lockstep: attitude ticks)
        self.q_last = None
        self.last_t = -1
        self.out = None
        self.skipped = 0
        self.n_pub = 0
        self.stats = StepTimer()
        self.next_diag_ns = 0
        # at the stop, take in what is still queued (the loop never waits for this node, so under load it
        # may lag behind; the publishers' drain makes sure it has everything): run_nodes' drain_inputs
        self.drain_idle_s = 0.5
        self.last_input = time.monotonic()
        self.pub_est = safe_publisher(self, JointState, "fault_estimate", LOOP_QOS)
        self.pub_diag = safe_publisher(self, DiagnosticArray, "/diagnostics", LOOP_QOS)
        self.when_outputs_matched([(self.pub_est, 0), (self.pub_diag, 0)], self._start)

    def _start(self):
        if self.fe is None:
            if not self.params.diagnosis.enabled:
                self.get_logger().info("diagnosis.enabled is false: no fault_estimate")
            else:
                self.get_logger().warning(f"controller '{self.controller_name}' publishes no dynamics estimates: "
                                          "nothing to diagnose, no fault_estimate")
            return
        subscribe_fast(self, JointState, "rotor_thrust_cmd", self.on_cmd)
        subscribe_fast(self, Vector3Stamped, "attitude_controller/estimate", self.on_att_est)
        subscribe_fast(self, Vector3Stamped, "position_controller/estimate", self.on_pos_est)
        subscribe_odometry(self, self.on_odometry, self.att_rate)
        self.get_logger().info(f"fault estimator for '{self.controller_name}': threshold "
                               f"{self.params.diagnosis.threshold:g}, hold {self.params.diagnosis.hold_s:g} s, "
                               f"publishing at {self.publish_rate_hz:g} Hz, mode {self.mode}")

    # -- inputs ---------------------------------------------------------------------------------------
    def _stamp(self, msg):
        s = G.check_stamp(msg.header.stamp)
        self.check_stamp_not_ahead(s)
        # realtime: the controllers stamp with the sim clock at their wall-clock ticks, so two ticks can
        # share a stamp when /clock has not moved in between (a new tick, not a repeat)
        if s < self.last_t or (s == self.last_t and self.mode == "lockstep"):
            raise G.Rejected(f"stamp {s * 1e-9:.6f} s is not newer than the last tick computed "
                             f"({self.last_t * 1e-9:.6f} s)")
        return s

    def _slot(self, s):
        p = self.pending.get(s)
        if p is None:
            p = self.pending[s] = [None, None]
            if len(self.pending) > MAX_PENDING:
                self._force_oldest()
        return p

    def on_cmd(self, msg):
        try:
            s = self._stamp(msg)
            f = G.check_rotor_cmd(msg.effort, self.f_limit)
        except G.Rejected as exc:
            self.guard.reject("rotor_thrust_cmd", str(exc))
            return
        self._slot(s)[0] = f
        self._drain()

    def on_att_est(self, msg):
        try:
            s = self._stamp(msg)
            tau = _finite_vector(msg)
        except G.Rejected as exc:
            self.guard.reject("attitude_controller/estimate", str(exc))
            return
        self._slot(s)[1] = tau
        self._drain()

    def on_pos_est(self, msg):
        try:
            s = G.check_stamp(msg.header.stamp)
            self.check_stamp_not_ahead(s)
            u = _finite_vector(msg)
            if self.u_hats and (s < self.u_hats[-1][0] or (s == self.u_hats[-1][0] and self.mode == "lockstep")):
                raise G.Rejected(f"stamp {s * 1e-9:.6f} s is not newer than the last position estimate")
        except G.Rejected as exc:
            self.guard.reject("position_controller/estimate", str(exc))
            return
        self.u_hats.append((s, u))
        if len(self.u_hats) > MAX_POSITION_ESTIMATES:
            del self.u_hats[:MAX_POSITION_ESTIMATES // 2]
        self._drain()

    def on_odometry(self, msg):
        try:
            s = G.check_stamp(msg.header.stamp)
            self.check_stamp_not_ahead(s)
            _p, _v, q, _w, _renorm = G.check_odometry(msg)
        except G.Rejected as exc:
            self.guard.reject("odometry", str(exc))
            return
        self.q_last = q
        if self.mode == "lockstep" and s > self.last_t:
            self.odom[s] = q
            if len(self.odom) > MAX_PENDING:
                del self.odom[min(self.odom)]
        self._drain()

    # -- computing, in stamp order ----------------------------------------------------------------------
    def _u_hat_at(self, need):
        """The position estimate stamped ``need`` (+-1 us), dropping the older ones (they are not needed again)."""
        uh = self.u_hats
        i = 0
        while i < len(uh) and uh[i][0] < need - 1000:
            i += 1
        if i:
            del uh[:i]
        return uh[0][1] if uh and abs(uh[0][0] - need) <= 1000 else None

    def _inputs(self, s):
        """(q, u_hat) for the tick at stamp s, or None while one is still missing."""
        if not self.u_hats:
            return None
        if self.mode == "lockstep":
            q = self.odom.get(s)
            u = self._u_hat_at(last_tick_stamp(s, self.pos_rate))
            return None if q is None or u is None else (q, u)
        return None if self.q_last is None else (self.q_last, self.u_hats[-1][1])

    def _drain(self):
        self.last_input = time.monotonic()
        while self.pending:
            s = min(self.pending)
            f, tau = self.pending[s]
            if f is None or tau is None:
                return
            inp = self._inputs(s)
            if inp is None:
                return
            del self.pending[s]
            self._compute(s, f, tau, *inp)

    def _force_oldest(self):
        s = min(self.pending)
        f, tau = self.pending.pop(s)
        if f is not None and tau is not None and self.u_hats and self.q_last is not None:
            self.get_logger().warning(f"tick {s * 1e-9:.4f} s waited too long for its odometry/position estimate: "
                                      "computed with the newest there are", throttle_duration_sec=2.0)
            self._compute(s, f, tau, self.odom.get(s, self.q_last), self.u_hats[-1][1])
        else:
            self.skipped += 1
            self.get_logger().warning(f"tick {s * 1e-9:.4f} s never got its rotor command or attitude estimate: "
                                      "skipped", throttle_duration_sec=2.0)

    def _compute(self, s, f, tau, q, u):
        self.last_t = s
        for k in [k for k in self.odom if k <= s]:
            del self.odom[k]
        c0 = time.perf_counter()
        out = self.out = self.fe.step(s * 1e-9, f, tau, u, q)
        self.stats.add(time.perf_counter() - c0)
        due = (FE.publish_due(s * 1e-9, self.att_rate, self.publish_rate_hz) if self.mode == "lockstep"
               else (self.fe.n - 1) % max(1, int(round(self.att_rate / self.publish_rate_hz))) == 0)
        if due:
            self.pub_est.publish(C.joint_state(s, position=out[0], effort=out[1]))
            self.n_pub += 1
        for e in out[4]:
            level = G.WARN if e[0] == "onset" else G.OK
            text = FE.event_text(e)
            if level == G.WARN:   # (rclpy refuses two severities from one call site)
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
            self.pub_diag.publish(C.diagnostics(s, FE.DIAG_NAME, level, text, FE.event_values(e)))
        if s >= self.next_diag_ns:
            self.publish_status(s)
            self.next_diag_ns = s + 1_000_000_000

    def publish_status(self, t_ns):
        out, fe, d = self.out, self.fe, self.params.diagnosis
        vals = self.stats.values()
        vals.update({f"v_{i + 1}": f"{out[0][i]:.4f}" for i in range(4)})
        vals.update({f"confidence_{i + 1}": f"{out[1][i]:.3f}" for i in range(4)})
        vals.update(residual_n=f"{out[2]:.4f}", saturation=f"{out[3]:.3f}",
                    detected=",".join(str(i + 1) for i in fe.detected) or "none",
                    threshold=repr(d.threshold), clear_ratio=repr(d.clear_ratio), hold_s=repr(d.hold_s),
                    settle_s=repr(fe.arm_s),
                    controller=self.controller_name, skipped_ticks=self.skipped, published=self.n_pub)
        det = fe.detected
        level = G.WARN if det else G.OK
        msg = ("fault on rotor " + ", ".join(f"{i + 1} (v ~ {out[0][i]:.2f})" for i in det)) if det else \
            "no rotor fault detected"
        level, msg = self.guard.diag(vals, level, msg)
        self.pub_diag.publish(C.diagnostics(t_ns, FE.DIAG_NAME, level, msg, vals))

    def on_shutdown(self):
        vals = self.stats.values()
        print(f"[fault_estimator] ticks={vals['steps']} compute_mean_us={vals['compute_time_mean_us']} "
              f"published={self.n_pub} detected={','.join(str(i + 1) for i in self.fe.detected) if self.fe else '-'}",
              file=sys.stderr, flush=True)


def main(args=None) -> int:
    return run_node(FaultEstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
