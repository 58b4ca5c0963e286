"""Fault and wind schedules: piecewise tables (the paper's Tables 1, 3, 5) with optional ramps.

A schedule is a list of entries ``{t: start time (s), value: [...], ramp: seconds (default 0)}``.
At ``t`` the value starts moving linearly from the previous value to ``value`` over ``ramp``
seconds (0 = a step). :meth:`Schedule.events` turns it into piecewise-constant events
(time, value), ramps sampled every ``ramp_step`` seconds; the in-process simulation and the ROS 2
orchestrator both play exactly these events, so both runs see the same inputs.
"""

from __future__ import annotations

import math

from ..errors import ConfigError


def validate_fault(v, where="fault") -> tuple:
    """A fault vector: 4 finite loss-of-effectiveness values 0 <= v_i < 1."""
    if not isinstance(v, (list, tuple)) or len(v) != 4:
        raise ConfigError(f"{where}: expected 4 loss-of-effectiveness values [v1, v2, v3, v4], got {v!r}")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ConfigError(f"{where}[{i}]: expected a number in [0, 1), got {x!r}")
        if not 0.0 <= x < 1.0:
            raise ConfigError(f"{where}[{i}] = {x}: loss of effectiveness must be in [0, 1) (0 = healthy; "
                              "1 = a dead rotor, outside the paper's scope)")
        out.append(float(x))
    return tuple(out)


def validate_wind(w, where="wind", limit=50.0) -> tuple:
    """A wind vector: 3 finite values (m/s, world), each |w_i| <= limit."""
    if not isinstance(w, (list, tuple)) or len(w) != 3:
        raise ConfigError(f"{where}: expected [wx, wy, wz] in m/s, got {w!r}")
    out = []
    for i, x in enumerate(w):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ConfigError(f"{where}[{i}]: expected a finite number (m/s), got {x!r}")
        if abs(x) > limit:
            raise ConfigError(f"{where}[{i}] = {x} m/s: beyond the {limit} m/s this simulator accepts")
        out.append(float(x))
    return tuple(out)


class Schedule:
    def __init__(self, entries, initial, validate, where, ramp_step=0.05):
        self.where = where
        self.ramp_step = ramp_step
        self.initial = validate(list(initial), f"{where} initial")
        self.entries = []
        last_t = -math.inf
        for i, e in enumerate(entries or []):
            w = f"{where}[{i}]"
            if not isinstance(e, dict):
                raise ConfigError(f"{w}: expected {{t: seconds, value: [...], ramp: seconds}}, got {e!r}")
            unknown = sorted(set(e) - {"t", "value", "ramp"})
            if unknown:
                raise ConfigError(f"{w}: unknown key(s) {', '.join(unknown)}; known: t, value, ramp")
            if "t" not in e or "value" not in e:
                raise ConfigError(f"{w}: needs 't' (s) and 'value'")
            t, ramp = e["t"], e.get("ramp", 0.0)
            for k, x in (("t", t), ("ramp", ramp)):
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < 0:
                    raise ConfigError(f"{w}.{k}: expected a number >= 0 (s), got {x!r}")
            if t < last_t:
                raise ConfigError(f"{w}.t = {t}: entries must be in time order (previous t = {last_t})")
            last_t = t
            self.entries.append((float(t), validate(e["value"], f"{w}.value"), float(ramp)))

    def events(self):
        """Piecewise-constant (time, value) events, starting with (0, initial)."""
        out = [(0.0, self.initial)]
        cur = self.initial
        for i, (t, val, ramp) in enumerate(self.entries):
            t_next = self.entries[i + 1][0] if i + 1 < len(self.entries) else math.inf
            if ramp <= 0.0:
                out.append((t, val))
                cur = val
            else:
                # a ramp is cut off where the next entry starts; that entry starts from the value reached
                n = max(1, int(math.ceil(ramp / self.ramp_step)))
                for j in range(1, n + 1):
                    tj = t + ramp * (j - 1) / n
                    if tj >= t_next - 1e-12:
                        break
                    a = j / n
                    out.append((tj, tuple(c + a * (v - c) for c, v in zip(cur, val))))
                cur = out[-1][1]
        # merge events at the same time (last wins), keep order
        merged = []
        for t, v in out:
            if merged and abs(merged[-1][0] - t) < 1e-12:
                merged[-1] = (t, v)
            else:
                merged.append((t, v))
        return merged

    def value_at(self, t):
        val = self.initial
        for te, v in self.events():
            if te <= t + 1e-12:
                val = v
            else:
                break
        return val
