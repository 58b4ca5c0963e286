# SPDX-License-Identifier: Apache-2.0
"""Reference trajectories with analytic p0, p0', p0'' (world ENU, m, m/s, m/s^2).

- ``circle``: p0 = c + [r cos(w t + phi), r sin(w t + phi), h (1 - exp(-k t))] — the paper's
  simulation (r = 5, w = 0.2, h = 5, k = 0.1) and experiment (r = 0.5, w = 0.5, h = 1, k = 0.5).
- ``hover``: p0 = c + [0, 0, h (1 - exp(-k t))] (k = 0 means fixed at c + [0, 0, h]).
- ``figure_eight``: p0 = c + [a sin(w t), (a/2) sin(2 w t), h (1 - exp(-k t))].
"""

from __future__ import annotations

from math import cos, exp, sin, sqrt

from ..errors import ConfigError


class Trajectory:
    kind = "base"

    def __init__(self, center=(0.0, 0.0, 0.0), climb_height=0.0, climb_rate=0.0):
        self.c = tuple(float(x) for x in center)
        self.h = float(climb_height)
        self.k = float(climb_rate)

    def _z(self, t):
        if self.k <= 0.0:
            return self.c[2] + self.h, 0.0, 0.0
        e = exp(-self.k * t)
        return self.c[2] + self.h * (1.0 - e), self.h * self.k * e, -self.h * self.k * self.k * e

    def __call__(self, t):
        raise NotImplementedError

    def a0_bar(self, duration: float, samples: int = 4001) -> float:
        """sup |p0''| over [0, duration] (Assumption 1), sampled densely (exact for the bundled shapes)."""
        accs = (self(duration * i / (samples - 1))[2] for i in range(samples))
        return max([0.0, *(sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) for a in accs)])


class Circle(Trajectory):
    kind = "circle"

    def __init__(self, radius=1.0, omega=0.5, phase=0.0, **kw):
        super().__init__(**kw)
        self.r, self.w, self.phi = float(radius), float(omega), float(phase)

    def __call__(self, t):
        r, w = self.r, self.w
        a = w * t + self.phi
        ca, sa = cos(a), sin(a)
        z, zd, zdd = self._z(t)
        return ((self.c[0] + r * ca, self.c[1] + r * sa, z), (-r * w * sa, r * w * ca, zd),
                (-r * w * w * ca, -r * w * w * sa, zdd))


class Hover(Trajectory):
    kind = "hover"

    def __call__(self, t):
        z, zd, zdd = self._z(t)
        return ((self.c[0], self.c[1], z), (0.0, 0.0, zd), (0.0, 0.0, zdd))


class FigureEight(Trajectory):
    kind = "figure_eight"

    def __init__(self, amplitude=1.0, omega=0.5, **kw):
        super().__init__(**kw)
        self.a, self.w = float(amplitude), float(omega)

    def __call__(self, t):
        a, w = self.a, self.w
        s1, c1 = sin(w * t), cos(w * t)
        s2, c2 = sin(2 * w * t), cos(2 * w * t)
        z, zd, zdd = self._z(t)
        return ((self.c[0] + a * s1, self.c[1] + 0.5 * a * s2, z), (a * w * c1, a * w * c2, zd),
                (-a * w * w * s1, -2 * a * w * w * s2, zdd))


TRAJECTORIES = {cls.kind: cls for cls in (Circle, Hover, FigureEight)}
_KEYS = {"circle": {"radius", "omega", "phase"}, "hover": set(), "figure_eight": {"amplitude", "omega"}}
_COMMON = {"center", "climb_height", "climb_rate"}


def make_trajectory(spec: object, where: str = "trajectory") -> Trajectory:
    """Build a trajectory from ``{type: circle, radius: ..., ...}``; unknown keys are errors."""
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConfigError(f"{where}: expected a mapping with 'type' (one of {', '.join(TRAJECTORIES)})")
    kind = spec["type"]
    if kind not in TRAJECTORIES:
        raise ConfigError(f"{where}: unknown trajectory type {kind!r}; choose one of {', '.join(TRAJECTORIES)}")
    keys = set(spec) - {"type"}
    unknown = sorted(keys - _KEYS[kind] - _COMMON)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)} for type {kind}; "
                          f"known: {', '.join(sorted(_KEYS[kind] | _COMMON))}")
    kwargs = {}
    for k in keys:
        v = spec[k]
        if k == "center":
            if not isinstance(v, (list, tuple)) or len(v) != 3 or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                raise ConfigError(f"{where}.center: expected [x, y, z] in m, got {v!r}")
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}.{k}: expected a number, got {v!r}")
        elif k in ("climb_rate",) and v < 0:
            raise ConfigError(f"{where}.{k}: must be >= 0, got {v}")
        kwargs[k] = v
    return TRAJECTORIES[kind](**kwargs)
