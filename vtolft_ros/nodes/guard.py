# SPDX-License-Identifier: Apache-2.0
"""Input validation of every subscribed topic, per-topic rejection counters, output checks.

Every message a node takes in goes through one of the ``check_*`` functions below before it can
change anything. They are O(1): a handful of chained comparisons ``-L < x < L`` (False for NaN and
+-Inf, so one test covers "finite" and "in range") and, for quaternions, the squared norm. An
accepted message is returned unchanged (the values the in-process loop would use, so lockstep
stays bit-identical); a rejected one raises :class:`Rejected` with a reason naming the field, the
value and the rule, and the caller keeps the last good value in force.

The rules, per topic, are the table of docs/what_happens_when.md (limits below, with their units).
Time sanity: a stamp more than a bounded tolerance ahead of the receiver's own sim clock is rejected
(:func:`check_not_ahead`), so a publisher on another clock (``use_sim_time:=false``) or a spoofed
far-future stamp can never become "the value in force" and lock out the real messages.

:class:`InputGuard` counts rejections per topic (total and since the last diagnostics period),
logs a warning naming the topic and the value, throttled per topic (2 s), and renders the counters
as diagnostics KeyValues with level WARN while rejections occurred in the last period.
"""

from __future__ import annotations

import math
import time

from ..core.quaternion import rotate

POS_LIMIT = 1e4      # m
VEL_LIMIT = 1e3      # m/s
RATE_LIMIT = 1e3     # rad/s
QUAT_TOL = 1e-3      # | |q| - 1 | beyond which a quaternion is rejected
QUAT_EXACT = 1e-9    # | |q| - 1 | up to which it is used unchanged
WIND_LIMIT = 50.0    # m/s, as core.schedule.validate_wind
REF_POS_LIMIT = 1e4
REF_VEL_LIMIT = 100.0
THROTTLE_S = 2.0
#: how far (sim s) an input's stamp may be ahead of the receiving node's sim clock. The plant owns sim
#: time, so nothing real is ever ahead of it (its inputs are stamped with the senders' copies of
#: /clock): PLANT tolerance. The controllers' clock is the last /clock they processed, which lags the
#: odometry stamps by up to one /clock period (lockstep 25 ms) plus delivery: CONTROLLER tolerance,
#: wider in lockstep where /clock goes out at 40 Hz. Both are below the realtime timeouts
#: (odometry_timeout 0.5 s, cmd_timeout 0.5 s), so a stamp inside the window cannot trigger them.
FUTURE_TOL_PLANT_S = 0.05
FUTURE_TOL_CONTROLLER_S = {"realtime": 0.25, "lockstep": 1.0}
#: scheduled inputs (the orchestrator's fault/wind schedule) carry this marker: the fault's
#: ``layout.dim[0].label``, the wind's ``header.frame_id`` (:data:`SCHEDULE_WIND_FRAME`); only marked
#: messages count towards the lockstep input barriers, so extra user messages never shift the schedule
SCHEDULE_MARK = "vtolft_schedule"
SCHEDULE_WIND_FRAME = "world/" + SCHEDULE_MARK
#: more than this many fault/wind messages in one 1 s (sim) diagnostics period is reported as a flood
FLOOD_PER_PERIOD = 100

OK, WARN, ERROR = 0, 1, 2


class Rejected(Exception):
    """An input message failed validation; ``str(exc)`` is the reason (field, value, rule)."""


def _fmt(v) -> str:
    try:
        return f"{v:.6g}"
    except (TypeError, ValueError):
        return repr(v)


def _reject_first(names, values, ok, rule: str):
    """Rejected for the first of ``values`` (named ``names``) for which ``ok`` is false: "name = value"
    followed by ``rule`` if the value is finite, else "not a finite number"."""
    for n, x in zip(names, values):
        if not ok(x):
            if math.isfinite(x):
                raise Rejected(f"{n} = {_fmt(x)}{rule}")
            raise Rejected(f"{n} = {_fmt(x)}: not a finite number")


def _check_limits(names, values, lim, unit):
    """Rejected for the first of ``values`` (named ``names``) outside [-lim, lim] or not finite."""
    _reject_first(names, values, lambda x: -lim <= x <= lim, f" {unit}: beyond the plausible limit {lim:g} {unit}")


def check_stamp(s, name="header.stamp") -> int:
    """Stamp -> integer ns; rejects an invalid nanosec field."""
    ns = s.nanosec
    if ns >= 1_000_000_000:
        raise Rejected(f"{name}.nanosec = {ns}: must be < 1e9")
    return s.sec * 1_000_000_000 + ns


def check_not_ahead(s_ns: int, now_ns: int, tol_s: float, clock: str = "this node's sim clock") -> None:
    """Reject a stamp more than ``tol_s`` ahead of ``now_ns`` (the receiver's sim time, ns)."""
    if s_ns - now_ns > tol_s * 1e9:
        raise Rejected(f"stamp {s_ns * 1e-9:.6f} s is {(s_ns - now_ns) * 1e-9:.6g} s ahead of {clock} "
                       f"({now_ns * 1e-9:.6f} s; tolerance {tol_s:g} s): a publisher on another clock "
                       "(use_sim_time:=false?) or a spoofed stamp; ignored, so it cannot lock out the real messages")


