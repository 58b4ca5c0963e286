# SPDX-License-Identifier: Apache-2.0
"""PX4-style cascaded PID baseline (the paper's Section 6.2.2 comparison), with an explicit unit conversion.

The cascade follows PX4's multicopter controllers (PositionControl, AttitudeControl, RateControl),
written in this package's frames (world ENU z up, body FLU, q body -> world, scalar-first):

position loop (120 Hz), :class:`PidPositionController`::

    v_sp  = K_P1 (p0 - p) + p0'                      P on position + velocity feed-forward,
                                                     limited to vel_max (horizontal) / vel_max_z
    a_sp  = K_P2 (v_sp - v) + I - K_D v'_f (+ p0'')  PID on velocity; D on the measured
                                                     acceleration, low-passed (MPC_VELD_LP);
                                                     acceleration feed-forward optional
    n     = (a_x, a_y, g) / |.|, tilt <= tilt_max    thrust direction (PX4: gravity, not a_z + g,
                                                     sets the tilt, so there is no singularity)
    T     = m (a_z + g) / (n . e3)                   vertical priority, T in [thr_min, thr_max] T_full;
                                                     horizontal thrust limited by what is left
    q_c   = extract_attitude(T n)                    eq. (17), zero yaw

    anti-windup (PX4): vertical integration stops while the collective thrust is at a limit and
    the error pushes further; horizontal: tracking anti-windup (Rundqwist) with gain 2/K_P2 on the
    acceleration the saturated thrust does not produce; |I_z| <= g.

attitude loop (200 Hz), :class:`PidAttitudeController`::

    q_e      = q^-1 (.) q_c, canonical (q_e0 >= 0)    PX4 AttitudeControl
    w_sp     = K_P1 * 2 q_e,r, limited to rate_max    P on attitude
    u        = K_P2 (w_sp - w) + I - K_D w'_f         PID on rate (normalised torque), D on the
                                                     measured angular acceleration, low-passed
    tau      = torque_scale * u                       N m, then the paper's Mixer (Remark 1)

    integrator (PX4 RateControl): gain reduced for large errors (i_factor = 1 - (e/400 deg/s)^2),
    clamped to +-rate_i_limit, and not driven further in a direction the mixer is saturated in.

Unit conversion (the point of PAPER_NOTES: the printed gains are PX4 defaults acting on normalised
thrust 0..1 and normalised torque -1..1; used as SI gains they do not fly the model):

* thrust: one unit of normalised collective thrust is the full thrust T_full = 4 f_max, so an
  acceleration command of one normalised unit is acc_scale = T_full / m = 4 f_max / m m/s^2
  (= 20.67 m/s^2 here). Equivalently acc_scale = g / hover_thrust with hover_thrust =
  m g / T_full = 0.475, which is exactly how PX4 v1.11 converted MPC_XY_VEL_P = 0.09 into
  MPC_XY_VEL_P_ACC = 0.09 g / 0.5 = 1.8. So K_P2 = 0.09 -> 1.86 (m/s^2)/(m/s), K_I = 0.02 ->
  0.41 (m/s^2)/m, K_D = 0.01 -> 0.21 s horizontally; K_P2z = 0.2 -> 4.13, K_Iz = 0.05 -> 1.03.
* torque: one unit of normalised torque about an axis is the largest torque the rotors can make
  about it: l f_max about x and y (one rotor of the pair at f_max, the other at 0: 1.215 N m), and
  2 C f_max about z (0.896 N m). So K_P2 = 0.15 -> 0.182 N m s/rad (a rate bandwidth
  0.182 / J_x = 28 rad/s), K_I = 0.05 -> 0.061 N m/rad, K_D = 0.003 -> 0.0036 N m s^2/rad.
* K_P1 (position, 1/s) and K_P1 (attitude, rad/s per rad) are already SI.

``PidGains.acc_scale`` / ``torque_scale`` = 0 (default) use these vehicle-derived values; a
positive value overrides them. No rclpy here: the same classes serve the ROS nodes and the
in-process loop through :mod:`vtolft_ros.core.controllers`.

Interfaces: ``PidPositionController.step(p, v, p0, p0d, p0dd)`` -> (q_c, thrust, u0, u_hat,
singular), with u0 = T R_c e3 / m (m/s^2, world) and u_hat = -I (the velocity integrator,
m/s^2: the disturbance it cancels, sign as the estimators' u_u^); ``PidAttitudeController.step(q,
w, q_c, thrust)`` -> (rotor_cmd, tau, tau_hat, q_c, omega_c) with tau_hat = -torque_scale * I_rate
and omega_c the rate setpoint w_sp (body, rad/s).
"""

