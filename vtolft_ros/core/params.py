# SPDX-License-Identifier: Apache-2.0
"""Typed, validated parameters (one source of truth), loaded from ROS 2 params-format YAML.

Every field carries its unit, a description and an admissible range in its metadata; the ROS nodes
declare their parameters from these (name ``group.field``, e.g. ``position.k1``), so the ranges
and descriptions shown by ``ros2 param describe`` are the ones documented here.

Files in ``config/`` use the ROS 2 params-file layout::

    /**:
      ros__parameters:
        vehicle: {mass: 1.045, ...}
        position: {k1: [0.8, 0.8, 0.8], ...}

Beyond per-field ranges, :func:`check_conditions` checks the paper's conditions: Assumption 2
(u_bar < g - a0_bar), Proposition 1 (kappa_2z < (g - a0_bar - u_bar - delta_u_bar)/2), the Hurwitz
conditions (43) and (45), and stability of the linearised loops discretised at their actual rates.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConditionError, ConfigError


def _p(default, unit: str, desc: str, lo: float | None = None, hi: float | None = None, *,
       lo_open: bool = False, choices: tuple | None = None, items: type | None = None):
    meta = {"unit": unit, "description": desc, "min": lo, "max": hi, "lo_open": lo_open, "choices": choices,
            "items": items}
    if isinstance(default, (list, tuple)):
        frozen = tuple(default)
        return field(default_factory=lambda: frozen, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body and rotor parameters (Section 6 of the paper). SI units."""
    mass: float = _p(1.045, "kg", "vehicle mass m", 0.0, 1000.0, lo_open=True)
    inertia: tuple = _p((0.0064, 0.0064, 0.0128), "kg m^2", "diagonal of the inertia matrix J (body FLU)", 0.0, 1000.0,
                        lo_open=True)
    arm_length: float = _p(0.225, "m", "distance l from c.g. to each rotor axis (Remark 1)", 0.0, 10.0, lo_open=True)
    yaw_moment_coeff: float = _p(0.083, "m", "C: yaw reaction moment per newton of rotor thrust (Remark 1; see PAPER_NOTES)",
                                 0.0, 10.0, lo_open=True)
    rotor_thrust_max: float = _p(5.4, "N", "maximum thrust of one rotor (Section 6)", 0.0, 1000.0, lo_open=True)
    gravity: float = _p(9.81, "m/s^2", "gravitational acceleration g", 0.0, 100.0, lo_open=True)


@dataclass(frozen=True)
class PositionGains:
    """Proposed position loop: force command (11), estimator (12)-(14), thrust (15), extraction (17)."""
    k1: tuple = _p((0.8, 0.8, 0.8), "1/s", "K1 = diag(kappa_1x, kappa_1y, kappa_1z) in z = v~ + K1 p~", 0.0, 1e3,
                   lo_open=True)
    k2: tuple = _p((0.8, 0.8, 0.8), "m/s^2", "K2 = diag(kappa_2x, kappa_2y, kappa_2z), bounded feedback gains of (11)", 0.0,
                   1e3, lo_open=True)
    alpha_p: float = _p(0.25, "s", "dynamics estimator filter time constant alpha_p (13)-(14)", 0.0, 100.0, lo_open=True)
    u_bar: float = _p(4.0, "m/s^2", "u_bar: linear range of the smooth saturation of the estimate", 0.0, 100.0, lo_open=True)
    delta_u_bar: float = _p(0.1, "m/s^2", "delta_u_bar: width of the smooth saturation's soft zone", 0.0, 100.0,
                            lo_open=True)
    rate_hz: float = _p(120.0, "Hz", "position loop rate", 1.0, 10000.0)
    estimator: bool = _p(True, "", "use the dynamics estimator (False = the paper's 'nonsingular' baseline)")


@dataclass(frozen=True)
class AttitudeGains:
    """Proposed attitude loop: torque command (24), estimator (25)-(27), command filter for omega_c."""
    k3: float = _p(0.4, "1/s", "kappa_3 in s = omega~ + kappa_3 q~_r", 0.0, 1e4, lo_open=True)
    k4: float = _p(0.4, "N m s/rad", "kappa_4, the rate damping of (24)", 0.0, 1e4, lo_open=True)
    alpha_a: float = _p(0.25, "s", "dynamics estimator filter time constant alpha_a (26)-(27)", 0.0, 100.0, lo_open=True)
    rate_hz: float = _p(200.0, "Hz", "attitude loop rate", 1.0, 10000.0)
    cmd_filter_wn: float = _p(50.0, "rad/s", "natural frequency of the second-order command filter on q_c", 0.0, 1e4,
                              lo_open=True)
    cmd_filter_zeta: float = _p(1.0, "", "damping ratio of the command filter", 0.0, 10.0, lo_open=True)
    qr_inertia: bool = _p(True, "", "eq. (23): True = kappa3 J (q~r^x + q~0 I) w~ / 2 (derived); False = the paper's literal "
                          "form without J")
    shortest_path: bool = _p(True, "", "flip the error quaternion when q~0 < 0 (shortest rotation)")
    estimator: bool = _p(True, "", "use the dynamics estimator (False = the paper's 'nonsingular' baseline)")


