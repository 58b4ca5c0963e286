# SPDX-License-Identifier: Apache-2.0
"""The 'Observer' baseline's estimator: the classic nonlinear disturbance observer (refs. [11, 18, 33]).

For x' = f(x, u) + d:  d^ = xi + L x,  xi' = -L xi - L (L x + f(x, u)).  Then d^' = L (d - d^),
so with L = 1/alpha it is the first-order dynamics estimator (eqs. 12-14) exactly, also in
discrete time with the exact zero-order-hold update used here (see test_baselines). The paper's
comparison (L_p = 0.6, L_a = 2 vs alpha = 0.25) is therefore one of bandwidths.

Same interface as :class:`vtolft_ros.core.estimator.DynamicsEstimator3`: ``estimate(x)`` then
``update(x, f_neg)`` where ``f_neg = -f(x, u)`` (the input the dynamics estimator filters).

Discretisation: xi is updated exactly (zero-order hold) with decay a = exp(-L dt), and the gain on
x is the discrete c = (1 - a)/dt (-> L as dt -> 0), as in the dynamics estimator; then
d^_{k+1} = a d^_k + (1 - a) d_k exactly.
"""

from math import exp


class DisturbanceObserver3:
    __slots__ = ("L", "gain", "decay", "xi")

    def __init__(self, gain: float, dt: float):
        self.L = gain
        self.set_dt(dt)
        self.reset()

    def set_dt(self, dt: float):
        """Re-discretise for a step of ``dt`` s (realtime: the measured period; exact ZOH for any dt > 0)."""
        self.decay = exp(-self.L * dt)
        self.gain = (1.0 - self.decay) / dt     # the discrete L on x

    def reset(self):
        self.xi = (0.0, 0.0, 0.0)

    def estimate(self, x):
        L, xi = self.gain, self.xi
        return (xi[0] + L * x[0], xi[1] + L * x[1], xi[2] + L * x[2])

    def update(self, x, f_neg):
        # exact ZOH step of xi' = -L xi - L (L x + f) = -L xi + L (f_neg - L x)
        a, L, xi = self.decay, self.gain, self.xi
        b = 1.0 - a
        self.xi = tuple(a * xi[i] + b * (f_neg[i] - L * x[i]) for i in range(3))
