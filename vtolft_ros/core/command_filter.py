# SPDX-License-Identifier: Apache-2.0
"""Second-order command filter on the command quaternion (the paper's ref. [32]).

Each component of q_c passes through x'' = wn^2 (u - x) - 2 zeta wn x', discretised exactly
(zero-order hold on u). The output quaternion is x/|x| and its derivative the tangential part of
x'/|x|, which give omega_c = 4 P(q_c)^T q_c' (Section 3.3) without differentiating q_c.
omega_c' is not computed: it belongs to tau_u, which the estimator absorbs.
"""

from math import cos, cosh, exp, sin, sinh, sqrt

from .quaternion import body_rate_from_quat_rate


def discretise_second_order(wn: float, zeta: float, dt: float):
    """(Phi, Gamma) of the exact ZOH discretisation of [x, x']' = A [x, x'] + B u, in closed form (pure
    Python, ~1 us, nothing kept).

    With sigma = -zeta wn and N = A - sigma I, N^2 = delta I where delta = (zeta^2 - 1) wn^2, so
    e^{A dt} = e^{sigma dt} (c I + s N) with c = cosh(sqrt(delta) dt), s = sinh(sqrt(delta) dt) / sqrt(delta)
    (cos / sin for delta < 0; series near delta = 0, critical damping). Gamma = (1 - Phi00, -Phi10): the
    equilibrium of x'' = wn^2 (u - x) - 2 zeta wn x' is x = u.
    """
    zw = zeta * wn
    delta = (zeta * zeta - 1.0) * wn * wn
    d2 = delta * dt * dt
    if abs(d2) < 1e-5:            # series: the next terms are below 1e-17 relative
        c = 1.0 + d2 / 2.0 + d2 * d2 / 24.0 + d2 * d2 * d2 / 720.0
        s = dt * (1.0 + d2 / 6.0 + d2 * d2 / 120.0 + d2 * d2 * d2 / 5040.0)
    elif delta > 0.0:
        r = sqrt(delta)
        c, s = cosh(r * dt), sinh(r * dt) / r
    else:
        r = sqrt(-delta)
        c, s = cos(r * dt), sin(r * dt) / r
    e = exp(-zw * dt)
    p00, p01 = e * (c + s * zw), e * s
    p10, p11 = -e * s * wn * wn, e * (c - s * zw)
    return ((p00, p01), (p10, p11)), (1.0 - p00, -p10)


class QuaternionCommandFilter:
    """Filters q_c; returns (q_c filtered, q_c' filtered, omega_c in the command frame)."""

    __slots__ = ("phi", "gam", "x", "xd", "wn", "zeta", "dt")

    def __init__(self, wn: float, zeta: float, dt: float):
        self.wn, self.zeta, self.dt = wn, zeta, dt
        self.phi, self.gam = discretise_second_order(wn, zeta, dt)
        self.reset()

    def set_dt(self, dt: float):
        """Re-discretise for a step of ``dt`` s (realtime: the measured period): exact ZOH for that dt, in
        closed form (:func:`discretise_second_order`); nothing is kept per dt (a cache of measured periods grows)."""
        if dt == self.dt:
            return
        self.phi, self.gam = discretise_second_order(self.wn, self.zeta, dt)
        self.dt = dt

    def reset(self):
        self.x: tuple | None = None
        self.xd = (0.0, 0.0, 0.0, 0.0)

    def output(self):
        x, xd = self.x, self.xd
        if x is None:
            raise ValueError("the command filter has no state before its first step()")
        n = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
        q = (x[0] / n, x[1] / n, x[2] / n, x[3] / n)
        d = (xd[0] / n, xd[1] / n, xd[2] / n, xd[3] / n)
        r = q[0] * d[0] + q[1] * d[1] + q[2] * d[2] + q[3] * d[3]
        qd = (d[0] - r * q[0], d[1] - r * q[1], d[2] - r * q[2], d[3] - r * q[3])
        return q, qd, body_rate_from_quat_rate(q, qd)

    def step(self, u):
        """Take the raw command u (unit quaternion); return the filter output *before* this update.

        The first call initialises the filter at u with zero rate. The output at step k is the
        state at step k (no direct feed-through), then the state advances with input u.
        """
        x = self.x
        if x is None:
            self.x = tuple(u)
            self.xd = (0.0, 0.0, 0.0, 0.0)
            x = self.x
        elif u[0] * x[0] + u[1] * x[1] + u[2] * x[2] + u[3] * x[3] < 0.0:
            u = (-u[0], -u[1], -u[2], -u[3])   # same rotation, nearest hemisphere
        out = self.output()
        (p00, p01), (p10, p11) = self.phi
        g0, g1 = self.gam
        xd = self.xd
        self.x = (p00 * x[0] + p01 * xd[0] + g0 * u[0], p00 * x[1] + p01 * xd[1] + g0 * u[1],
                  p00 * x[2] + p01 * xd[2] + g0 * u[2], p00 * x[3] + p01 * xd[3] + g0 * u[3])
        self.xd = (p10 * x[0] + p11 * xd[0] + g1 * u[0], p10 * x[1] + p11 * xd[1] + g1 * u[1],
                   p10 * x[2] + p11 * xd[2] + g1 * u[2], p10 * x[3] + p11 * xd[3] + g1 * u[3])
        return out