@dataclass(frozen=True)
class PlantParams:
    """Simulated plant (eqs. 1-6) and its environment model."""
    rate_hz: float = _p(600.0, "Hz", "RK4 integration rate; a multiple of 600 so the 120/200 Hz loops fall on plant steps",
                        600.0, 60000.0)
    drag_coefficient: float = _p(0.05, "N s^2/m^2", "c_d in d_t = -c_d (v - w)|v - w| (air-relative quadratic drag)",
                                 0.0, 100.0)
    motor_time_constant: float = _p(0.0, "s", "first-order rotor thrust lag (0 = none)", 0.0, 1.0)
    torque_disturbance: tuple = _p((0.0, 0.0, 0.0), "N m", "constant disturbance torque d_tau, body frame", -100.0, 100.0)
    ground: bool = _p(True, "", "ground contact at z = 0 (the paper's runs start on the ground)")
    crash_speed: float = _p(2.0, "m/s", "ground impact speed counted as a crash", 0.0, 100.0, lo_open=True)


@dataclass(frozen=True)
class ObserverGains:
    """The paper's 'Observer' baseline (refs. [11, 18, 33]): nonlinear disturbance observer gains."""
    l_p: float = _p(0.6, "1/s", "position observer gain L_p", 0.0, 1e4, lo_open=True)
    l_a: float = _p(2.0, "1/s", "attitude observer gain L_a", 0.0, 1e4, lo_open=True)


@dataclass(frozen=True)
class PidGains:
    """PX4-style cascaded PID baseline (Section 6.2.2); the cascade and the unit conversion are in vtolft_ros.core.pid.

    The paper's gains are PX4's (pre-v1.11) defaults, on NORMALISED thrust (0..1 of the full collective thrust
    4 f_max) and NORMALISED torque (-1..1 of the rotors' largest torque about each axis); they are kept here in
    those units and converted once, at construction, with ``acc_scale`` and ``torque_scale`` (0, the default:
    derived from the vehicle, see core/pid.py; a positive value overrides).
    """
    pos_p: tuple = _p((0.95, 0.95, 1.0), "1/s", "K_P1 position P -> velocity setpoint (PX4 MPC_XY_P / MPC_Z_P)", 0.0, 1e3)
    vel_p: tuple = _p((0.09, 0.09, 0.2), "1/(m/s) normalised thrust", "K_P2 velocity P (PX4 MPC_XY_VEL_P / MPC_Z_VEL_P); "
                      "x acc_scale -> (m/s^2)/(m/s)", 0.0, 1e3)
    vel_i: tuple = _p((0.02, 0.02, 0.05), "1/m normalised thrust", "K_I velocity I (PX4 MPC_XY_VEL_I / MPC_Z_VEL_I); "
                      "x acc_scale -> (m/s^2)/m", 0.0, 1e3)
    vel_d: tuple = _p((0.01, 0.01, 0.0), "1/(m/s^2) normalised thrust", "K_D velocity D on the measured acceleration "
                      "(PX4 MPC_XY_VEL_D / MPC_Z_VEL_D); x acc_scale -> s", 0.0, 1e3)
    att_p: tuple = _p((7.0, 7.0, 7.0), "1/s", "attitude K_P1: 2 q_e,r -> body-rate setpoint (PX4 MC_ROLL_P ...)", 0.0, 1e3)
    rate_p: tuple = _p((0.15, 0.15, 0.15), "1/(rad/s) normalised torque", "attitude K_P2 rate P (PX4 MC_ROLLRATE_P ...); "
                       "x torque_scale -> N m s/rad", 0.0, 1e3)
    rate_i: tuple = _p((0.05, 0.05, 0.05), "1/rad normalised torque", "attitude K_I rate I (PX4 MC_ROLLRATE_I ...); "
                       "x torque_scale -> N m/rad", 0.0, 1e3)
    rate_d: tuple = _p((0.003, 0.003, 0.003), "1/(rad/s^2) normalised torque", "attitude K_D rate D on the measured "
                       "angular acceleration (PX4 MC_ROLLRATE_D ...); x torque_scale -> N m s^2/rad", 0.0, 1e3)
    acc_scale: float = _p(0.0, "m/s^2 per unit", "normalised thrust -> acceleration; 0 = 4 f_max / m (= g / hover "
                          "thrust, 20.67 m/s^2 for the paper's vehicle)", 0.0, 1e3)
    torque_scale: tuple = _p((0.0, 0.0, 0.0), "N m per unit", "normalised torque -> torque per body axis; 0 = the "
                             "largest torque of the rotors: (l f_max, l f_max, 2 C f_max)", 0.0, 1e3)
    tilt_max_deg: float = _p(35.0, "deg", "maximum tilt of the attitude setpoint (PX4 MPC_TILTMAX_AIR)", 1.0, 89.0)
    vel_max: float = _p(5.0, "m/s", "horizontal velocity setpoint limit (PX4 MPC_XY_VEL_MAX)", 0.0, 100.0, lo_open=True)
    vel_max_z: float = _p(3.0, "m/s", "vertical velocity setpoint limit (PX4 MPC_Z_VEL_MAX_UP/DN)", 0.0, 100.0,
                          lo_open=True)
    thr_min: float = _p(0.12, "normalised", "minimum collective thrust, fraction of full thrust (PX4 MPC_THR_MIN)",
                        0.0, 1.0)
    thr_max: float = _p(1.0, "normalised", "maximum collective thrust, fraction of full thrust (PX4 MPC_THR_MAX)", 0.0,
                        1.0, lo_open=True)
    vel_d_cutoff_hz: float = _p(5.0, "Hz", "low-pass cutoff of the velocity-derivative (D) term (PX4 MPC_VELD_LP)", 0.0,
                                1e3, lo_open=True)
    rate_d_cutoff_hz: float = _p(30.0, "Hz", "low-pass cutoff of the rate-derivative (D) term (PX4 IMU_DGYRO_CUTOFF)",
                                 0.0, 1e3, lo_open=True)
    rate_i_limit: float = _p(0.3, "normalised", "rate integrator limit, normalised torque (PX4 MC_RR_INT_LIM)", 0.0,
                             10.0)
    rate_max_deg: tuple = _p((220.0, 220.0, 200.0), "deg/s", "body-rate setpoint limits (PX4 MC_ROLLRATE_MAX ...)", 0.0,
                             1e4, lo_open=True)
    acc_feedforward: bool = _p(True, "", "add the reference acceleration p0'' to the acceleration setpoint")


