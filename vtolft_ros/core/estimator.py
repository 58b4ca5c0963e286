"""First-order-filter dynamics estimator (eqs. 12-14 and 25-27), discretised exactly.

For a system x' = f_known + d with unknown d, filter x and f_known through alpha y' + y = input;
then d^ = (x - y_x)/alpha + y_f is the first-order-filtered d (alpha d^' + d^ = d). Each filter is
updated with the exact zero-order-hold discretisation y += (1 - exp(-dt/alpha)) (input - y).

The estimate at step k is formed from the filter states *before* they take in step k's inputs, so
there is no algebraic loop with the control that uses it (the control is an input of y_f).
"""

from math import exp


class DynamicsEstimator3:
    """Three-axis dynamics estimator d^ = (x - y_x)/alpha + y_f with zero initial filter states."""

    __slots__ = ("alpha", "beta", "yx", "yf")

    def __init__(self, alpha: float, dt: float):
        self.alpha = alpha
        self.beta = 1.0 - exp(-dt / alpha)
        self.reset()

    def reset(self):
        self.yx = (0.0, 0.0, 0.0)
        self.yf = (0.0, 0.0, 0.0)

    def estimate(self, x):
        """d^ for the current x, from the current filter states (eq. 12 / 25)."""
        a, yx, yf = self.alpha, self.yx, self.yf
        return ((x[0] - yx[0]) / a + yf[0], (x[1] - yx[1]) / a + yf[1], (x[2] - yx[2]) / a + yf[2])

    def update(self, x, f):
        """Advance the filters one step with inputs x and f (eqs. 13-14 / 26-27)."""
        b, yx, yf = self.beta, self.yx, self.yf
        self.yx = (yx[0] + b * (x[0] - yx[0]), yx[1] + b * (x[1] - yx[1]), yx[2] + b * (x[2] - yx[2]))
        self.yf = (yf[0] + b * (f[0] - yf[0]), yf[1] + b * (f[1] - yf[1]), yf[2] + b * (f[2] - yf[2]))
