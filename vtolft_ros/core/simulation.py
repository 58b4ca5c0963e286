# SPDX-License-Identifier: Apache-2.0
"""The in-process closed loop, on the schedule of :mod:`vtolft_ros.core.loop_schedule` (the order of a tick's
events, envelope check, laws and plant step; shared with the ROS 2 lockstep loop, so both runs agree to rounding).

"The state" the controllers compute on is the true state, or with a scenario's ``sensors`` the
measurement of :mod:`vtolft_ros.core.sensors` (noisy, delayed, sampled), taken on the plant side
exactly as the plant node does before publishing ``odometry``. The controllers are built on
``scenario.model_params()`` (their nominal model, with the scenario's ``model_error``), the plant
on ``params`` (the truth).

Samples are recorded at every position tick (120 Hz) and attitude tick (200 Hz); the recorded
state is the true one (the metrics use it), the measured one is in ``*_meas`` when sensors are on.
A run that crashes keeps the samples before its end time: a crash the plant detects in the step from
t to t + dt ends the run at t + dt; an envelope violation found at a position tick (on the TRUE state,
not the measurement) ends it at that tick.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from itertools import chain

import numpy as np

from .controllers import make_attitude_controller, make_position_controller
from .envelope import DIVERGENCE_M, TOUCHDOWN_REF_Z, check_envelope  # noqa: F401 (re-exported)
from .fault_estimator import make_fault_estimator
from .loop_schedule import EVENT_TOL_S, LoopSchedule, next_events
from .metrics import convergence_time, energy_consumption, tracking_metrics
from .plant import Plant, initial_state
from .scenario import Scenario, apply_model_error
from .sensors import SensorModel
from .wind import WindField

_NAN4 = (math.nan,) * 4


POS_SERIES = ("t", "p", "v", "q", "w", "wind", "p0", "p0d", "p0dd", "q_c_raw", "thrust", "u_hat")
ATT_SERIES = ("t", "p", "v", "q", "w", "q_c", "rotor_cmd", "rotor_thrust", "tau_hat", "dist_force", "dist_torque", "wind",
              "fault_est", "fault_conf")


@dataclass
class SimResult:
    """A run's time series and summary.

    ``pos``: samples at each position tick (120 Hz): state p, v and the reference p0, p0', p0''
    the controller used at that tick, its raw attitude command, thrust and estimate u_u^.
    ``att``: samples at each attitude tick (200 Hz): state, filtered q_c, rotor commands, actual
    rotor thrusts over the step that starts there, tau_u^, the true lumped disturbances, the
    total wind of that step and the fault diagnosis (``fault_est`` v^, ``fault_conf`` its
    confidence; NaN without estimates). ``faults``: (t, v) at each change. ``diagnosis_events``:
    the fault detector's events (core/fault_estimator.py). The metrics use ``pos`` for the
    tracking error (p and p0 at the same tick) and ``att`` for the energy. With sensors on, both
    also hold ``p_meas``, ``v_meas``, ``q_meas``, ``w_meas`` (the measured state the controllers
    computed on at that tick) and ``t_sample`` (its sample's time, s); p, v, q, w stay the truth.
    """
    scenario: str
    controller: str
    duration_s: float
    pos: dict
    att: dict
    faults: list
    end_reason: str
    crashed: bool
    crash_reason: str | None
    step_time_us: dict          #: {"position": mean, "attitude": mean}
    wall_time_s: float
    metrics: dict = field(default_factory=dict)
    diagnosis_events: list = field(default_factory=list)

    def summary(self) -> dict:
        m = self.metrics
        return {"scenario": self.scenario, "controller": self.controller, "duration_s": self.duration_s,
                "md_m": m.get("md_m"), "sd_m": m.get("sd_m"), "rmse_m": m.get("rmse_m"),
                "max_error_m": m.get("max_error_m"), "ec_n": m.get("ec_n"), "ct_s": m.get("ct_s"),
                "crashed": self.crashed, "crash_reason": self.crash_reason, "end_reason": self.end_reason,
                "per_axis": m.get("per_axis"),
                "mt_position_us": self.step_time_us.get("position"), "mt_attitude_us": self.step_time_us.get("attitude"),
                "real_time_factor": (self.duration_s / self.wall_time_s) if self.wall_time_s > 0 else None}


class ClosedLoop:
    """One vehicle's closed loop, steppable tick by tick (used by simulate() and the benchmarks)."""

    def __init__(self, scenario: Scenario, controller: str | None = None, params=None):
        self.scenario = scenario
        self.controller = controller or scenario.controller
        self.params = params or scenario.params
        prm = self.params
        #: the controllers' nominal model (the truth x the scenario's model_error factors)
        self.model_params = apply_model_error(prm, scenario.model_error)
        self.dt = 1.0 / prm.plant.rate_hz
        self.traj = scenario.trajectory()
        x0 = initial_state(scenario.initial_position, tuple(math.radians(a) for a in scenario.initial_euler_deg))
        self.plant = Plant(prm.vehicle, prm.plant, x0)
        self.wind = WindField(scenario.turbulence, self.dt, gusts=scenario.gusts)
        self.sensors = SensorModel(scenario.sensors, prm.plant.rate_hz) if scenario.sensors is not None else None
        #: the tick plan (which loops are due at tick k)
        self.schedule = LoopSchedule(prm, sense_div=self.sensors.div if self.sensors is not None else None)
        self.due = self.schedule.due(0)   #: what was due at the latest tick()
        #: with sensors, the latest delivery (meas_tick, meas) of the sensor model (:meth:`SensorModel.measured`)
        self.measurement = (0, x0)
        self.pos = make_position_controller(self.controller, self.model_params)
        self.att = make_attitude_controller(self.controller, self.model_params)
        # the fault diagnosis: reads the controllers' outputs (and their nominal model), feeds nothing back
        self.diag = make_fault_estimator(self.controller, self.model_params)
        self.diag_out = None
        self.diag_events: list[tuple] = []
        self.t_diag = 0.0
        self.fault_events = scenario.fault_events()
        self.wind_events = scenario.wind_events()
        self.fault = (0.0, 0.0, 0.0, 0.0)
        self._fi = self._wi = 0
        self._ev_next = self._next_event_time()
        self.k = 0
        self.q_c = (1.0, 0.0, 0.0, 0.0)
        self.thrust = 0.0
        self.rotor_cmd = (0.0, 0.0, 0.0, 0.0)
        self.u_hat = (0.0, 0.0, 0.0)
        self.tau_hat = (0.0, 0.0, 0.0)
        self.q_c_f = (1.0, 0.0, 0.0, 0.0)
        self.ref = self.traj(0.0)
        self.t_pos = 0.0
        self.t_att = 0.0
        self.n_pos = 0
        self.n_att = 0
        self.stopped = False      #: True once the envelope check ended the run (at time self.k * self.dt)

    @property
    def meas(self):
        """The state the controllers computed on at the latest loop tick (with sensors: the measurement)."""
        return self.measurement[1]

    @property
    def meas_tick(self) -> int:
        """The plant tick of the sample :attr:`meas` is from (stamp meas_tick * dt)."""
        return self.measurement[0]

    def _next_event_time(self) -> float:
        fe, we, fi, wi = self.fault_events, self.wind_events, self._fi, self._wi
        return min(fe[fi][0] if fi < len(fe) else math.inf, we[wi][0] if wi < len(we) else math.inf)

    def apply_events(self, t):
        """Phase ``events``: the fault and wind events due at sim time t take effect, in order."""
        if t + EVENT_TOL_S < self._ev_next:     # none due (the test of next_events, on the earliest event)
            return
        fe, we = self.fault_events, self.wind_events
        i, j = self._fi, next_events(fe, self._fi, t)
        if j > i:
            self.fault = fe[j - 1][1]
            self._fi = j
        i, j = self._wi, next_events(we, self._wi, t)
        for e in we[i:j]:
            self.wind.set_mean(e[1])
        self._wi = j
        self._ev_next = self._next_event_time()

    def tick(self):
        """One plant tick on the schedule (:mod:`vtolft_ros.core.loop_schedule`): events, due controllers, one
        plant step. Returns True on an attitude tick (``self.due``: what was due).

        On a position tick the envelope is checked first (state at t, the reference of this tick): on a
        violation ``plant.crashed`` is set, ``stopped`` becomes True and the tick ends there (no control,
        no plant step; ``k`` stays at the tick, so the run's end time is t)."""
        k = self.k
        t = k * self.dt
        if t + EVENT_TOL_S >= self._ev_next:     # phase events (apply_events' own test, inline: the hot path)
            self.apply_events(t)
        x = self.plant.state
        due = self.due = self.schedule.due(k)
        pos_due, att_due, ctl_due, sense_due, _clock, _status = due
        sens = self.sensors
        if sens is not None:
            if sense_due:
                sens.record(k, x)
            if ctl_due:     # (between deliveries measured() returns the held tuple after one comparison)
                out = self.measurement = sens.measured(k)
                x = out[1]
        if pos_due:
            ref = self.ref = self.traj(t)
            if self.plant.crashed is None:
                reason = check_envelope(self.plant, ref[0])
                if reason:
                    self.plant.crashed = reason
                    self.stopped = True
                    return False
            c0 = time.perf_counter()
            out = self.pos.step(x[0:3], x[3:6], ref[0], ref[1], ref[2])
            self.t_pos += time.perf_counter() - c0
            self.n_pos += 1
            self.q_c, self.thrust, self.u_hat = out[0], out[1], out[3]
        if att_due:
            c0 = time.perf_counter()
            out = self.att.step(x[6:10], x[10:13], self.q_c, self.thrust)
            self.t_att += time.perf_counter() - c0
            self.n_att += 1
            self.rotor_cmd, self.tau_hat, self.q_c_f = out[0], out[2], out[3]
            if self.diag is not None:   # on the state the attitude controller used (measured, with sensors)
                c0 = time.perf_counter()
                d = self.diag_out = self.diag.step(t, self.rotor_cmd, self.tau_hat, self.u_hat, x[6:10])
                self.t_diag += time.perf_counter() - c0
                if d[4]:
                    self.diag_events.extend(d[4])
        self.plant.step(self.rotor_cmd, self.fault, self.wind.step(t))
        self.k = k + 1
        return att_due


def simulate(scenario: Scenario, controller: str | None = None, params=None, duration: float | None = None,
             record: bool = True, progress=None) -> SimResult:
    """Run the scenario in-process and return its time series and metrics."""
    loop = ClosedLoop(scenario, controller, params)
    dur = scenario.duration if duration is None else duration
    n = int(round(dur / loop.dt))
    sens = loop.sensors
    if sens is not None and record:     # the measured state of the recorded ticks: from its deliveries (_arrays)
        sens.keep_history()
    pos: list[tuple] = []     # one row per position tick, as POS_SERIES
    att: list[tuple] = []     # one row per attitude tick, as ATT_SERIES
    faults = []
    plant = loop.plant
    end_reason = "completed"
    wall0 = time.perf_counter()
    every = max(1, n // 100)
    last_fault = None
    for k in range(n):
        t = k * loop.dt
        x = plant.state
        loop.tick()
        if loop.stopped:           # envelope violation at this position tick: the run ends at t
            end_reason = f"crashed: {plant.crashed}"
            break
        if record:
            if loop.fault is not last_fault:
                faults.append((t, loop.fault))
                last_fault = loop.fault
            due = loop.due        # this tick's plan
            if due.position:
                ref = loop.ref
                pos.append((t, x[0:3], x[3:6], x[6:10], x[10:13], plant.last_wind, ref[0], ref[1], ref[2], loop.q_c,
                            loop.thrust, loop.u_hat))
            if due.attitude:
                d = loop.diag_out
                att.append((t, x[0:3], x[3:6], x[6:10], x[10:13], loop.q_c_f, loop.rotor_cmd, plant.thrust_actual,
                            loop.tau_hat, plant.disturbance_force, plant.disturbance_torque, plant.last_wind,
                            d[0] if d is not None else _NAN4, d[1] if d is not None else _NAN4))
        if progress is not None and k % every == 0:
            progress(t)
        if plant.crashed is not None:
            end_reason = f"crashed: {plant.crashed}"
            break
    wall = time.perf_counter() - wall0
    hist = sens.deliveries() if sens is not None and sens.history is not None else None
    res = SimResult(scenario=scenario.name, controller=loop.controller, duration_s=round(loop.k * loop.dt, 9),
                    pos=_arrays(POS_SERIES, pos, hist, loop.dt), att=_arrays(ATT_SERIES, att, hist, loop.dt),
                    faults=faults, end_reason=end_reason, crashed=plant.crashed is not None, crash_reason=plant.crashed,
                    step_time_us={"position": 1e6 * loop.t_pos / max(loop.n_pos, 1),
                                  "attitude": 1e6 * loop.t_att / max(loop.n_att, 1),
                                  "diagnosis": 1e6 * loop.t_diag / max(loop.n_att, 1) if loop.diag else None},
                    wall_time_s=wall, diagnosis_events=list(loop.diag_events))
    if record and len(res.pos["t"]):
        res.metrics = run_metrics(res.pos, res.att, scenario.steady_state_start, scenario.ct_threshold,
                                  scenario.ct_hold)
    return res


def _float_array(v) -> np.ndarray:
    """``np.asarray(v, float)`` for a sequence of floats or of equal-length tuples of floats, the same values, 2-3x
    faster (one flat pass of np.fromiter instead of numpy's nested-sequence discovery). Anything else (ragged
    rows, nested arrays) takes np.asarray's path."""
    n = len(v)
    if n:
        v0 = v[0]
        if type(v0) is float:
            return np.fromiter(v, float, count=n)
        if isinstance(v0, tuple):
            w = len(v0)
            if w and all(len(r) == w for r in v):
                return np.fromiter(chain.from_iterable(v), float, count=n * w).reshape(n, w)
    return np.asarray(v, float)


def _arrays(names: tuple, rows: list, history: tuple | None = None, dt: float = 0.0) -> dict:
    """Rows of the series ``names`` -> {name: float array}. With sensors, ``history`` is the sensor model's
    deliveries (:meth:`SensorModel.deliveries`: the tick j + D from which each delivered measurement was
    deliverable, its sample tick j, the measured 13-vector): at each recorded tick k = t / dt (a loop tick, where
    the controllers took the measurement) the newest one deliverable by k (the first before any) is the one they
    computed on: ``t_sample`` (its sample time j dt, s) and p/v/q/w_meas."""
    columns = zip(*rows) if rows else [[]] * len(names)
    out = {k: _float_array(v) for k, v in zip(names, columns)}
    if history is not None:
        k = np.rint(out["t"] / dt).astype(np.intp) if dt > 0 else np.zeros(0, np.intp)
        hk, hj, hx = history
        i = np.maximum(np.searchsorted(hk, k, side="right") - 1, 0)
        x = hx[i]
        out.update(t_sample=hj.astype(float)[i] * dt,
                   p_meas=x[:, 0:3], v_meas=x[:, 3:6], q_meas=x[:, 6:10], w_meas=x[:, 10:13])
    return out


def run_metrics(pos: dict, att: dict, steady_state_start: float, ct_threshold: float, ct_hold: float) -> dict:
    """The summary metrics from position-tick and attitude-tick series (in-process or from a bag)."""
    m = tracking_metrics(pos["t"], pos["p"], pos["p0"], steady_state_start)
    en = np.linalg.norm(np.asarray(pos["p"], float) - np.asarray(pos["p0"], float), axis=1) if len(pos["t"]) else []
    m["ct_s"] = convergence_time(pos["t"], en, ct_threshold, ct_hold)
    m["ec_n"] = energy_consumption(att["t"], att["rotor_thrust"])
    return m
