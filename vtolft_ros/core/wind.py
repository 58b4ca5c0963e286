"""Wind: a mean wind (set by a schedule or at run time) plus optional seeded Dryden turbulence.

The paper's wind model (its ref. [34]) is not available (PAPER_NOTES); wind acts through the
plant's air-relative drag. Turbulence: the first-order (longitudinal-form) Dryden shaping filter
of MIL-F-8785C applied independently per axis, H(s) = sigma sqrt(2 L/(pi V)) / (1 + (L/V) s),
discretised exactly: x+ = a x + sigma sqrt(1 - a^2) n, a = exp(-V dt / L), n ~ N(0, 1). This keeps
each axis's variance sigma^2 and correlation length L at airspeed V. The lateral/vertical Dryden
forms are second order; using the first-order form for all axes is a documented simplification.
"""

from __future__ import annotations

import numpy as np
from dataclasses import dataclass
from math import exp, sqrt


@dataclass(frozen=True)
class TurbulenceParams:
    """Dryden turbulence: intensities sigma (m/s, world x/y/z), scales L (m), airspeed V (m/s), seed."""
    sigma: tuple = (0.0, 0.0, 0.0)
    length_scale: tuple = (200.0, 200.0, 50.0)
    airspeed: float = 4.0
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return any(s > 0 for s in self.sigma)


class Turbulence:
    """Seeded first-order Dryden generator, one sample per plant step."""

    def __init__(self, params: TurbulenceParams, dt: float):
        self.params = params
        self.enabled = params.enabled
        self.a = tuple(exp(-max(params.airspeed, 1e-3) * dt / L) for L in params.length_scale)
        self.b = tuple(s * sqrt(1.0 - a * a) for s, a in zip(params.sigma, self.a))
        self.rng = np.random.default_rng(params.seed)
        self._noise = []
        self._i = 0
        # start in the stationary distribution
        self.x = tuple(s * n for s, n in zip(params.sigma, self._normals())) if self.enabled else (0.0, 0.0, 0.0)

    def _normals(self):
        """Three standard normal samples (drawn from the seeded generator in blocks, for speed)."""
        i = self._i
        if i + 3 > len(self._noise):
            self._noise = self.rng.standard_normal(3 * 4096).tolist()
            i = 0
        self._i = i + 3
        return self._noise[i:i + 3]

    def sample(self):
        """The current turbulence velocity; then advance one step."""
        x = self.x
        if self.enabled:
            n0, n1, n2 = self._normals()
            a, b = self.a, self.b
            self.x = (a[0] * x[0] + b[0] * n0, a[1] * x[1] + b[1] * n1, a[2] * x[2] + b[2] * n2)
        return x


class WindField:
    """Mean wind (settable) + turbulence: ``step()`` gives the wind for the next plant step."""

    def __init__(self, turbulence: TurbulenceParams, dt: float, mean=(0.0, 0.0, 0.0)):
        self.mean = tuple(mean)
        self.turbulence = Turbulence(turbulence, dt)

    def set_mean(self, mean):
        self.mean = tuple(float(x) for x in mean)

    def step(self):
        t = self.turbulence.sample()
        m = self.mean
        return (m[0] + t[0], m[1] + t[1], m[2] + t[2])