from __future__ import annotations

from math import exp, pi, radians, sqrt, tan

from .attitude_control import AttitudeOutput
from .mixer import saturate, thrusts_from_wrench
from .position_control import PositionOutput, extract_attitude
from .quaternion import quat_mul


def conversion(vehicle, gains):
    """(acc_scale m/s^2 per unit, torque_scale (N m per unit) x 3, T_full N) for these vehicle and gains."""
    t_full = 4.0 * vehicle.rotor_thrust_max
    acc = gains.acc_scale if gains.acc_scale > 0.0 else t_full / vehicle.mass
    auto = (vehicle.arm_length * vehicle.rotor_thrust_max, vehicle.arm_length * vehicle.rotor_thrust_max,
            2.0 * vehicle.yaw_moment_coeff * vehicle.rotor_thrust_max)
    tq = tuple(s if s > 0.0 else a for s, a in zip(gains.torque_scale, auto))
    return acc, tq, acc * vehicle.mass


def si_gains(vehicle, gains) -> dict:
    """The cascade's gains in SI units (what the controllers actually use), for reports and docs."""
    acc, tq, t_full = conversion(vehicle, gains)
    return {"acc_scale": acc, "torque_scale": tq, "thrust_full_n": t_full,
            "hover_thrust_normalised": vehicle.mass * vehicle.gravity / t_full,
            "pos_p": tuple(gains.pos_p), "vel_p": tuple(acc * k for k in gains.vel_p),
            "vel_i": tuple(acc * k for k in gains.vel_i), "vel_d": tuple(acc * k for k in gains.vel_d),
            "att_p": tuple(gains.att_p), "rate_p": tuple(s * k for s, k in zip(tq, gains.rate_p)),
            "rate_i": tuple(s * k for s, k in zip(tq, gains.rate_i)),
            "rate_d": tuple(s * k for s, k in zip(tq, gains.rate_d))}


def lpf_coeff(cutoff_hz: float, dt: float) -> float:
    """Exact discretisation of a first-order low-pass: y += b (x - y), b = 1 - exp(-2 pi fc dt)."""
    return 1.0 - exp(-2.0 * pi * cutoff_hz * dt)


class _PidLoop:
    """What both PID loops share: the period and the low-passed derivative of the measured input."""
    d_cutoff_hz: float      # Hz, the derivative's low-pass cutoff

    def set_dt(self, dt: float):
        """The next step's period (s; realtime: the measured one): integrator, derivative and its low-pass."""
        self.dt = dt
        self.d_beta = lpf_coeff(self.d_cutoff_hz, dt)

    def _rate(self, d, x, prev):
        """d (3 floats, in place) += beta ((x - prev) / dt - d), the low-passed derivative of x (D on the
        measurement, as PX4's vel_dot / rate derivative); unchanged on the first step (``prev`` None)."""
        if prev is not None:
            b, idt = self.d_beta, 1.0 / self.dt
            for i in range(3):
                d[i] += b * ((x[i] - prev[i]) * idt - d[i])
        return d