@dataclass(frozen=True)
class DiagnosisParams:
    """Fault diagnosis from the estimators (core/fault_estimator.py): a diagnostic, never fed back.

    Thresholds follow stated rules, not the scenarios (the README's "Thresholds by rule, not by scenario" has the
    measurements): ``threshold`` = 10 x the largest no-fault standard deviation of the unbounded estimate;
    ``noise_floor`` >= the largest no-fault residual r (no-fault confidence >= 0.67); ``hold_s`` = the attitude
    estimator's time constant alpha_a of the experiment (a blip shorter than the estimators' own memory is not
    taken for a fault); ``sat_hold`` = 1 (no hold): saturation lowers the confidence by its share S of the
    estimators' memory instead (a hold froze the estimate at its start-up value with the onboard sensor profile).
    """
    enabled: bool = _p(True, "", "compute the fault estimate (fault_estimator node, in-process loop)")
    threshold: float = _p(0.038, "", "detection threshold on the estimated loss of effectiveness v_i^", 0.0, 1.0,
                          lo_open=True)
    hold_s: float = _p(0.2, "s", "v_i^ must stay at or above the threshold this long to count as an onset", 0.0, 60.0)
    clear_ratio: float = _p(0.5, "", "a detected fault clears when v_i^ < threshold x clear_ratio for hold_s", 0.0, 1.0)
    arm_factor: float = _p(5.0, "", "the detector arms arm_factor x (alpha_a + alpha_p) after the first tick: the "
                           "estimators' start-up transient (zero initial filter states, eqs. 13-14, 26-27) is over",
                           0.0, 100.0)
    min_confidence: float = _p(0.5, "", "an onset needs at least this confidence", 0.0, 1.0)
    noise_floor: float = _p(0.05, "N", "no-fault spread of the per-rotor residual w (sets the confidence scale)", 0.0,
                            100.0, lo_open=True)
    min_command: float = _p(0.25, "N", "filtered rotor command below which v_i is unobservable (estimate held)", 0.0,
                            1000.0, lo_open=True)
    sat_tolerance: float = _p(1e-6, "N", "a rotor command within this of 0 or rotor_thrust_max counts as saturated",
                              0.0, 1000.0)
    sat_hold: float = _p(1.0, "", "hold the estimate while the filtered saturation indicator (the share of the "
                         "estimators' memory from saturated ticks) exceeds this; 1 = never hold, saturation only "
                         "lowers the confidence", 0.0, 1.0)
    v_max: float = _p(0.99, "", "upper bound of the estimate (v_i < 1: a dead rotor is outside the model)", 0.0, 1.0,
                      lo_open=True)
    publish_rate_hz: float = _p(50.0, "Hz", "rate of the fault_estimate topic (the estimate is computed at every "
                                "attitude tick; events are published when they happen)", 0.1, 10000.0)
    drag_horizontal: bool = _p(True, "", "thrust residual from the world-z component of u_u^ (drag taken as "
                               "horizontal); false = projection of u_u^ on body z")


CONTROLLERS = ("proposed", "nonsingular", "observer", "pid")


@dataclass(frozen=True)
class Params:
    """The full parameter set of one run: vehicle, controllers, plant."""
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    position: PositionGains = field(default_factory=PositionGains)
    attitude: AttitudeGains = field(default_factory=AttitudeGains)
    plant: PlantParams = field(default_factory=PlantParams)
    observer: ObserverGains = field(default_factory=ObserverGains)
    pid: PidGains = field(default_factory=PidGains)
    diagnosis: DiagnosisParams = field(default_factory=DiagnosisParams)


GROUP_CLASSES = {"vehicle": VehicleParams, "position": PositionGains, "attitude": AttitudeGains, "plant": PlantParams,
                 "observer": ObserverGains, "pid": PidGains, "diagnosis": DiagnosisParams}


# ----------------------------------------------------------------------------------------------
# node runtime options: how a process runs (timeouts, rates, handshakes), not what is simulated.
# Declared as ROS parameters under their own names (no group prefix: ``stall_timeout``), read-only,
# with the same unit / description / range metadata as the groups above.

#: longest sim time a run may be given (s)
MAX_DURATION_S = 1e6


@dataclass(frozen=True)
class NodeOptions:
    """What every loop node (controllers, plant, fault_estimator) is started with."""
    scenario: str = _p("paper-sim", "", "bundled scenario name or scenario YAML path: trajectory, initial state, "
                       "schedules, preset")
    controller: str = _p("", "", f"controller: {', '.join(CONTROLLERS)} (empty = the scenario's)",
                         choices=("", *CONTROLLERS))
    mode: str = _p("lockstep", "", "lockstep: compute on each stamped state message (deterministic); realtime: own "
                   "timers", choices=("lockstep", "realtime"))
    allow_violations: bool = _p(False, "", "start even if the parameters violate the paper's conditions (warn "
                                "instead)")
    recorder_present: bool = _p(False, "", "lockstep: a recorder subscribes to every output; wait for it before "
                                "taking inputs, so the bag holds every message")
    recorder_pid: int = _p(0, "", "process id of the recorder (0 = unknown): a stopping node does not wait for the "
                           "acknowledgements of a recorder that is gone", 0, 2**31 - 1)
    time_scale: float = _p(1.0, "sim s / wall s", "realtime mode: sim seconds per wall second (the loops' wall-clock "
                           "timers are scaled)", 0.0, 1000.0, lo_open=True)
    drain_timeout: float = _p(10.0, "s", "wall s a stopping node waits for the recorder to acknowledge everything "
                              "it published; a node stopped with samples unacknowledged exits with status 6 (the bag "
                              "lacks its last messages)", 0.0, 3600.0)


