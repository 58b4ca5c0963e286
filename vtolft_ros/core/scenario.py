# SPDX-License-Identifier: Apache-2.0
"""Scenarios: trajectory, initial state, fault and wind schedules, preset and overrides.

A scenario file (``config/scenarios/<name>.yaml``, or any path) looks like::

    name: case2
    description: ...
    preset: paper-experiment          # config/<preset>.yaml (ROS 2 params format)
    controller: proposed              # default controller for this scenario
    duration: 40.0                    # s
    steady_state_start: 10.0          # s, start of the MD/SD/RMSE window
    trajectory: {type: circle, radius: 0.5, omega: 0.5, climb_height: 1.0, climb_rate: 0.5}
    initial: {position: [0.5, 0, 0], euler_deg: [0, 0, 0]}
    faults:                           # v_i, loss of effectiveness, 0 <= v_i < 1
      - {t: 10, value: [0, 0, 0.10, 0.15]}
      - {t: 20, value: [0.30, 0, 0, 0]}
    wind:
      schedule: [{t: 0, value: [4, 0, 0]}]          # mean wind, m/s, world
      turbulence: {sigma: [0.3, 0.3, 0.15], length_scale: [200, 200, 50], airspeed: 4, seed: 1}
      gusts:                                         # optional, added to the mean and the turbulence
        - {type: sine, amplitude: [1, 0, 0], period: 4, phase: 0, offset: [0, 0, 0], start: 10, end: 30}
        - {type: 1-cosine, amplitude: [3, 0, 0], length: 20, speed: 4, start: 15}   # m/s, m, m/s, s
    sensors: mocap                    # measured state (core/sensors.py): off (default), mocap, onboard,
                                      # or {profile: mocap, seed: 2, latency_steps: 6, position_std: 0.001, ...}
    model_error: {mass: 1.2, inertia: [1.1, 1.1, 1.0], arm_length: 0.95, yaw_coefficient: 1.0}
                                      # the controllers' nominal model = the vehicle (truth) x these factors
    params: {position: {alpha_p: 0.3}}               # overrides on the preset
    metrics: {ct_threshold: 0.1, ct_hold: 1.0}       # m, s (convergence time definition)
"""

from __future__ import annotations

import dataclasses
import math
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from . import params as P
from .schedule import Schedule, validate_fault, validate_wind
from .trajectory import Trajectory, make_trajectory
from .sensors import SensorParams, sample_divisor, sensors_from_spec
from .wind import OneCosineGust, SineGust, TurbulenceParams

#: model_error factors (scenario key -> VehicleParams field); 1.0 = the controllers' model is exact
MODEL_ERROR_KEYS = {"mass": "mass", "inertia": "inertia", "arm_length": "arm_length",
                    "yaw_coefficient": "yaw_moment_coeff"}


def config_dir() -> Path:
    """The package's config directory (source tree, or the installed share/vtolft_ros/config)."""
    from ..resources import config_dir as _cd
    return Path(_cd())


def _exists(p: Path) -> bool:
    """Path.exists() that treats unusable names (NUL bytes, too long) as missing instead of raising."""
    with suppress(OSError, ValueError):
        return p.exists()
    return False


def preset_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and _exists(p):
        return p
    cand = config_dir() / f"{name}.yaml"
    if not _exists(cand):
        raise ConfigError(f"unknown preset {name!r}: no {cand}; available: {', '.join(list_presets())}")
    return cand


def list_presets():
    return sorted(p.stem for p in config_dir().glob("*.yaml"))


def list_scenarios():
    return sorted(p.stem for p in (config_dir() / "scenarios").glob("*.yaml"))