def check_quaternion(w, x, y, z, name="quaternion"):
    """(q, renormalised) for a scalar-first quaternion; see the module docstring for the rule."""
    n2 = w * w + x * x + y * y + z * z
    if -2 * QUAT_EXACT <= n2 - 1.0 <= 2 * QUAT_EXACT:
        return (w, x, y, z), False
    _check_limits((f"{name}.w", f"{name}.x", f"{name}.y", f"{name}.z"), (w, x, y, z), 1e300, "")
    n = math.sqrt(n2) if math.isfinite(n2) else math.inf
    if not abs(n - 1.0) <= QUAT_TOL:
        raise Rejected(f"{name} = ({_fmt(w)}, {_fmt(x)}, {_fmt(y)}, {_fmt(z)}) has norm {_fmt(n)}: not a unit "
                       f"quaternion (renormalised only within {QUAT_TOL:g} of 1)")
    return (w / n, x / n, y / n, z / n), True


def check_odometry(m):
    """(p, v_world, q, w_body, renormalised) from Odometry, as convert.from_odometry, or Rejected."""
    pp = m.pose.pose.position
    tl = m.twist.twist.linear
    ta = m.twist.twist.angular
    px, py, pz = pp.x, pp.y, pp.z
    vx, vy, vz = tl.x, tl.y, tl.z
    wx, wy, wz = ta.x, ta.y, ta.z
    P, V, R = POS_LIMIT, VEL_LIMIT, RATE_LIMIT
    if not (-P <= px <= P and -P <= py <= P and -P <= pz <= P):
        _check_limits(("pose.position.x", "pose.position.y", "pose.position.z"), (px, py, pz), P, "m")
    if not (-V <= vx <= V and -V <= vy <= V and -V <= vz <= V):
        _check_limits(("twist.linear.x", "twist.linear.y", "twist.linear.z"), (vx, vy, vz), V, "m/s")
    if not (-R <= wx <= R and -R <= wy <= R and -R <= wz <= R):
        _check_limits(("twist.angular.x", "twist.angular.y", "twist.angular.z"), (wx, wy, wz), R, "rad/s")
    o = m.pose.pose.orientation
    q, renorm = check_quaternion(o.w, o.x, o.y, o.z, "pose.orientation")
    return (px, py, pz), rotate(q, (vx, vy, vz)), q, (wx, wy, wz), renorm


def check_thrust_setpoint(m, t_max: float) -> float:
    v = m.vector
    x, y, z = v.x, v.y, v.z
    if not (-t_max <= x <= t_max and -t_max <= y <= t_max):
        _check_limits(("vector.x", "vector.y"), (x, y), t_max, "N")
    if not 0.0 <= z <= t_max:
        _reject_first(("vector.z (collective thrust T0)",), (z,), lambda x: 0.0 <= x <= t_max,
                      f" N: must be in [0, {t_max:g}] N")
    return z


def check_rotor_cmd(effort, f_max: float):
    """The 4 rotor thrust commands (N) as a tuple, or Rejected."""
    if len(effort) != 4:
        raise Rejected(f"effort has {len(effort)} values: expected 4 rotor thrusts (N), rotor_1..rotor_4")
    a, b, c, d = effort
    hi = 2.0 * f_max
    if not (0.0 <= a <= hi and 0.0 <= b <= hi and 0.0 <= c <= hi and 0.0 <= d <= hi):
        _reject_first(("effort[0]", "effort[1]", "effort[2]", "effort[3]"), (a, b, c, d), lambda f: 0.0 <= f <= hi,
                      f" N: rotor thrust must be in [0, {hi:g}] N (2 x rotor_thrust_max)")
    return (float(a), float(b), float(c), float(d))


def check_fault(data):
    if len(data) != 4:
        raise Rejected(f"data has {len(data)} values: expected 4 loss-of-effectiveness values v_i in [0, 1)")
    a, b, c, d = data
    if not (0.0 <= a < 1.0 and 0.0 <= b < 1.0 and 0.0 <= c < 1.0 and 0.0 <= d < 1.0):
        for i, v in enumerate((a, b, c, d)):
            if not 0.0 <= v < 1.0:
                raise Rejected(f"data[{i}] = {_fmt(v)}: loss of effectiveness must be a number in [0, 1) "
                               "(0 = healthy, 1 = dead rotor, outside the paper's scope)")
    return (float(a), float(b), float(c), float(d))


def check_wind(m):
    v = m.vector
    x, y, z = v.x, v.y, v.z
    L = WIND_LIMIT
    if not (-L <= x <= L and -L <= y <= L and -L <= z <= L):
        _check_limits(("vector.x", "vector.y", "vector.z"), (x, y, z), L, "m/s")
    return (x, y, z)