@dataclass(frozen=True)
class PlantOptions:
    """How plant_simulator runs a flight (its end, lockstep handshakes, realtime limits)."""
    duration: float = _p(0.0, "s", "sim time to run; 0 = until stopped (default: the scenario's)", 0.0,
                         MAX_DURATION_S)
    input_barriers: tuple = _p((-1.0,), "s", "lockstep: sim times at which to hold until input_barrier_counts "
                               "scheduled inputs have arrived (negative = none)", items=float)
    input_barrier_counts: tuple = _p((0,), "", "cumulative number of scheduled fault/wind messages required at each "
                                     "barrier", 0, 2**31 - 1, items=int)
    wait_subscribers: int = _p(2, "", "start once odometry has this many subscribers", 0, 1000)
    clock_rate: float = _p(40.0, "Hz", "lockstep: /clock rate, a divisor of the plant rate that falls on position "
                           "ticks; realtime publishes /clock with every odometry", 0.0, 60000.0, lo_open=True)
    start_delay: float = _p(0.2, "s", "wall time to wait after discovery before the first tick", 0.0, 60.0)
    sensors: str = _p("", "", "measured state published on odometry (vtolft_ros.core.sensors): '' = the scenario's "
                      "sensors section, off, mocap, onboard; when on, the true state goes to ground_truth/odometry")
    stall_timeout: float = _p(10.0, "s", "lockstep: end the run with an error if no progress for this many wall "
                              "seconds", 0.0, 1e6, lo_open=True)
    max_lag: float = _p(2.0, "s", "realtime: wall s behind the wall clock (x time_scale) beyond which a loop that "
                        "also runs at less than half the requested rate ends the run as 'cannot keep up' (exit 5); "
                        "from 0.5 s behind it is reported (warning, /diagnostics WARN)", 0.0, 1e6, lo_open=True)
    cmd_timeout: float = _p(0.5, "s", "realtime: sim s without a valid rotor_thrust_cmd during which the last "
                            "command is held; then thrust is cut (all rotors 0) until commands return", 0.0, 1e6,
                            lo_open=True)


@dataclass(frozen=True)
class PositionOptions:
    """How position_controller runs."""
    odometry_timeout: float = _p(0.5, "s", "realtime: sim s without valid odometry after which the controller stops "
                                 "commanding and reports it", 0.0, 1e6, lo_open=True)


@dataclass(frozen=True)
class AttitudeOptions(PositionOptions):
    """How attitude_controller runs: odometry_timeout as position_controller, and its realtime failsafe (PX4-like)."""
    setpoint_timeout: float = _p(1.0, "s", "realtime: sim s without a fresh setpoint pair before the failsafe (level "
                                 "attitude at hover thrust, then a controlled descent); PX4 COM_OF_LOSS_T", 0.0, 1e6,
                                 lo_open=True)
    failsafe_hold: float = _p(2.0, "s", "realtime failsafe: sim s of level hover before the controlled descent", 0.0,
                              1e6, lo_open=True)
    failsafe_descent_rate: float = _p(0.7, "m/s", "realtime failsafe: descent speed; PX4 MPC_LAND_SPEED", 0.0, 100.0,
                                      lo_open=True)


@dataclass(frozen=True)
class RecorderOptions:
    """How the recorder (vtolft_ros.bag.recorder) records."""
    output: str = _p("", "", "bag directory to write (required; must not exist)")
    topics: tuple = _p((), "", "absolute names of the topics to record (default: every topic of vtolft_ros.topics "
                       "under namespace)", items=str)
    types: tuple = _p((), "", "their message types, one per topic (default: from vtolft_ros.topics)", items=str)
    namespace: str = _p("/vtol", "", "vehicle namespace of the default topics (vtolft_ros.topics.DEFAULT_NAMESPACE)")
    qos_depth: int = _p(0, "messages", "subscription history depth (0 = keep all: the loop's QoS, nothing lost)",
                        0, 1_000_000)
    flush_interval: float = _p(0.5, "s", "wall time after which an open chunk is written out (what a SIGKILL can "
                               "lose)", 0.0, 3600.0, lo_open=True)
    foxglove_port: int = _p(0, "", "serve every recorded topic live on this Foxglove WebSocket port (0 = off)", 0,
                            65535)


#: the runtime options each executable's node declares, beside :class:`NodeOptions` (which every loop node has)
NODE_OPTIONS: dict[str, type | None] = {"plant_simulator": PlantOptions, "position_controller": PositionOptions,
                                        "attitude_controller": AttitudeOptions, "fault_estimator": None,
                                        "recorder": RecorderOptions}


def node_groups(node: str, controller: str) -> dict[str, tuple | None]:
    """The core parameter groups node ``node`` declares when it runs ``controller``: {group: None (every field)
    or a tuple of the fields it uses}. A node declares only what it uses; the rest of its :class:`Params`
    (which :func:`check_conditions` needs whole) comes from its scenario and params file."""
    est: dict[str, tuple | None] = ({"observer": None} if controller == "observer" else
                                    {"pid": None} if controller == "pid" else {})
    obs: dict[str, tuple | None] = {"observer": None} if controller == "observer" else {}
    table: dict[str, dict[str, tuple | None]] = {
        "plant_simulator": {"vehicle": None, "plant": None, "position": ("rate_hz",), "attitude": ("rate_hz",)},
        "position_controller": {"vehicle": None, "position": None, **est},
        "attitude_controller": {"vehicle": None, "attitude": None, "position": ("rate_hz",), **est},
        "fault_estimator": {"vehicle": None, "position": None, "attitude": None, "diagnosis": None, **obs},
    }
    if node not in table:
        raise ConfigError(f"unknown node {node!r}; nodes with parameter groups: {', '.join(table)}")
    return table[node]


