# SPDX-License-Identifier: Apache-2.0
"""Position loop of the paper: bounded force command (11), estimator (12)-(14), thrust (15), extraction (17).

Frames: world ENU, z up; gravity -g e3. Inputs p, v (world, m and m/s), reference p0, p0', p0''.
Output: command attitude q_c (world <- body, zero yaw), collective thrust T0 (N), force command
u0 (m/s^2, world) and the estimate u_u^ (m/s^2, world).

The estimator is a plug-in (composition, not a branch in the law): the proposed controller uses
:class:`~vtolft_ros.core.estimator.DynamicsEstimator3`, the 'observer' baseline a
:class:`~vtolft_ros.core.observer.DisturbanceObserver3`, the 'nonsingular' baseline none.
"""

from math import sqrt

from .saturation import smooth_saturation as _F


class PositionOutput(tuple):
    """(q_c, thrust, u0, u_hat, singular) — a light named tuple."""
    __slots__ = ()
    q_c = property(lambda s: s[0])
    thrust = property(lambda s: s[1])
    u0 = property(lambda s: s[2])
    u_hat = property(lambda s: s[3])
    singular = property(lambda s: s[4])


def extract_attitude(u0):
    """Command quaternion from the force command, eq. (17) (zero yaw).

    q_c0 = sqrt((1 + u0z/|u0|)/2), q_cr = [-u0y, u0x, 0] / (2 |u0| q_c0), so R(q_c) e3 = u0/|u0|.
    Returns (q_c, singular); ``singular`` is True when u0 is in the set Z of (17) (pointing
    straight down or zero), in which case level attitude is returned.
    """
    n = sqrt(u0[0] * u0[0] + u0[1] * u0[1] + u0[2] * u0[2])
    if n <= 0.0:
        return (1.0, 0.0, 0.0, 0.0), True
    c = (1.0 + u0[2] / n) * 0.5
    if c <= 1e-12:
        return (1.0, 0.0, 0.0, 0.0), True
    q0 = sqrt(c)
    k = 1.0 / (2.0 * n * q0)
    return (q0, -u0[1] * k, u0[0] * k, 0.0), False


class ProposedPositionController:
    """Force command (11) with smooth saturation F_{u_bar, delta_u_bar} of the estimate."""

    def __init__(self, vehicle, gains, estimator=None):
        self.m = vehicle.mass
        self.g = vehicle.gravity
        self.k1 = tuple(gains.k1)
        self.k2 = tuple(gains.k2)
        self.u_bar = gains.u_bar
        self.du_bar = gains.delta_u_bar
        self.estimator = estimator

    def reset(self):
        if self.estimator is not None:
            self.estimator.reset()

    def set_dt(self, dt: float):
        """The next step's period (s): realtime mode gives the measured one (the estimator's
        discretisation stays exact); lockstep never calls it (1 / rate_hz)."""
        if self.estimator is not None:
            self.estimator.set_dt(dt)

    def step(self, p, v, p0, p0d, p0dd) -> PositionOutput:
        k1, k2, g = self.k1, self.k2, self.g
        pe = (p[0] - p0[0], p[1] - p0[1], p[2] - p0[2])
        ve = (v[0] - p0d[0], v[1] - p0d[1], v[2] - p0d[2])
        z = (ve[0] + k1[0] * pe[0], ve[1] + k1[1] * pe[1], ve[2] + k1[2] * pe[2])
        nz = 1.0 / sqrt(1.0 + z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
        nv = 1.0 / sqrt(1.0 + ve[0] * ve[0] + ve[1] * ve[1] + ve[2] * ve[2])
        est = self.estimator
        if est is not None:
            uh = est.estimate(ve)                                           # (12)
            a, b = self.u_bar, self.du_bar
            fu = (_F(uh[0], a, b), _F(uh[1], a, b), _F(uh[2], a, b))
        else:
            uh = fu = (0.0, 0.0, 0.0)
        u0 = (p0dd[0] - k2[0] * (z[0] * nz + ve[0] * nv) - fu[0],          # (11)
              p0dd[1] - k2[1] * (z[1] * nz + ve[1] * nv) - fu[1],
              g + p0dd[2] - k2[2] * (z[2] * nz + ve[2] * nv) - fu[2])
        if est is not None:
            est.update(ve, (p0dd[0] - u0[0], p0dd[1] - u0[1], g + p0dd[2] - u0[2]))  # (13), (14)
        thrust = self.m * sqrt(u0[0] * u0[0] + u0[1] * u0[1] + u0[2] * u0[2])      # (15)
        qc, singular = extract_attitude(u0)                                          # (17)
        return PositionOutput((qc, thrust, u0, uh, singular))
