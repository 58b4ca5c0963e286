# SPDX-License-Identifier: Apache-2.0
"""Fault and wind schedules: piecewise tables (the paper's Tables 1, 3, 5) with optional ramps.

A schedule is a list of entries, in time order, each one of:

- ``{t: start time (s), value: [...], ramp: seconds (default 0)}``: at ``t`` the value starts
  moving linearly from the previous value to ``value`` over ``ramp`` seconds (0 = a step);
- ``{windows: [[on, off], ...], value: [...]}``: intermittent, ``value`` during each listed
  window [on, off) (s), the value in force before the entry outside them;
- ``{t: start (s), value: [...], period: s, duty: 0..1, until: s}``: periodic (a loose
  connector), ``value`` during [t + n period, t + (n + duty) period), the previous value in
  between, up to ``until`` (default: the next entry, or the end of the run).

An intermittent entry ends where the next entry starts; after it the previous value is in force
again. :meth:`Schedule.events` turns the schedule into piecewise-constant events (time, value),
ramps sampled every ``ramp_step`` seconds; the in-process simulation and the ROS 2 orchestrator
both play exactly these events, so both runs see the same inputs.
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


def _seconds(x, label, positive=False):
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < 0 or (positive and x == 0):
        raise ConfigError(f"{label}: expected a number {'>' if positive else '>='} 0 (s), got {x!r}")
    return float(x)


#: most on/off events one intermittent entry may make
MAX_INTERMITTENT_EVENTS = 100_000


class Schedule:
    def __init__(self, entries, initial, validate, where, ramp_step=0.05, horizon=math.inf):
        self.where = where
        self.ramp_step = ramp_step
        self.horizon = float(horizon)
        self.initial = validate(list(initial), f"{where} initial")
        self.entries = []
        #: per entry: None (step/ramp) or the list of [on, off) windows of an intermittent entry
        self.windows = []
        last_t = -math.inf
        keys = {"t", "value", "ramp", "windows", "period", "duty", "until"}
        for i, e in enumerate(entries or []):
            w = f"{where}[{i}]"
            if not isinstance(e, dict):
                raise ConfigError(f"{w}: expected {{t: seconds, value: [...], ramp: seconds}}, {{windows: [[on, off], "
                                  f"...], value: [...]}} or {{t, value, period, duty, until}}, got {e!r}")
            unknown = sorted(map(str, set(e) - keys))
            if unknown:
                raise ConfigError(f"{w}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(keys))}")
            if "value" not in e:
                raise ConfigError(f"{w}: needs 'value'")
            value = validate(e["value"], f"{w}.value")
            #: the windows [(on, off) s], or ("periodic", period s, duty, until s), or None (a step or ramp)
            wins: list[tuple[float, float]] | tuple[str, float, float, float] | None = None
            if "windows" in e:
                if set(e) & {"t", "ramp", "period", "duty", "until"}:
                    raise ConfigError(f"{w}: 'windows' takes only 'value' beside it (the windows give the times)")
                ws = e["windows"]
                if not isinstance(ws, list) or not ws:
                    raise ConfigError(f"{w}.windows: expected a non-empty list of [on, off] times (s), got {ws!r}")
                wins, prev = [], -math.inf
                for j, win in enumerate(ws):
                    if not isinstance(win, (list, tuple)) or len(win) != 2:
                        raise ConfigError(f"{w}.windows[{j}]: expected [on, off] (s), got {win!r}")
                    on, off = (_seconds(x, f"{w}.windows[{j}]") for x in win)
                    if not on < off or on < prev:
                        raise ConfigError(f"{w}.windows[{j}] = [{on}, {off}]: windows need on < off and must not "
                                          f"overlap or go back in time (previous off = {prev})")
                    wins.append((on, off))
                    prev = off
                t, ramp = wins[0][0], 0.0
            elif "period" in e or "duty" in e:
                if "t" not in e or "period" not in e or "duty" not in e:
                    raise ConfigError(f"{w}: a periodic fault needs 't', 'period' (s) and 'duty' (0..1)")
                if "ramp" in e:
                    raise ConfigError(f"{w}: a periodic entry cannot ramp")
                t = _seconds(e["t"], f"{w}.t")
                period = _seconds(e["period"], f"{w}.period", positive=True)
                duty = e["duty"]
                if isinstance(duty, bool) or not isinstance(duty, (int, float)) or not 0.0 < duty < 1.0:
                    raise ConfigError(f"{w}.duty: expected a fraction of the period in (0, 1), got {duty!r}")
                until = _seconds(e["until"], f"{w}.until") if "until" in e else math.inf
                if until <= t:
                    raise ConfigError(f"{w}.until = {until}: must be after t = {t}")
                end = min(until, self.horizon)
                if math.isfinite(end) and (end - t) / period * 2 > MAX_INTERMITTENT_EVENTS:
                    raise ConfigError(f"{w}: period {period} s over {end - t:g} s makes more than "
                                      f"{MAX_INTERMITTENT_EVENTS} on/off events; use a longer period or a shorter span")
                wins = ("periodic", period, float(duty), until)
                ramp = 0.0
            else:
                if "t" not in e:
                    raise ConfigError(f"{w}: needs 't' (s) and 'value'")
                t, ramp = e["t"], e.get("ramp", 0.0)
                for k, x in (("t", t), ("ramp", ramp)):
                    _seconds(x, f"{w}.{k}")
            if t < last_t:
                raise ConfigError(f"{w}.t = {t}: entries must be in time order (previous t = {last_t})")
            last_t = wins[-1][0] if isinstance(wins, list) else t
            self.entries.append((float(t), value, float(ramp)))
            self.windows.append(wins)

    def _windows_of(self, i, t_next):
        """The [on, off) windows of intermittent entry ``i``, cut at ``t_next`` (the next entry)."""
        spec = self.windows[i]
        if spec[0] == "periodic":
            _, period, duty, until = spec
            t0 = self.entries[i][0]
            end = min(until, t_next, self.horizon)
            if not math.isfinite(end):
                raise ConfigError(f"{self.where}[{i}]: a periodic entry needs 'until' when the schedule has no end")
            out, n = [], 0
            while True:
                on = t0 + n * period
                if on >= end - 1e-12:
                    break
                out.append((on, min(on + duty * period, end)))
                n += 1
            return out
        return [(on, min(off, t_next)) for on, off in spec if on < t_next - 1e-12]

    def events(self):
        """Piecewise-constant (time, value) events, starting with (0, initial)."""
        out = [(0.0, self.initial)]
        cur = self.initial
        for i, (t, val, ramp) in enumerate(self.entries):
            t_next = self.entries[i + 1][0] if i + 1 < len(self.entries) else math.inf
            if self.windows[i] is not None:
                off_value = cur
                for on, off in self._windows_of(i, t_next):
                    out.append((on, val))
                    out.append((off, off_value))
                # cur (the value in force after the entry) stays the previous value
            elif ramp <= 0.0:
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
        return _last_per_time(out)

    def value_at(self, t):
        val = self.initial
        for te, v in self.events():
            if te <= t + 1e-12:
                val = v
            else:
                break
        return val


def schedule_plan(scenario):
    """What a run plays on the fault and wind topics: the scenario's events ``(t s, "fault"|"wind", value)``
    sorted by time, and the plant's lockstep input barriers ``(t s, cumulative number of events up to t)``."""
    ev = [(t, "fault", v) for t, v in scenario.fault_events()] + [(t, "wind", v) for t, v in scenario.wind_events()]
    ev.sort(key=lambda e: (e[0], e[1]))
    return ev, _last_per_time((t, n) for n, (t, _k, _v) in enumerate(ev, 1))


def _last_per_time(pairs) -> list:
    """(t, x) pairs in time order, those at the same time (within 1e-12 s) merged into the last of them."""
    merged: list = []
    for t, x in pairs:
        if merged and abs(merged[-1][0] - t) < 1e-12:
            merged[-1] = (t, x)
        else:
            merged.append((t, x))
    return merged