def node_keys(node: str, controller: str) -> list:
    """The core parameter names (``group.field``) node ``node`` declares for ``controller``."""
    out = []
    for g, fields_ in node_groups(node, controller).items():
        names = fields_ or tuple(f.name for f in dataclasses.fields(GROUP_CLASSES[g]))
        out += [f"{g}.{n}" for n in names]
    return out


def describe_options(cls) -> dict:
    """{name: metadata dict (unit, description, min, max, choices, items, default)} of runtime options ``cls``."""
    default = cls()
    return {f.name: {**f.metadata, "default": getattr(default, f.name)} for f in dataclasses.fields(cls)}


# ----------------------------------------------------------------------------------------------
# construction and per-field validation

def _coerce(cls, name: str, value: Any, default: Any, where: str):
    """Check one value against its default's type (bool, str, int, float; a tuple: a vector of as many
    numbers, or a list of ``items``) and its metadata (range, choices); return it coerced."""
    meta = {f.name: f for f in dataclasses.fields(cls)}[name].metadata
    key = f"{where}.{name}" if where else name

    def one(v, ty, label):
        if ty in (bool, str):
            if not isinstance(v, ty):
                raise ConfigError(f"{label}: expected {'true or false' if ty is bool else 'a string'}, got {v!r}")
            if meta["choices"] is not None and v not in meta["choices"]:
                raise ConfigError(f"{label} = {v!r}: must be one of {', '.join(map(repr, meta['choices']))} "
                                  f"({meta['description']})")
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (ty is int and not float(v).is_integer()):
            raise ConfigError(f"{label}: expected {'an integer' if ty is int else 'a number'} "
                              f"({meta['unit'] or 'unitless'}), got {v!r}")
        v = ty(v)
        if not math.isfinite(v):
            raise ConfigError(f"{label}: must be finite, got {v!r}")
        lo, hi = meta["min"], meta["max"]
        if lo is not None and (v < lo or (meta["lo_open"] and v == lo)):
            rel = ">" if meta["lo_open"] else ">="
            raise ConfigError(f"{label} = {v}: must be {rel} {lo} {meta['unit']} ({meta['description']})")
        if hi is not None and v > hi:
            raise ConfigError(f"{label} = {v}: must be <= {hi} {meta['unit']} ({meta['description']})")
        return v

    if not isinstance(default, tuple):
        return one(value, type(default), key)
    if meta["items"] is not None:        # a list of any length
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return tuple(one(v, meta["items"], f"{key}[{i}]") for i, v in enumerate(value))
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * len(default)    # a vector: one number stands for every component
    if not isinstance(value, (list, tuple)) or len(value) != len(default):
        raise ConfigError(f"{key}: expected a list of {len(default)} numbers ({meta['unit']}), got {value!r}")
    return tuple(one(v, float, f"{key}[{i}]") for i, v in enumerate(value))


def make_group(cls, values: dict | None, where: str = ""):
    """Build one parameter group (or runtime options, e.g. :class:`PlantOptions`) from a dict, others at their
    defaults, rejecting unknown keys (typos) and bad values (type, range, choices, list items)."""
    values = {} if values is None else values
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: expected a mapping of parameters, got {values!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(map(str, set(values) - set(fields)))
    if unknown:
        import difflib
        hints = []
        for u in unknown:
            close = difflib.get_close_matches(u, list(fields), n=1, cutoff=0.6)
            hints.append(f"{u} (did you mean {close[0]}?)" if close else u)
        raise ConfigError(f"{where + ': ' if where else ''}unknown parameter(s) {', '.join(hints)}; known: "
                          f"{', '.join(fields)}")
    default = cls()
    kwargs = {k: _coerce(cls, k, v, getattr(default, k), where) for k, v in values.items()}
    return cls(**kwargs)


def params_from_dict(data: dict, where: str = "params") -> Params:
    """Params from a nested dict {group: {field: value}}; unknown groups or fields are errors."""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of parameter groups, got {type(data).__name__}")
    unknown = sorted(map(str, set(data) - set(GROUP_CLASSES)))
    if unknown:
        raise ConfigError(f"{where}: unknown parameter group(s) {', '.join(unknown)}; known: {', '.join(GROUP_CLASSES)}")
    return Params(**{g: make_group(cls, data.get(g), f"{where}: {g}") for g, cls in GROUP_CLASSES.items()})


def unflatten(flat: dict) -> dict:
    """{'position.k1': v} -> {'position': {'k1': v}} (ROS parameter names to nested groups)."""
    out: dict = {}
    for key, value in flat.items():
        group, _, name = key.partition(".")
        if not name:
            raise ConfigError(f"parameter {key!r}: expected 'group.name' (groups: {', '.join(GROUP_CLASSES)})")
        out.setdefault(group, {})[name] = value
    return out


def flatten(params: Params) -> dict:
    """Params -> {'group.field': value} (ROS parameter names); tuples become lists."""
    out = {}
    for g in GROUP_CLASSES:
        grp = getattr(params, g)
        for f in dataclasses.fields(grp):
            v = getattr(grp, f.name)
            out[f"{g}.{f.name}"] = list(v) if isinstance(v, tuple) else v
    return out


def describe() -> dict:
    """{'group.field': metadata dict (unit, description, min, max, default)} for declaring ROS parameters."""
    return {f"{g}.{k}": m for g, cls in GROUP_CLASSES.items() for k, m in describe_options(cls).items()}


def replace(params: Params, **groups) -> Params:
    """Copy of params with some groups replaced by dicts of overrides, e.g. replace(p, position={'alpha_p': 0.5})."""
    kwargs = {}
    for g, over in groups.items():
        grp = getattr(params, g)
        merged = {f.name: getattr(grp, f.name) for f in dataclasses.fields(grp)}
        merged.update(over)
        kwargs[g] = make_group(GROUP_CLASSES[g], merged, g)
    return dataclasses.replace(params, **kwargs)


# ----------------------------------------------------------------------------------------------
# files

def read_yaml(path: Path) -> Any:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror}); check the path") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text (UTF-8) file (byte {exc.start}: {exc.reason}); give a YAML file") \
            from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        loc = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise ConfigError(f"{path}: malformed YAML{loc}: {problem}") from None
    except RecursionError:
        raise ConfigError(f"{path}: YAML nested too deeply to be a scenario or parameter file") from None


