# SPDX-License-Identifier: Apache-2.0
"""Rotor mixer of Remark 1: exact inverse of the thrust/torque map, per-rotor saturation.

Forward map (rotor thrusts f_i in N to body wrench), with l the arm length and C the yaw moment
per newton of thrust (metres, see PAPER_NOTES)::

    T     = f1 + f2 + f3 + f4
    tau_x = l (f4 - f2)
    tau_y = l (f1 - f3)
    tau_z = C (f1 - f2 + f3 - f4)

So rotor 1 sits on the body -x arm, 2 on -y, 3 on +x, 4 on +y (body FLU); rotors 1 and 3 make a
positive yaw reaction moment.
"""


def wrench_from_thrusts(f, l, c):
    """(T, (tau_x, tau_y, tau_z)) from the four rotor thrusts (Remark 1)."""
    f1, f2, f3, f4 = f
    return f1 + f2 + f3 + f4, (l * (f4 - f2), l * (f1 - f3), c * (f1 - f2 + f3 - f4))


def thrusts_from_wrench(thrust, tau, l, c):
    """Exact inverse of :func:`wrench_from_thrusts` (no saturation)."""
    a = 0.5 * (thrust + tau[2] / c)      # f1 + f3
    b = 0.5 * (thrust - tau[2] / c)      # f2 + f4
    ty = tau[1] / l
    tx = tau[0] / l
    return (0.5 * (a + ty), 0.5 * (b - tx), 0.5 * (a - ty), 0.5 * (b + tx))


def saturate(f, f_max):
    """Clip each rotor thrust to [0, f_max]."""
    a, b, c, d = f
    return (0.0 if a < 0.0 else (f_max if a > f_max else a), 0.0 if b < 0.0 else (f_max if b > f_max else b),
            0.0 if c < 0.0 else (f_max if c > f_max else c), 0.0 if d < 0.0 else (f_max if d > f_max else d))


class Mixer:
    """Wrench -> saturated rotor thrust commands. Knows nothing of faults (passive scheme)."""

    __slots__ = ("l", "c", "f_max")

    def __init__(self, arm_length: float, yaw_moment_coeff: float, rotor_thrust_max: float):
        self.l, self.c, self.f_max = arm_length, yaw_moment_coeff, rotor_thrust_max

    def mix(self, thrust, tau):
        return saturate(thrusts_from_wrench(thrust, tau, self.l, self.c), self.f_max)
