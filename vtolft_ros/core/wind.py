# SPDX-License-Identifier: Apache-2.0
"""Wind: a mean wind (set by a schedule or at run time) plus optional seeded Dryden turbulence.

The paper's wind model (its ref. [34]) is not available (PAPER_NOTES); wind acts through the
plant's air-relative drag. Turbulence: the first-order (longitudinal-form) Dryden shaping filter
of MIL-F-8785C applied independently per axis, H(s) = sigma sqrt(2 L/(pi V)) / (1 + (L/V) s),
discretised exactly: x+ = a x + sigma sqrt(1 - a^2) n, a = exp(-V dt / L), n ~ N(0, 1). This keeps
each axis's variance sigma^2 and correlation length L at airspeed V. The lateral/vertical Dryden
forms are second order; using the first-order form for all axes is a documented simplification.

Gusts (deterministic functions of sim time t, added to the mean and the turbulence):

- :class:`SineGust`: w_i(t) = a_i + b_i sin(2 pi (t - start) / T_i + phi_i) per world axis i, for
  start <= t < end;
- :class:`OneCosineGust`: the standard discrete "1-cosine" gust (CS-25.341 / FAR 25.341 shape,
  MIL-F-8785C discrete gust): w(t) = (A / 2) (1 - cos(2 pi s / L)) for 0 <= s <= L, s = V (t - start)
  the distance the gust front has travelled past the vehicle at speed V, so it lasts L / V seconds
  and peaks at A (m/s, a world vector) half-way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import exp, sqrt

import numpy as np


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
        self._noise: list[float] = []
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


@dataclass(frozen=True)
class SineGust:
    """a + b sin(2 pi (t - start) / T + phi) per world axis (m/s), active for start <= t < end (s)."""
    amplitude: tuple = (0.0, 0.0, 0.0)     #: b, m/s
    period: tuple = (10.0, 10.0, 10.0)     #: T, s (> 0)
    phase: tuple = (0.0, 0.0, 0.0)         #: phi, rad
    offset: tuple = (0.0, 0.0, 0.0)        #: a, m/s
    start: float = 0.0                     #: s
    end: float = float("inf")              #: s

    def __call__(self, t: float):
        if not self.start <= t < self.end:
            return (0.0, 0.0, 0.0)
        s = t - self.start
        a, b, T, ph = self.offset, self.amplitude, self.period, self.phase
        return tuple(a[i] + b[i] * math.sin(2.0 * math.pi * s / T[i] + ph[i]) for i in range(3))


@dataclass(frozen=True)
class OneCosineGust:
    """Discrete 1-cosine gust: peak ``amplitude`` (m/s, world), gust length ``length`` (m) passing at ``speed`` (m/s)."""
    amplitude: tuple = (0.0, 0.0, 0.0)
    length: float = 10.0
    speed: float = 4.0
    start: float = 0.0

    @property
    def duration(self) -> float:
        return self.length / self.speed

    def __call__(self, t: float):
        s = (t - self.start) * self.speed
        if not 0.0 <= s <= self.length:
            return (0.0, 0.0, 0.0)
        f = 0.5 * (1.0 - math.cos(2.0 * math.pi * s / self.length))
        return tuple(f * a for a in self.amplitude)


def gust_at(gusts, t: float):
    """Sum of the gusts at time t (m/s, world)."""
    gx = gy = gz = 0.0
    for g in gusts:
        x, y, z = g(t)
        gx, gy, gz = gx + x, gy + y, gz + z
    return (gx, gy, gz)


class WindField:
    """Mean wind (settable) + turbulence + gusts: ``step(t)`` gives the wind for the plant step starting at t."""

    def __init__(self, turbulence: TurbulenceParams, dt: float, mean=(0.0, 0.0, 0.0), gusts=()):
        self.mean = tuple(mean)
        self.turbulence = Turbulence(turbulence, dt)
        self.gusts = tuple(gusts)

    def set_mean(self, mean):
        self.mean = tuple(float(x) for x in mean)

    def step(self, t: float = 0.0):
        tb = self.turbulence.sample()
        m = self.mean
        if self.gusts:
            g = gust_at(self.gusts, t)
            return (m[0] + tb[0] + g[0], m[1] + tb[1] + g[1], m[2] + tb[2] + g[2])
        return (m[0] + tb[0], m[1] + tb[1], m[2] + tb[2])