def ros_parameters_section(data: Any, path: Path, node: str = "/**") -> dict:
    """The ``ros__parameters`` mapping of ``node`` (or of the ``/**`` wildcard) in a params file."""
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{path}: not a ROS 2 params file (expected '/**:' or '<node>:' with 'ros__parameters:')")
    merged: dict = {}
    found = False
    for key in ("/**", node, node.lstrip("/")):
        section = data.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ConfigError(f"{path}: section {key!r} has no 'ros__parameters' mapping")
        rp = section["ros__parameters"] or {}
        if not isinstance(rp, dict):
            raise ConfigError(f"{path}: {key}.ros__parameters must be a mapping")
        for g, vals in rp.items():
            merged[g] = {**merged[g], **vals} if isinstance(vals, dict) and isinstance(merged.get(g), dict) else vals
        found = True
    if not found:
        raise ConfigError(f"{path}: no '/**' or '{node}' section with ros__parameters")
    return merged


def load_params(path: Path) -> Params:
    """Load a preset/params file (ROS 2 params format). Only parameter groups are accepted."""
    path = Path(path)
    section = ros_parameters_section(read_yaml(path), path)
    # nested groups, or flat dotted names as `ros2 param dump` writes them
    nested: dict = {}
    for k, v in section.items():
        if not isinstance(k, str):
            raise ConfigError(f"{path}: parameter name {k!r} is not a string (expected a group such as 'position' or "
                              "a dotted name such as 'position.k1')")
        g, dot, n = k.partition(".")
        if not dot and not isinstance(v, dict):
            raise ConfigError(f"{path}: '{k}' should be a parameter group (a mapping), got {v!r}")
        nested.setdefault(g, {}).update({n: v} if dot else v)
    return params_from_dict(nested, where=str(path))


def params_file_text(sections: dict) -> str:
    """The one writer of ROS 2 params files: ``sections`` {node pattern (``/**``, ``/vtol/plant_simulator``):
    {parameter name: value}} as params-file YAML; dotted names (``position.k1``) are written nested in
    their group, tuples as lists."""
    doc = {}
    for node, values in sections.items():
        nested: dict = {}
        for k, v in values.items():
            v = list(v) if isinstance(v, tuple) else v
            g, dot, n = k.partition(".")
            if dot:
                nested.setdefault(g, {})[n] = v
            else:
                nested[k] = v
        doc[node] = {"ros__parameters": nested}
    return yaml.safe_dump(doc, sort_keys=False)


def write_params_file(path: Path, sections: dict) -> Path:
    """Write :func:`params_file_text` of ``sections`` to ``path``; returns the path."""
    path = Path(path)
    path.write_text(params_file_text(sections))
    return path


def dump_params(params: Params, node: str = "/**") -> str:
    """Params as a ROS 2 params-file YAML text."""
    return params_file_text({node: flatten(params)})


def vehicle_name(node: str) -> str:
    """The name ``node`` declares the vehicle group under: ``vehicle`` on the plant (the truth), ``model``
    on the controllers and the fault_estimator (their nominal model of it)."""
    return "vehicle" if node == "plant_simulator" else "model"


def node_parameters(node: str, params: Params, controller: str, options: dict | None = None) -> dict:
    """Exactly the parameters ``node`` declares when it runs ``controller``, as {ROS name: value}: the core
    fields it uses (:func:`node_keys`; the vehicle under :func:`vehicle_name`) from ``params``, and
    ``options`` (runtime options of :class:`NodeOptions` and the node's own class in :data:`NODE_OPTIONS`,
    plus ROS's ``use_sim_time``), each checked against the schema."""
    flat = flatten(params)
    va = vehicle_name(node)
    out = {va + k[len("vehicle"):] if k.startswith("vehicle.") else k: flat[k] for k in node_keys(node, controller)}
    own = NODE_OPTIONS.get(node)
    classes: list = [NodeOptions] + ([own] if own is not None else [])
    for name, v in (options or {}).items():
        cls = next((c for c in classes if name in {f.name for f in dataclasses.fields(c)}), None)
        if cls is None and name != "use_sim_time":
            raise ConfigError(f"{node}: no runtime option {name!r}; known: "
                              f"{', '.join(f.name for c in classes for f in dataclasses.fields(c))}")
        if cls is not None:
            v = getattr(make_group(cls, {name: v}, where=node), name)
        out[name] = list(v) if isinstance(v, tuple) else v
    return out


# ----------------------------------------------------------------------------------------------
# the paper's conditions