class PidPositionController(_PidLoop):
    """P on position, PID on velocity, acceleration -> thrust vector -> attitude setpoint (PX4 PositionControl)."""

    def __init__(self, vehicle, gains, dt: float):
        self.m = vehicle.mass
        self.g = vehicle.gravity
        acc, _tq, _t_full = conversion(vehicle, gains)
        self.kp = tuple(gains.pos_p)
        self.kv = tuple(acc * k for k in gains.vel_p)
        self.ki = tuple(acc * k for k in gains.vel_i)
        self.kd = tuple(acc * k for k in gains.vel_d)
        self.vmax_xy = gains.vel_max
        self.vmax_z = gains.vel_max_z
        self.tan_tilt = tan(radians(gains.tilt_max_deg))
        # collective thrust limits as accelerations (m/s^2): thr * T_full / m
        self.a_min = gains.thr_min * acc
        self.a_max = gains.thr_max * acc
        self.acc_ff = gains.acc_feedforward
        self.d_cutoff_hz = gains.vel_d_cutoff_hz
        self.set_dt(dt)
        self.arw = tuple(2.0 / k if k > 0.0 else 0.0 for k in self.kv[:2])
        self.reset()

    def reset(self):
        self.vint = [0.0, 0.0, 0.0]
        self.v_prev = None
        self.vdot = [0.0, 0.0, 0.0]

    def step(self, p, v, p0, p0d, p0dd) -> PositionOutput:
        kp, kv, ki, kd, g = self.kp, self.kv, self.ki, self.kd, self.g
        # P on position + velocity feed-forward, limited
        vs = [kp[0] * (p0[0] - p[0]) + p0d[0], kp[1] * (p0[1] - p[1]) + p0d[1], kp[2] * (p0[2] - p[2]) + p0d[2]]
        nxy = sqrt(vs[0] * vs[0] + vs[1] * vs[1])
        if nxy > self.vmax_xy:
            s = self.vmax_xy / nxy
            vs[0] *= s
            vs[1] *= s
        vs[2] = min(max(vs[2], -self.vmax_z), self.vmax_z)
        ev = [vs[0] - v[0], vs[1] - v[1], vs[2] - v[2]]
        vd = self._rate(self.vdot, v, self.v_prev)       # measured acceleration, low-passed
        self.v_prev = (v[0], v[1], v[2])
        vi = self.vint
        a = [kv[i] * ev[i] + vi[i] - kd[i] * vd[i] for i in range(3)]
        if self.acc_ff:
            a[0] += p0dd[0]
            a[1] += p0dd[1]
            a[2] += p0dd[2]
        # thrust direction from (a_x, a_y, g), tilt-limited
        hx, hy = a[0], a[1]
        hn = sqrt(hx * hx + hy * hy)
        lim = self.tan_tilt * g
        if hn > lim:
            s = lim / hn
            hx *= s
            hy *= s
            hn = lim
        inv = 1.0 / sqrt(hx * hx + hy * hy + g * g)
        n = (hx * inv, hy * inv, g * inv)
        # collective thrust (as an acceleration) with vertical priority (PX4 _accelerationControl)
        tc = (a[2] + g) / n[2]
        at_min = tc <= self.a_min
        if at_min:
            tc = self.a_min
        tv = [tc * n[0], tc * n[1], tc * n[2]]
        # saturate the vertical component, then give the horizontal what is left (PX4 _velocityControl)
        at_max = tv[2] >= self.a_max
        if at_max:
            tv[2] = self.a_max
        rem = self.a_max * self.a_max - tv[2] * tv[2]
        txy_max = sqrt(rem) if rem > 0.0 else 0.0
        txy = sqrt(tv[0] * tv[0] + tv[1] * tv[1])
        if txy > txy_max:
            s = txy_max / txy
            tv[0] *= s
            tv[1] *= s
        # anti-windup, vertical: stop integrating while the thrust is at a limit and the error pushes further
        evz = ev[2]
        if (at_min and evz <= 0.0) or (at_max and evz >= 0.0):
            evz = 0.0
        # horizontal: tracking anti-windup on the acceleration that the limited thrust does not produce
        ax_p, ay_p = tv[0], tv[1]
        if a[0] * a[0] + a[1] * a[1] > ax_p * ax_p + ay_p * ay_p:
            evx = ev[0] - self.arw[0] * (a[0] - ax_p)
            evy = ev[1] - self.arw[1] * (a[1] - ay_p)
        else:
            evx, evy = ev[0], ev[1]
        dt = self.dt
        ix, iy, iz = vi[0] + ki[0] * evx * dt, vi[1] + ki[1] * evy * dt, vi[2] + ki[2] * evz * dt
        vi[0] = g if ix > g else (-g if ix < -g else ix)
        vi[1] = g if iy > g else (-g if iy < -g else iy)
        vi[2] = g if iz > g else (-g if iz < -g else iz)
        thrust = self.m * sqrt(tv[0] * tv[0] + tv[1] * tv[1] + tv[2] * tv[2])
        qc, singular = extract_attitude(tv)
        return PositionOutput((qc, thrust, (tv[0], tv[1], tv[2]), (-vi[0], -vi[1], -vi[2]), singular))