def load_preset(name: str) -> P.Params:
    return P.load_params(preset_path(name))


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    preset: str
    controller: str
    duration: float
    steady_state_start: float
    trajectory_spec: dict
    initial_position: tuple
    initial_euler_deg: tuple
    fault_schedule: Schedule
    wind_schedule: Schedule
    turbulence: TurbulenceParams
    params: P.Params
    ct_threshold: float = 0.1
    ct_hold: float = 1.0
    source: str = ""
    overrides: dict = field(default_factory=dict)
    gusts: tuple = ()                              #: SineGust / OneCosineGust, added to the wind
    sensors: SensorParams | None = None            #: measured state; None = the controllers see the true state
    model_error: dict = field(default_factory=dict)  #: factors on the vehicle for the controllers' model

    @property
    def has_model_error(self) -> bool:
        return any(v != 1.0 and v != (1.0, 1.0, 1.0) for v in self.model_error.values())

    def model_params(self) -> P.Params:
        """The controllers' parameters: ``params`` with the vehicle replaced by the nominal model
        (the true vehicle times the ``model_error`` factors); ``params`` itself is the plant's truth."""
        return apply_model_error(self.params, self.model_error)

    def describe_model_error(self) -> str:
        """'mass x1.2 (+20 %), ...' or 'none'."""
        parts = []
        for key, f in self.model_error.items():
            fs = f if isinstance(f, tuple) else (f,)
            if all(x == 1.0 for x in fs):
                continue
            txt = ", ".join(f"x{x:g} ({(x - 1) * 100:+.0f} %)" for x in fs)
            parts.append(f"{key} {txt}" if len(fs) == 1 else f"{key} [{txt}]")
        return "; ".join(parts) or "none"

    def trajectory(self) -> Trajectory:
        return make_trajectory(self.trajectory_spec)

    def a0_bar(self) -> float:
        """sup |p0''| over the run (Assumption 1), m/s^2 (computed once)."""
        cached = self.__dict__.get("_a0_bar")
        if cached is None:
            cached = self.trajectory().a0_bar(self.duration)
            object.__setattr__(self, "_a0_bar", cached)
        return cached

    def fault_events(self):
        return self.fault_schedule.events()

    def wind_events(self):
        return self.wind_schedule.events()

    def with_params(self, params: P.Params) -> "Scenario":
        return dataclasses.replace(self, params=params)

    def with_sensors(self, sensors: SensorParams | None) -> "Scenario":
        return dataclasses.replace(self, sensors=sensors)

    def with_model_error(self, model_error: dict) -> "Scenario":
        return dataclasses.replace(self, model_error=parse_model_error(model_error, "model_error"))


def apply_model_error(params: P.Params, factors: dict) -> P.Params:
    """``params`` with its vehicle scaled by the model-error factors (see MODEL_ERROR_KEYS)."""
    if not factors:
        return params
    v = params.vehicle
    over = {}
    for key, f in factors.items():
        name = MODEL_ERROR_KEYS[key]
        cur = getattr(v, name)
        over[name] = tuple(c * x for c, x in zip(cur, f)) if isinstance(cur, tuple) else cur * f
    return P.replace(params, vehicle=over)


def parse_model_error(spec, where: str) -> dict:
    if spec is None:
        return {}
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: expected a mapping of factors {{{', '.join(MODEL_ERROR_KEYS)}}}, got {spec!r}")
    unknown = sorted(map(str, set(spec) - set(MODEL_ERROR_KEYS)))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(MODEL_ERROR_KEYS)}")
    out = {}
    for k, v in spec.items():
        vals = v if k == "inertia" else [v]
        if k == "inertia" and isinstance(v, (int, float)) and not isinstance(v, bool):
            vals = [v, v, v]
        if not isinstance(vals, (list, tuple)) or len(vals) != (3 if k == "inertia" else 1):
            raise ConfigError(f"{where}.{k}: expected {'3 factors [x, y, z]' if k == 'inertia' else 'a factor'}, got {v!r}")
        fs = []
        for x in vals:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or not 0.1 <= x <= 10:
                raise ConfigError(f"{where}.{k}: factors must be numbers in [0.1, 10] (1 = exact), got {x!r}")
            fs.append(float(x))
        out[k] = tuple(fs) if k == "inertia" else fs[0]
    return out