def _quadratic_roots(a: float, b: float, c: float):
    disc = complex(b * b - 4 * a * c)
    r = disc ** 0.5
    return ((-b + r) / (2 * a), (-b - r) / (2 * a))


def hurwitz_attitude_roots(params: Params):
    """Roots of (43), 2 J_i s^2 + (1 + k3 k4) s + (2 k4 + J_i k3) = 0, for i = x, y, z."""
    a = params.attitude
    return [_quadratic_roots(2 * j, 1 + a.k3 * a.k4, 2 * a.k4 + j * a.k3) for j in params.vehicle.inertia]


def hurwitz_position_roots(params: Params):
    """Roots of (45), s^2 + 2 k2_i s + k1_i k2_i = 0, for i = x, y, z."""
    p = params.position
    return [_quadratic_roots(1.0, 2 * k2, k1 * k2) for k1, k2 in zip(p.k1, p.k2)]


def _discretised(gains, alpha: float, estimator: bool | None):
    """(dt, estimator on, beta, 1.0 / 0.0, the discrete 1/alpha) of a loop at ``gains.rate_hz`` whose estimator has
    the time constant ``alpha`` (s); ``estimator`` None: ``gains.estimator``."""
    dt = 1.0 / gains.rate_hz
    use_est = gains.estimator if estimator is None else estimator
    beta = 1.0 - math.exp(-dt / alpha)
    return dt, use_est, beta, 1.0 if use_est else 0.0, beta / dt


def _spectral_radius(A, use_est: bool) -> float:
    """max |eig| of the loop matrix A (its [error, rate] block alone without estimator); inf if A overflowed."""
    import numpy as np
    if not use_est:
        A = A[:2, :2]
    if not np.isfinite(A).all():   # absurd (e.g. denormal) values overflow: not a stable loop
        return math.inf
    return float(max(abs(np.linalg.eigvals(A))))


def discrete_spectral_radius_position(params: Params, axis: int = 0, estimator_time_constant: float | None = None,
                                      estimator: bool | None = None) -> float:
    """Spectral radius of the linearised position loop (one axis) discretised at the loop rate.

    State [p~, v~, v_v, v_u]: plant double integrator with zero-order-held command acceleration
    a = -k1 k2 p~ - 2 k2 v~ - u^ (linearised (11)), estimator (12)-(14) with exact filter updates
    and time constant ``estimator_time_constant`` (default alpha_p; the observer baseline is the same
    discrete filter with 1/L_p, see vtolft_ros.core.observer). ``estimator`` False (default: the
    preset's position.estimator) drops it: a = -k1 k2 p~ - 2 k2 v~ (the nonsingular baseline). Must be < 1.
    """
    import numpy as np
    p = params.position
    k1, k2 = p.k1[axis], p.k2[axis]
    alpha = p.alpha_p if estimator_time_constant is None else estimator_time_constant
    dt, use_est, beta, est, ia = _discretised(p, alpha, estimator)   # ia: as in vtolft_ros.core.estimator
    # a = c . x
    c = np.array([-k1 * k2, -2 * k2 - est * ia, est * ia, -est])
    A = np.zeros((4, 4))
    A[0] = [1, dt, 0, 0] + 0.5 * dt * dt * c
    A[1] = [0, 1, 0, 0] + dt * c
    A[2] = [0, beta, 1 - beta, 0]
    A[3] = [0, 0, 0, 1 - beta] - beta * c  # v_u filters g e3 + p0'' - u0 = -a
    return _spectral_radius(A, use_est)


def discrete_spectral_radius_attitude(params: Params, axis: int = 0, estimator_time_constant: float | None = None,
                                      estimator: bool | None = None) -> float:
    """Spectral radius of the linearised attitude loop (one axis) discretised at the loop rate.

    Small-angle model around hover: q~r' = w~/2, J w~' = tau (zero-order hold). Control (24):
    tau = -q~r - k4 s - Q_r - tau^, s = w~ + k3 q~r, Q_r = k3 J w~/2 (or k3 w~/2 in the literal
    form), estimator (25)-(27) with time constant ``estimator_time_constant`` (default alpha_a; the observer:
    1/L_a). State [q~r, w~, v_s, v_tau]; without estimator (``estimator`` False, default the preset's
    attitude.estimator) [q~r, w~]. Must be < 1.
    """
    import numpy as np
    a = params.attitude
    J = params.vehicle.inertia[axis]
    alpha = a.alpha_a if estimator_time_constant is None else estimator_time_constant
    dt, use_est, beta, est, ia = _discretised(a, alpha, estimator)
    jq = J if a.qr_inertia else 1.0
    # s = [k3, 1, 0, 0] . x ; Q_r = [0, k3 jq / 2, 0, 0] . x
    s = np.array([a.k3, 1.0, 0, 0])
    qr = np.array([0, a.k3 * jq / 2, 0, 0])
    tau_hat = est * (np.array([0, 0, -ia, 1.0]) + J * s * ia)
    tau = -np.array([1.0, 0, 0, 0]) - a.k4 * s - qr - tau_hat
    A = np.zeros((4, 4))
    A[0] = [1, dt / 2, 0, 0] + dt * dt / (4 * J) * tau
    A[1] = [0, 1, 0, 0] + dt / J * tau
    A[2] = beta * J * s + np.array([0, 0, 1 - beta, 0])
    A[3] = np.array([0, 0, 0, 1 - beta]) + beta * (-qr - tau)
    return _spectral_radius(A, use_est)