# rotor i's unsaturated thrust grows with tau_axis by the sign S[i][axis] (inverse of Remark 1's map); per axis,
# the (rotor, sign) pairs with a nonzero sign
ROTOR_SIGNS = ((0, 1, 1), (-1, 0, -1), (0, -1, 1), (1, 0, -1))
_AXIS_ROTORS = tuple(tuple((r, s[i]) for r, s in enumerate(ROTOR_SIGNS) if s[i]) for i in range(3))


class PidAttitudeController(_PidLoop):
    """P on attitude (quaternion error) -> rate setpoint, PID on rate -> torque, then the paper's Mixer."""

    def __init__(self, vehicle, gains, dt: float):
        _acc, tq, _tf = conversion(vehicle, gains)
        self.tq = tq
        self.kp_att = tuple(gains.att_p)
        self.kp = tuple(gains.rate_p)
        self.ki = tuple(gains.rate_i)
        self.kd = tuple(gains.rate_d)
        self.i_lim = gains.rate_i_limit
        self.w_max = tuple(radians(x) for x in gains.rate_max_deg)
        self.d_cutoff_hz = gains.rate_d_cutoff_hz
        self.set_dt(dt)
        self.l, self.c, self.f_max = vehicle.arm_length, vehicle.yaw_moment_coeff, vehicle.rotor_thrust_max
        self.i_factor_rate = radians(400.0)
        self.reset()

    def reset(self):
        self.rint = [0.0, 0.0, 0.0]
        self.w_prev = None
        self.wdot = [0.0, 0.0, 0.0]

    def step(self, q, w, q_c, thrust) -> AttitudeOutput:
        # q_e = q^-1 (.) q_c (rotation from the current to the desired attitude), canonical
        e0, e1, e2, e3 = quat_mul((q[0], -q[1], -q[2], -q[3]), q_c)
        if e0 < 0.0:
            e1, e2, e3 = -e1, -e2, -e3
        ka, wm = self.kp_att, self.w_max
        ws = [2.0 * ka[0] * e1, 2.0 * ka[1] * e2, 2.0 * ka[2] * e3]
        ws = [m if x > m else (-m if x < -m else x) for x, m in zip(ws, wm)]
        er = [ws[0] - w[0], ws[1] - w[1], ws[2] - w[2]]
        wd = self._rate(self.wdot, w, self.w_prev)       # measured angular acceleration, low-passed
        self.w_prev = (w[0], w[1], w[2])
        kp, ki, kd, ri, tq = self.kp, self.ki, self.kd, self.rint, self.tq
        u = [kp[i] * er[i] + ri[i] - kd[i] * wd[i] for i in range(3)]
        tau = (tq[0] * u[0], tq[1] * u[1], tq[2] * u[2])
        fm = self.f_max
        f = thrusts_from_wrench(thrust, tau, self.l, self.c)
        rotor_cmd = saturate(f, fm)        # the paper's Mixer (Remark 1)
        # integrator: i_factor, no growth into mixer saturation, clamp
        dt = self.dt
        for i in range(3):
            e = er[i]
            for r, s in _AXIS_ROTORS[i]:
                # a rotor above f_max stops e growing in the direction of its sign, one below 0 the other way
                push = s if f[r] > fm else (-s if f[r] < 0.0 else 0)
                if push * e > 0.0:
                    e = 0.0
            fac = e / self.i_factor_rate
            fac = 1.0 - fac * fac
            if fac < 0.0:
                fac = 0.0
            x = ri[i] + fac * ki[i] * e * dt
            ri[i] = min(max(x, -self.i_lim), self.i_lim)
        tau_hat = (-tq[0] * ri[0], -tq[1] * ri[1], -tq[2] * ri[2])
        return AttitudeOutput((rotor_cmd, tau, tau_hat, tuple(q_c), (ws[0], ws[1], ws[2])))