def _vec3(d, key, where, default, limit=1e3, positive=False):
    v = d.get(key, default)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v, v]
    out = validate_wind(v, f"{where}.{key}", limit=limit)
    if positive and any(x <= 0 for x in out):
        raise ConfigError(f"{where}.{key}: must be > 0, got {list(out)}")
    return out


def parse_gusts(spec, where: str, duration: float) -> tuple:
    if spec is None:
        return ()
    if not isinstance(spec, list):
        raise ConfigError(f"{where}: expected a list of gusts ({{type: sine, ...}} or {{type: 1-cosine, ...}})")
    out: list[SineGust | OneCosineGust] = []
    keys = {"sine": {"type", "amplitude", "period", "phase", "offset", "start", "end"},
            "1-cosine": {"type", "amplitude", "length", "speed", "start"}}
    for i, g in enumerate(spec):
        w = f"{where}[{i}]"
        if not isinstance(g, dict) or g.get("type") not in keys:
            raise ConfigError(f"{w}: expected a mapping with type: sine or type: 1-cosine, got {g!r}")
        unknown = sorted(map(str, set(g) - keys[g["type"]]))
        if unknown:
            raise ConfigError(f"{w}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(keys[g['type']]))}")
        start = _num(g, "start", w, default=0.0, lo=0.0)
        if g["type"] == "sine":
            end = _num(g, "end", w, default=duration, lo=0.0)
            if end <= start:
                raise ConfigError(f"{w}.end = {end}: must be after start = {start}")
            out.append(SineGust(amplitude=_vec3(g, "amplitude", w, 0.0, 30.0), period=_vec3(g, "period", w, 10.0,
                                1e5, positive=True), phase=_vec3(g, "phase", w, 0.0, 1e3),
                                offset=_vec3(g, "offset", w, 0.0, 30.0), start=start, end=end))
        else:
            out.append(OneCosineGust(amplitude=_vec3(g, "amplitude", w, 0.0, 30.0),
                                     length=_num(g, "length", w, lo=0.0, lo_open=True),
                                     speed=_num(g, "speed", w, default=4.0, lo=0.0, lo_open=True), start=start))
    return tuple(out)


#: plausibility limits of the trajectory parameters (beyond them the reference or its derivatives
#: overflow or leave any simulated airspace)
_TRAJ_LIMITS = {"radius": (0.0, 1e4, "m"), "amplitude": (0.0, 1e4, "m"), "omega": (0.0, 100.0, "rad/s"),
                "phase": (-1e3, 1e3, "rad"), "climb_height": (-1e4, 1e4, "m"), "climb_rate": (0.0, 100.0, "1/s")}
MAX_DURATION_S = P.MAX_DURATION_S
#: ramps are played as steps of Schedule.ramp_step (0.05 s): bound the number of events they make
MAX_RAMP_EVENTS = 100_000

_KEYS = {"name", "description", "preset", "controller", "duration", "steady_state_start", "trajectory", "initial",
         "faults", "wind", "params", "metrics", "sensors", "model_error"}


def _num(d, key, where, default=None, lo=None, lo_open=False):
    v = d.get(key, default)
    if v is None:
        raise ConfigError(f"{where}: '{key}' is required")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}.{key}: expected a number, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ConfigError(f"{where}.{key} = {v}: must be {'>' if lo_open else '>='} {lo}")
    return float(v)


def _check_trajectory_ranges(traj, where):
    """Every number of a trajectory (the keys below and the centre) within its limits: finite, too (NaN/Inf would
    fly a NaN reference); make_trajectory rejects any other key and any non-number."""
    if not isinstance(traj, dict):
        return
    for k, (lo, hi, unit) in _TRAJ_LIMITS.items():
        v = traj.get(k)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and not lo <= abs(v) <= hi and not lo <= v <= hi:
            raise ConfigError(f"{where}.{k} = {v}: must be within [{lo:g}, {hi:g}] {unit}")
    c = traj.get("center")
    if isinstance(c, (list, tuple)):
        for i, x in enumerate(c):
            if isinstance(x, (int, float)) and not isinstance(x, bool) and not -1e4 <= x <= 1e4:
                raise ConfigError(f"{where}.center[{i}] = {x}: must be within [-1e4, 1e4] m")


