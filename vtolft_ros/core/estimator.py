# SPDX-License-Identifier: Apache-2.0
"""First-order-filter dynamics estimator (eqs. 12-14 and 25-27), discretised exactly.

For a system x' = f + d with known f and unknown d, filter x and -f through alpha y' + y = input
(eqs. 13-14 / 26-27: the second filter's input is g e3 + p0'' - u0, i.e. minus the known part);
then d^ = (x - y_x)/alpha + y_f is the first-order-filtered d (alpha d^' + d^ = d).

Discretisation: each filter is updated exactly (zero-order hold), y += beta (input - y) with
beta = 1 - exp(-dt/alpha), and the continuous 1/alpha of eq. (12) becomes beta/dt (-> 1/alpha as
dt -> 0). With that factor the discrete estimate is exactly the discrete first-order filter of the
disturbance, d^_{k+1} = (1 - beta) d^_k + beta d_k with d_k = (x_{k+1} - x_k)/dt - f_k; with 1/alpha
it would leak about dt/(2 alpha) of x' (1.7 % at 120 Hz, alpha = 0.25 s).

The estimate at step k is formed from the filter states *before* they take in step k's inputs, so
there is no algebraic loop with the control that uses it (the control is an input of y_f).
"""

from math import exp


class DynamicsEstimator3:
    """Three-axis dynamics estimator d^ = (x - y_x)/alpha + y_f with zero initial filter states."""

    __slots__ = ("alpha", "beta", "gain", "yx", "yf")

    def __init__(self, alpha: float, dt: float):
        self.alpha = alpha
        self.set_dt(dt)
        self.reset()

    def set_dt(self, dt: float):
        """Re-discretise for a step of ``dt`` s (realtime: the measured period; exact for any dt > 0)."""
        self.beta = 1.0 - exp(-dt / self.alpha)
        self.gain = self.beta / dt          # the discrete 1/alpha of eq. (12)

    def reset(self):
        self.yx = (0.0, 0.0, 0.0)
        self.yf = (0.0, 0.0, 0.0)

    def estimate(self, x):
        """d^ for the current x, from the current filter states (eq. 12 / 25)."""
        c, yx, yf = self.gain, self.yx, self.yf
        return ((x[0] - yx[0]) * c + yf[0], (x[1] - yx[1]) * c + yf[1], (x[2] - yx[2]) * c + yf[2])

    def update(self, x, f):
        """Advance the filters one step with inputs x and f = minus the known dynamics (eqs. 13-14 / 26-27)."""
        b, yx, yf = self.beta, self.yx, self.yf
        self.yx = (yx[0] + b * (x[0] - yx[0]), yx[1] + b * (x[1] - yx[1]), yx[2] + b * (x[2] - yx[2]))
        self.yf = (yf[0] + b * (f[0] - yf[0]), yf[1] + b * (f[1] - yf[1]), yf[2] + b * (f[2] - yf[2]))