def check_reference(m, g: float):
    """(p0, p0', p0'') from the first point of a MultiDOFJointTrajectory, or Rejected."""
    if not m.points or not m.points[0].transforms:
        raise Rejected("no point with a transform: expected points[0].transforms[0] (p0), optional "
                       "velocities[0] (p0') and accelerations[0] (p0'')")
    pt = m.points[0]
    t = pt.transforms[0].translation
    p0 = (t.x, t.y, t.z)
    _check_limits(("translation.x", "translation.y", "translation.z"), p0, REF_POS_LIMIT, "m")
    v0 = a0 = (0.0, 0.0, 0.0)
    if pt.velocities:
        v = pt.velocities[0].linear
        v0 = (v.x, v.y, v.z)
        _check_limits(("velocities[0].linear.x", "velocities[0].linear.y", "velocities[0].linear.z"), v0,
                      REF_VEL_LIMIT, "m/s")
    if pt.accelerations:
        a = pt.accelerations[0].linear
        a0 = (a.x, a.y, a.z)
        _reject_first(("accelerations[0].linear.x", "accelerations[0].linear.y", "accelerations[0].linear.z"), a0,
                      lambda x: -g < x < g, f" m/s^2: |p0''| must be < g = {g:g} (Assumption 1)")
    return p0, v0, a0


def all_finite(*values) -> bool:
    """True if every float in ``values`` (floats or flat tuples of floats) is finite (O(n), n small)."""
    s = 0.0
    for v in values:
        if isinstance(v, (tuple, list)):
            for x in v:
                s += x * 0.0
        else:
            s += v * 0.0
    return s == 0.0   # x * 0.0 is nan for nan and +-inf


class InputGuard:
    """Per-topic rejection counters, throttled warnings, diagnostics values."""

    def __init__(self, node, topics, throttle_s: float = THROTTLE_S):
        self._log = node.get_logger()
        self.topics = tuple(topics)
        self.total = {t: 0 for t in self.topics}
        self.period = {t: 0 for t in self.topics}
        self.last_reason = {}
        self.renormalised = 0
        self.nonfinite_outputs = 0
        self._throttle = throttle_s
        self._last_log = {}
        self._suppressed = {}
        self.arrived_period = {}      # topic -> messages received in this period (flood detection)
        self.superseded = {}          # topic -> messages replaced by a later one before they were used
        self.flood_periods = {}       # topic -> periods with more than FLOOD_PER_PERIOD messages

    def arrived(self, topic: str) -> None:
        self.arrived_period[topic] = self.arrived_period.get(topic, 0) + 1

    def supersede(self, topic: str) -> None:
        self.superseded[topic] = self.superseded.get(topic, 0) + 1

    def reject(self, topic: str, reason: str, extra: str = "") -> None:
        self.total[topic] = self.total.get(topic, 0) + 1
        self.period[topic] = self.period.get(topic, 0) + 1
        self.last_reason[topic] = reason
        now = time.monotonic()
        if now - self._last_log.get(topic, -math.inf) >= self._throttle:
            sup = self._suppressed.pop(topic, 0)
            more = f"; {sup} more rejected since the last warning" if sup else ""
            self._log.warning(f"{topic} rejected: {reason}; the last good value stays in force "
                              f"({self.total[topic]} rejected so far{more}){extra}")
            self._last_log[topic] = now
        else:
            self._suppressed[topic] = self._suppressed.get(topic, 0) + 1

    def diag(self, values: dict, level: int = OK, message: str = "running"):
        """Add the counters to ``values``; returns (level, message) and starts a new period."""
        recent = [f"{t} {n}" for t, n in self.period.items() if n]
        values.update({f"rejected.{t}": self.total[t] for t in self.topics})
        values["rejected_total"] = sum(self.total.values())
        values["rejected_last_period"] = sum(self.period.values())
        if self.renormalised:
            values["quaternions_renormalised"] = self.renormalised
        values["nonfinite_outputs"] = self.nonfinite_outputs
        values.update({f"superseded.{t}": n for t, n in self.superseded.items()})
        floods = [(t, n) for t, n in self.arrived_period.items() if n > FLOOD_PER_PERIOD]
        self.arrived_period = {}
        if floods:
            for t, _n in floods:
                self.flood_periods[t] = self.flood_periods.get(t, 0) + 1
            level = max(level, WARN)
            message = (f"{message}; flood: " + ", ".join(f"{t} {n} messages" for t, n in floods) +
                       " in the last period (only the latest per plant step is used, the rest are counted in "
                       "superseded.<topic>)")
        values.update({f"flood_periods.{t}": n for t, n in self.flood_periods.items()})
        if recent:
            level = max(level, WARN)
            last = "; ".join(f"{t}: {self.last_reason[t]}" for t, n in self.period.items() if n)
            message = f"{message}; rejected in the last period: {', '.join(recent)} ({last})"
            for t in self.period:
                self.period[t] = 0
        return level, message