@dataclass
class ConditionReport:
    """Result of :func:`check_conditions`: ``violations`` empty means every condition holds."""
    a0_bar: float
    prop1_bound: float
    violations: list
    details: dict

    @property
    def ok(self) -> bool:
        return not self.violations

    def raise_if_violated(self, where: str = "parameters"):
        if self.violations:
            raise ConditionError(f"{where} violate the paper's conditions:\n  - " + "\n  - ".join(self.violations)
                                 + "\nFix the named parameters (see config/README or the paper's Sections 3 and 6.1).")


def loop_under_test(params: Params, controller: str) -> dict:
    """What the linear analysis of ``controller`` uses: {"estimator": bool per loop, "tau_p", "tau_a" (s)}.

    proposed: the dynamics estimators, alpha_p / alpha_a; observer: the disturbance observer, which in discrete
    time is the same first-order filter with time constant 1/L_p, 1/L_a (vtolft_ros.core.observer);
    nonsingular: no estimator in either loop. (A preset's position/attitude.estimator = False also removes it.)"""
    p, a = params.position, params.attitude
    if controller == "nonsingular":
        return {"estimator_p": False, "estimator_a": False, "tau_p": None, "tau_a": None}
    if controller == "observer":
        return {"estimator_p": p.estimator, "estimator_a": a.estimator, "tau_p": 1.0 / params.observer.l_p,
                "tau_a": 1.0 / params.observer.l_a}
    return {"estimator_p": p.estimator, "estimator_a": a.estimator, "tau_p": p.alpha_p, "tau_a": a.alpha_a}


def check_conditions(params: Params, a0_bar: float, controller: str = "proposed") -> ConditionReport:
    """Check the paper's conditions for ``params`` flown by ``controller`` on a trajectory with sup|p0''| = ``a0_bar``.

    Checks Assumption 1 (a0_bar < g), Assumption 2 (u_bar < g - a0_bar; only with a position estimator),
    Proposition 1 (without estimator the saturated estimate is absent: kappa_2z < (g - a0_bar)/2), the Hurwitz
    conditions (43) and (45), and discrete-time stability at the loop rates of the loop actually flown
    (:func:`loop_under_test`: observer with L_p/L_a, nonsingular without estimator). The pid controller gets
    Assumption 1 only; its loop is NOT analysed here (its gains are PX4's, not the paper's): ``details["loop"]``
    says so, and no spectral radius is reported.
    """
    v, p = params.vehicle, params.position
    g = v.gravity
    out = []
    if a0_bar >= g:
        out.append(f"Assumption 1: sup|p0''| = {a0_bar:.3f} m/s^2 must be < g = {g}")
    if controller == "pid":
        bound = (g - a0_bar - p.u_bar - p.delta_u_bar) / 2
        details: dict = {"prop1_bound": bound, "loop": "pid: not analysed (PX4-style cascade; only Assumption 1 "
                                                         "is checked)"}
        return ConditionReport(a0_bar, bound, out, details)
    lut = loop_under_test(params, controller)
    est_p = lut["estimator_p"]
    bound = (g - a0_bar - p.u_bar - p.delta_u_bar) / 2 if est_p else (g - a0_bar) / 2
    details = {"prop1_bound": bound}
    details["loop"] = f"{controller}: " + ", ".join(
        f"{loop}: " + (f"estimator time constant {tau:.4g} s" if e else "no estimator")
        for loop, e, tau in (("position", est_p, lut["tau_p"]), ("attitude", lut["estimator_a"], lut["tau_a"])))
    if est_p and p.u_bar >= g - a0_bar:
        out.append(f"Assumption 2: position.u_bar = {p.u_bar} must be < g - a0_bar = {g - a0_bar:.3f} m/s^2")
    if p.k2[2] >= bound:
        expl = (f"(g - a0_bar - u_bar - delta_u_bar)/2 = ({g} - {a0_bar:.3f} - {p.u_bar} - {p.delta_u_bar})/2" if est_p
                else f"(g - a0_bar)/2 = ({g} - {a0_bar:.3f})/2 (no estimator)")
        out.append(f"Proposition 1: position.k2[2] (kappa_2z) = {p.k2[2]} must be < {expl} = {bound:.3f} "
                   "(non-singular extraction)")
    for eq, roots_xyz, gains in (("43", hurwitz_attitude_roots(params), "attitude.k3, attitude.k4"),
                                 ("45", hurwitz_position_roots(params), "position.k1, position.k2")):
        for i, roots in enumerate(roots_xyz):
            if any(not r.real < 0 for r in roots):   # (NaN roots of absurd values fail too)
                out.append(f"Hurwitz ({eq}), axis {'xyz'[i]}: roots {roots} not in the open left half-plane ({gains})")
    gains_p = "position.k1, position.k2" + (", observer.l_p" if controller == "observer" and est_p else
                                             ", position.alpha_p" if est_p else "")
    for i in range(3):
        rp = discrete_spectral_radius_position(params, i, lut["tau_p"], est_p)
        details[f"rho_position_{'xyz'[i]}"] = rp
        if rp >= 1.0:
            out.append(f"discrete stability, position loop axis {'xyz'[i]} at {p.rate_hz:g} Hz: spectral radius "
                       f"{rp:.3f} >= 1 ({gains_p})")
        ra = discrete_spectral_radius_attitude(params, i, lut["tau_a"], lut["estimator_a"])
        details[f"rho_attitude_{'xyz'[i]}"] = ra
        if ra >= 1.0:
            J = v.inertia[i]
            out.append(f"discrete stability, attitude loop axis {'xyz'[i]} at {params.attitude.rate_hz:g} Hz: "
                       f"spectral radius {ra:.3f} >= 1 (attitude.k4 Ts/J = "
                       f"{params.attitude.k4 / params.attitude.rate_hz / J:.2f}; keep it well below 2: lower "
                       "attitude.k4)")
    return ConditionReport(a0_bar, bound, out, details)
