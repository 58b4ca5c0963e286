# SPDX-License-Identifier: Apache-2.0
"""The closed loop's multi-rate schedule: what is due at plant tick k, and in what order.

The one definition of the loop's timing, used by the in-process loop (:class:`~vtolft_ros.core.simulation.ClosedLoop`
and ``simulate()``'s recording), the batched loop (:class:`~vtolft_ros.core.batch.Batch`), the plant node
(``nodes/plant_simulator.py``, lockstep and realtime) and the bench's bare and ping loops (``bench/compute.py``,
``bench/pingloop.py``).

At plant tick k (sim time t = k dt, dt = 1 / ``plant.rate_hz``), in this order (:data:`ORDER`):

1. ``events``: scheduled fault and wind events with time <= t (+ :data:`EVENT_TOL_S`) take effect
   (the plant node: the fault/wind inputs that arrived for this step);
2. ``sense``: with a sensor model, it samples the true state (every ``sense_div`` ticks);
3. ``control``: on a position or attitude tick the controllers' input is taken: the state at t (the
   measurement with sensors on); the plant node publishes it as ``odometry`` (and ``/clock`` when
   ``clock`` is due);
4. ``position`` (every ``pos_div`` ticks): the flight-envelope check on the TRUE state at t against
   this tick's reference (a violation ends the run at t: no control, no plant step), then the
   position law (eq. 11 or the PID) on the controllers' input (the plant node, whose controllers run
   elsewhere, checks the same state when it steps: the same verdict, the run ends at t);
5. ``attitude`` (every ``att_div`` ticks): the attitude law (eq. 24 or the PID) on the same input
   with the newest attitude setpoint, then the fault diagnosis; the plant node waits here (lockstep)
   for the rotor command stamped t;
6. ``plant``: one RK4 step with the rotor commands held (zero-order hold); then k += 1.

The samples a run records (the in-process series, the plant node's outputs, the batch's record
callback) are those of the position and attitude ticks. ``status`` is due once per simulated second
(the plant node's ``/diagnostics``). The controller nodes see the plant's stamps, not k: :func:`is_tick`
tells them their ticks, the same ones (tested against :meth:`LoopSchedule.due`).

Divisors: ``pos_div`` = plant rate / position rate, ``att_div`` = plant rate / attitude rate; a rate
that does not divide the plant rate is a :class:`~vtolft_ros.errors.ConfigError`. The pattern of
the loops repeats every ``period`` = lcm(pos_div, att_div) ticks (15 at 600/120/200 Hz), that of all due
flags (with the sensor, /clock and status divisors) every lcm of all divisors: the schedule keeps that
as a table, so :meth:`LoopSchedule.due` is one modulo and one index.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..errors import ConfigError

#: the phases of one plant tick, in execution order (see the module docstring)
ORDER = ("events", "sense", "control", "position", "attitude", "plant")

#: an event at time te takes effect at the first tick with t >= te - EVENT_TOL_S (s): rounding of k dt
EVENT_TOL_S = 1e-9

#: the largest repeating period (plant ticks) kept as a table
_MAX_TABLE = 1 << 20


class Due(NamedTuple):
    """What is due at one plant tick (events and the plant step are due at every tick; the order in which the
    phases act is :data:`ORDER`). Unpack it (``pos, att, ctl, sense, clock, status = schedule.due(k)``) on hot
    paths."""
    position: bool   #: envelope check, then the position law
    attitude: bool   #: the attitude law (and the fault diagnosis)
    control: bool    #: position or attitude: the controllers' input is taken (odometry published)
    sense: bool      #: the sensor model samples the true state (False without sensors)
    clock: bool      #: the plant node's lockstep /clock (on control ticks; every control tick without clock_div)
    status: bool     #: once per simulated second (the plant node's /diagnostics)


def _divisor(name: str, rate: float, plant_hz: float) -> int:
    d = plant_hz / rate if math.isfinite(rate) and rate > 0 else 0.0
    if not math.isfinite(d) or abs(d - round(d)) > 1e-9 or round(d) < 1:
        raise ConfigError(f"{name} = {rate} Hz must divide plant.rate_hz = {plant_hz} Hz (so loops fall on plant steps)")
    return int(round(d))


def loop_divisors(params) -> tuple:
    """(plant steps per position tick, per attitude tick); errors if the rates do not divide."""
    pr = params.plant.rate_hz
    return (_divisor("position.rate_hz", params.position.rate_hz, pr),
            _divisor("attitude.rate_hz", params.attitude.rate_hz, pr))


def clock_divisor(rate_hz: float, plant_hz: float, pos_div: int) -> int:
    """Plant ticks per lockstep /clock message: the rate must divide the plant rate on position ticks."""
    div = plant_hz / rate_hz if math.isfinite(rate_hz) and rate_hz > 0 else 0.0
    if div < 1 - 1e-9 or abs(div - round(div)) > 1e-9 or round(div) % pos_div:
        raise ConfigError(
            f"parameter clock_rate = {rate_hz!r} Hz: must be > 0 and the plant rate ({plant_hz:g} Hz) divided by a "
            f"whole multiple of {pos_div} (a /clock on position ticks), e.g. "
            f"{', '.join(f'{plant_hz / (pos_div * m):g}' for m in (1, 3, 6, 12))} Hz")
    return int(round(div))


class LoopSchedule:
    """The tick plan of one closed loop: which phases are due at plant tick k (:meth:`due`).

    ``sense_div``: plant ticks per sensor sample (``SensorModel.div``; None without sensors);
    ``clock_div``: plant ticks per lockstep /clock (:func:`clock_divisor`; None = on every control tick).
    """

    __slots__ = ("plant_hz", "dt", "pos_div", "att_div", "sense_div", "clock_div", "status_div", "period", "_n",
                 "_plan")

    def __init__(self, params, sense_div: int | None = None, clock_div: int | None = None):
        self.plant_hz = params.plant.rate_hz
        self.dt = 1.0 / self.plant_hz
        self.pos_div, self.att_div = loop_divisors(params)
        self.sense_div = sense_div
        self.clock_div = clock_div
        self.status_div = max(1, int(round(self.plant_hz)))
        #: plant ticks after which the position and attitude ticks repeat (the loops' common period)
        self.period = math.lcm(self.pos_div, self.att_div)
        divs = [self.period, self.status_div] + [d for d in (sense_div, clock_div) if d]
        self._n = math.lcm(*divs)
        self._plan: list[Due] | None = None
        if self._n <= _MAX_TABLE:
            # the distinct Due values are few: share them (the table is a list of references)
            shared: dict[Due, Due] = {}
            self._plan = [shared.setdefault(d, d) for d in map(self._compute, range(self._n))]

    def _compute(self, k: int) -> Due:
        pos = k % self.pos_div == 0
        att = k % self.att_div == 0
        ctl = pos or att
        sd, cd = self.sense_div, self.clock_div
        return Due(pos, att, ctl, sd is not None and k % sd == 0, ctl and (cd is None or k % cd == 0),
                   k % self.status_div == 0)

    def due(self, k: int) -> Due:
        """The phases due at plant tick ``k`` (>= 0)."""
        plan = self._plan
        return plan[k % self._n] if plan is not None else self._compute(k)

    def phase(self, k: int) -> int:
        """k's place in the loops' pattern: the position and attitude loops are due alike at ticks of equal phase."""
        return k % self.period

    def ticks(self, duration_s: float) -> int:
        """Plant ticks in ``duration_s`` seconds of sim time."""
        return int(round(duration_s * self.plant_hz))


#: a stamp within this of a loop tick's time is that tick (ns; the plant stamps tick k with round(k dt 1e9) ns)
TICK_TOL_NS = 1000.0


def is_tick(t_ns: int, rate_hz: float) -> bool:
    """Does the stamp ``t_ns`` (ns) fall on a tick of a loop at ``rate_hz`` (within :data:`TICK_TOL_NS`)? How the
    controller nodes, which see the plant's stamps and not k, tell their own ticks in the ``control`` phase."""
    x = t_ns * 1e-9 * rate_hz
    return abs(x - round(x)) * 1e9 / rate_hz < TICK_TOL_NS


def last_tick_stamp(t_ns: int, rate_hz: float) -> int:
    """The stamp (ns) of the latest tick of a loop at ``rate_hz`` at or before ``t_ns``: the position tick whose
    setpoint (estimate) an attitude tick at ``t_ns`` uses, position before attitude."""
    return int(round(math.floor(t_ns * 1e-9 * rate_hz + 1e-6) * 1e9 / rate_hz))


def next_events(events, i: int, t: float) -> int:
    """Index past the events of the time-sorted list ``events`` [(time_s, value), ...] from ``i`` that are due at
    sim time ``t`` (phase ``events``); the caller applies ``events[i:returned]`` in order."""
    n = len(events)
    lim = t + EVENT_TOL_S
    while i < n and events[i][0] <= lim:
        i += 1
    return i