def scenario_from_dict(data: dict, where: str = "scenario") -> Scenario:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping (see config/scenarios/*.yaml)")
    unknown = sorted(set(map(str, data)) - _KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_KEYS))}")
    name = str(data.get("name", Path(where).stem))
    preset = str(data.get("preset", "paper-sim"))
    controller = str(data.get("controller", "proposed"))
    if controller not in P.CONTROLLERS:
        raise ConfigError(f"{where}.controller: {controller!r} is not one of {', '.join(P.CONTROLLERS)}")
    duration = _num(data, "duration", where, lo=0.0, lo_open=True)
    if duration > MAX_DURATION_S:
        raise ConfigError(f"{where}.duration = {duration}: must be <= {MAX_DURATION_S:g} s")
    ss = _num(data, "steady_state_start", where, default=10.0, lo=0.0)
    if ss >= duration:
        raise ConfigError(f"{where}.steady_state_start = {ss} s must be before the end (duration = {duration} s)")
    traj = data.get("trajectory")
    _check_trajectory_ranges(traj, f"{where}.trajectory")
    try:
        make_trajectory(traj, f"{where}.trajectory")  # validate now
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigError(f"{where}.trajectory: {exc}") from None
    assert isinstance(traj, dict)   # make_trajectory raised a ConfigError for anything else
    init = data.get("initial", {}) or {}
    if not isinstance(init, dict) or set(init) - {"position", "euler_deg"}:
        raise ConfigError(f"{where}.initial: expected {{position: [x, y, z] m, euler_deg: [roll, pitch, yaw]}}")
    pos = validate_wind(init.get("position", [0, 0, 0]), f"{where}.initial.position", limit=1e4)
    eul = validate_wind(init.get("euler_deg", [0, 0, 0]), f"{where}.initial.euler_deg", limit=180.0)
    faults = _schedule(data.get("faults"), (0, 0, 0, 0), validate_fault, f"{where}.faults", duration)
    wind = data.get("wind", {}) or {}
    if not isinstance(wind, dict) or set(wind) - {"schedule", "turbulence", "gusts"}:
        raise ConfigError(f"{where}.wind: expected {{schedule: [...], turbulence: {{...}}, gusts: [...]}}")
    wind_s = _schedule(wind.get("schedule"), (0, 0, 0), validate_wind, f"{where}.wind.schedule", duration)
    gusts = parse_gusts(wind.get("gusts"), f"{where}.wind.gusts", duration)
    sensors = sensors_from_spec(data.get("sensors"), f"{where}.sensors")
    model_error = parse_model_error(data.get("model_error"), f"{where}.model_error")
    n_ramp = 0
    for sched in (faults, wind_s):
        for i, (_t, _v, ramp) in enumerate(sched.entries):
            if ramp > duration:
                raise ConfigError(f"{sched.where}[{i}].ramp = {ramp} s: must be <= the duration ({duration} s)")
            n_ramp += math.ceil(ramp / sched.ramp_step)
    if n_ramp > MAX_RAMP_EVENTS:
        raise ConfigError(f"{where}: the fault and wind ramps would make {n_ramp} input events (each ramp is played "
                          f"in steps of 0.05 s); at most {MAX_RAMP_EVENTS}: shorten the ramps")
    tb = wind.get("turbulence", {}) or {}
    tkeys = {f.name for f in dataclasses.fields(TurbulenceParams)}
    if not isinstance(tb, dict) or set(tb) - tkeys:
        raise ConfigError(f"{where}.wind.turbulence: unknown key(s); known: {', '.join(sorted(tkeys))}")
    seed = tb.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise ConfigError(f"{where}.wind.turbulence.seed: expected an integer in [0, 2^32), got {seed!r}")
    turb = TurbulenceParams(
        sigma=validate_wind(tb.get("sigma", [0, 0, 0]), f"{where}.wind.turbulence.sigma", limit=20.0),
        length_scale=validate_wind(tb.get("length_scale", [200, 200, 50]), f"{where}.wind.turbulence.length_scale",
                                   limit=1e5),
        airspeed=_num(tb, "airspeed", f"{where}.wind.turbulence", default=4.0, lo=0.0, lo_open=True), seed=seed)
    if any(s < 0 for s in turb.sigma) or any(L <= 0 for L in turb.length_scale):
        raise ConfigError(f"{where}.wind.turbulence: sigma must be >= 0 and length_scale > 0")
    try:
        base = load_preset(preset)
    except ConfigError as exc:
        raise ConfigError(f"{where}.preset: {exc}") from None
    overrides = data.get("params", {}) or {}
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}.params: expected a mapping of parameter groups")
    for g, v in overrides.items():
        if g not in P.GROUP_CLASSES:
            raise ConfigError(f"{where}.params: unknown parameter group {g!r}; known: {', '.join(P.GROUP_CLASSES)}")
        if not isinstance(v, dict):
            raise ConfigError(f"{where}.params.{g}: expected a mapping of parameters, got {v!r}")
    try:
        params = P.replace(base, **overrides) if overrides else base
    except ConfigError as exc:
        raise ConfigError(f"{where}.params.{exc}") from None
    if sensors is not None:
        try:
            sample_divisor(sensors, params.plant.rate_hz)
        except ConfigError as exc:
            raise ConfigError(f"{where}.{exc}") from None
    if model_error:
        try:
            apply_model_error(params, model_error)
        except ConfigError as exc:
            raise ConfigError(f"{where}.model_error: the controllers' model would be invalid: {exc}") from None
    metrics = data.get("metrics", {}) or {}
    if not isinstance(metrics, dict) or set(metrics) - {"ct_threshold", "ct_hold"}:
        raise ConfigError(f"{where}.metrics: known keys are ct_threshold (m) and ct_hold (s)")
    return Scenario(name=name, description=str(data.get("description", "")), preset=preset, controller=controller,
                    duration=duration, steady_state_start=ss, trajectory_spec=dict(traj),
                    initial_position=pos, initial_euler_deg=eul, fault_schedule=faults, wind_schedule=wind_s,
                    turbulence=turb, params=params,
                    ct_threshold=_num(metrics, "ct_threshold", f"{where}.metrics", default=0.1, lo=0.0, lo_open=True),
                    ct_hold=_num(metrics, "ct_hold", f"{where}.metrics", default=1.0, lo=0.0),
                    source=where, overrides=overrides, gusts=gusts, sensors=sensors, model_error=model_error)


def _schedule(entries, initial, validate, where, horizon=math.inf):
    if entries is not None and not isinstance(entries, list):
        raise ConfigError(f"{where}: expected a list of {{t: seconds, value: [...], ramp: seconds}}, got {entries!r}")
    try:
        return Schedule(entries, initial, validate, where, horizon=horizon)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def load_scenario(name_or_path: str) -> Scenario:
    """A bundled scenario by name (``paper-sim``, ``case2``, ...) or a YAML file path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or _exists(p):
        if not _exists(p):
            raise ConfigError(f"scenario file {p} does not exist")
        if p.is_dir():
            raise ConfigError(f"scenario {p} is a directory; give a scenario YAML file or a bundled name")
    else:
        p = config_dir() / "scenarios" / f"{name_or_path}.yaml"
        if not _exists(p):
            raise ConfigError(f"unknown scenario {name_or_path!r}; bundled: {', '.join(list_scenarios())} "
                              "(or give a path to a scenario YAML file)")
    return scenario_from_dict(P.read_yaml(p), where=str(p))
