# SPDX-License-Identifier: Apache-2.0
"""Attitude loop of the paper: torque command (24), estimator (25)-(27), command filter, mixer.

Frames: q rotates body to world (scalar-first); omega in body (rad/s); torques in body (N m).
Error quaternion q~ = q_c^-1 (.) q (20), shortest path by default; w~ = w - R~^T w_c;
s = w~ + k3 q~r;  Q_r = -w x Jw + J (w~ x R~^T w_c) + k3 Jq (q~r^x + q~0 I) w~ / 2  (23), with
Jq = J (the derivation; default) or I (the paper's printed form, ``qr_inertia: false``).
tau0 = -q~r - k4 s - Q_r - tau^ (24); the estimator runs on x = J s with input -Q_r - tau0 (27).
The mixer (Remark 1) turns (T0, tau0) into saturated rotor thrust commands. Nothing here sees
the fault vector.
"""

from .command_filter import QuaternionCommandFilter
from .mixer import Mixer
from .quaternion import error_quaternion, rotate_inv


class AttitudeOutput(tuple):
    """(rotor_cmd, tau, tau_hat, q_c_filtered, omega_c)."""
    __slots__ = ()
    rotor_cmd = property(lambda s: s[0])
    tau = property(lambda s: s[1])
    tau_hat = property(lambda s: s[2])
    q_c = property(lambda s: s[3])
    omega_c = property(lambda s: s[4])


class ProposedAttitudeController:
    def __init__(self, vehicle, gains, estimator=None):
        self.J = tuple(vehicle.inertia)
        self.k3, self.k4 = gains.k3, gains.k4
        self.jq = self.J if gains.qr_inertia else (1.0, 1.0, 1.0)
        self.shortest = gains.shortest_path
        self.estimator = estimator
        self.filter = QuaternionCommandFilter(gains.cmd_filter_wn, gains.cmd_filter_zeta, 1.0 / gains.rate_hz)
        self.mixer = Mixer(vehicle.arm_length, vehicle.yaw_moment_coeff, vehicle.rotor_thrust_max)

    def reset(self):
        self.filter.reset()
        if self.estimator is not None:
            self.estimator.reset()

    def set_dt(self, dt: float):
        """The next step's period (s): realtime mode gives the measured one (command filter and
        estimator re-discretised exactly); lockstep never calls it (1 / rate_hz)."""
        self.filter.set_dt(dt)
        if self.estimator is not None:
            self.estimator.set_dt(dt)

    def step(self, q, w, q_c_raw, thrust) -> AttitudeOutput:
        J, jq, k3, k4 = self.J, self.jq, self.k3, self.k4
        qc, _qcd, wc = self.filter.step(q_c_raw)
        e = error_quaternion(qc, q, self.shortest)                           # (20)
        e0, er = e[0], (e[1], e[2], e[3])
        wcb = rotate_inv(e, wc)                                              # R~^T w_c
        we = (w[0] - wcb[0], w[1] - wcb[1], w[2] - wcb[2])                   # w~
        s = (we[0] + k3 * er[0], we[1] + k3 * er[1], we[2] + k3 * er[2])
        jw = (J[0] * w[0], J[1] * w[1], J[2] * w[2])
        # -w x Jw
        g = (-(w[1] * jw[2] - w[2] * jw[1]), -(w[2] * jw[0] - w[0] * jw[2]), -(w[0] * jw[1] - w[1] * jw[0]))
        # J (w~ x R~^T w_c)
        c = (we[1] * wcb[2] - we[2] * wcb[1], we[2] * wcb[0] - we[0] * wcb[2], we[0] * wcb[1] - we[1] * wcb[0])
        # (q~r^x + q~0 I) w~
        d = (er[1] * we[2] - er[2] * we[1] + e0 * we[0],
             er[2] * we[0] - er[0] * we[2] + e0 * we[1],
             er[0] * we[1] - er[1] * we[0] + e0 * we[2])
        h = 0.5 * k3
        qr = (g[0] + J[0] * c[0] + h * jq[0] * d[0],                         # Q_r of (23)
              g[1] + J[1] * c[1] + h * jq[1] * d[1],
              g[2] + J[2] * c[2] + h * jq[2] * d[2])
        js = (J[0] * s[0], J[1] * s[1], J[2] * s[2])
        est = self.estimator
        th = est.estimate(js) if est is not None else (0.0, 0.0, 0.0)       # (25)
        tau = (-er[0] - k4 * s[0] - qr[0] - th[0],                           # (24)
               -er[1] - k4 * s[1] - qr[1] - th[1],
               -er[2] - k4 * s[2] - qr[2] - th[2])
        if est is not None:
            est.update(js, (-qr[0] - tau[0], -qr[1] - tau[1], -qr[2] - tau[2]))  # (26), (27)
        return AttitudeOutput((self.mixer.mix(thrust, tau), tau, th, qc, wc))
