# SPDX-License-Identifier: Apache-2.0
"""Measured state: what the controllers receive instead of the plant's true state (no ROS).

The paper's experiments (Section 6) fed the controllers motion-capture position and velocity and
IMU attitude and rate, at 120-200 Hz, with noise and a few milliseconds of delay. This module
turns the plant's true state x = [p, v, q, w] (world ENU position m, world velocity m/s, attitude
quaternion world <- body FLU, body rate rad/s) into that measurement, seeded and deterministic, so
the in-process loop (:mod:`vtolft_ros.core.simulation`) and the plant node (which applies it before
publishing ``odometry``) produce the same samples bit for bit.

Model, per sample n taken at plant tick j_n = n * S (S = plant rate / ``rate_hz``, an integer):

- p_m = p + sigma_p e_p, v_m = v + sigma_v e_v (world frame; e ~ N(0, I_3));
- q_m = q (x) exp(d theta / 2), d theta = sigma_q e_q (a small rotation about the body axes, rad);
- w_m = w + sigma_w e_w + b_n, b_n = b_{n-1} + sigma_b sqrt(T_s) e_b, b_0 = 0 (rate-bias random
  walk, T_s = 1 / rate_hz; sigma_b in rad/s per sqrt(s));
- latency: the sample taken at tick j becomes available at tick j + D (D = ``latency_steps``
  plant steps, one delay for every quantity);
- rate: at tick k the controllers get the newest available sample (zero-order hold between
  samples) together with its tick j (its stamp j dt). Before the first sample is available
  (k < D) they get that first sample (the vehicle rests on the ground at the start).

With every sigma = 0 the measurement is exactly the true state of tick j (adding 0.0 and
multiplying by the unit quaternion are exact), so a latency-only model delays the controllers'
input by exactly D steps.

Profiles (typical values; the sources are quoted so a user can replace them with their own):

``mocap`` - the paper's lab set-up: motion capture for position/velocity, IMU for attitude/rate.
    rate 200 Hz (motion capture runs at 100-360 Hz, e.g. OptiTrack Prime 240 Hz, Vicon Vantage
    up to 330 Hz at full resolution; 200 Hz is the paper's attitude-loop rate and divides the
    600 Hz plant), latency 3 steps = 5 ms (Vicon quotes ~3 ms system latency, plus network and
    the flight computer's link), position sigma 0.5 mm (Merriaux et al., "A Study of Vicon System
    Positioning Performance", Sensors 17(7) 1591, 2017: sub-millimetre static jitter), velocity
    sigma 0.01 m/s (a filtered derivative of the position), attitude sigma 0.1 deg, rate sigma
    0.005 rad/s (MPU-6000 class gyro, 0.005 deg/s/sqrt(Hz) datasheet noise density, raised for
    propeller vibration), no rate-bias walk.
``onboard`` - an onboard estimator (IMU + GPS/vision fusion, PX4 EKF2 class): its output
    predictor publishes the delay-compensated state at the IMU rate, so rate 200 Hz and latency
    3 steps = 5 ms (about one IMU sample), but larger errors: position sigma 2 cm, velocity sigma 0.05 m/s,
    attitude sigma 0.5 deg, rate sigma 0.015 rad/s (PX4's EKF2_GYR_NOISE default), rate-bias
    walk 0.001 rad/s per sqrt(s) (PX4's EKF2_GYR_B_NOISE default, 1e-3 rad/s^2).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import repeat
from typing import Any

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class SensorParams:
    """The measurement model (see the module docstring). Units: SI; attitude_std in rad."""
    rate_hz: float = 600.0          #: measurement rate, Hz; must divide the plant rate
    latency_steps: int = 0          #: D, plant steps between a sample and its delivery
    position_std: float = 0.0       #: sigma_p, m (world, per axis)
    velocity_std: float = 0.0       #: sigma_v, m/s (world, per axis)
    attitude_std: float = 0.0       #: sigma_q, rad (small rotation about each body axis)
    rate_std: float = 0.0           #: sigma_w, rad/s (body, per axis)
    rate_bias_walk: float = 0.0     #: sigma_b, rad/s per sqrt(s) (body, per axis)
    seed: int = 0                   #: noise seed
    profile: str = "custom"         #: name shown in reports

    def describe(self) -> str:
        return (f"{self.profile}: {self.rate_hz:g} Hz, latency {self.latency_steps} plant steps, sigma p "
                f"{self.position_std * 1e3:g} mm, v {self.velocity_std:g} m/s, attitude "
                f"{math.degrees(self.attitude_std):g} deg, rate {self.rate_std:g} rad/s, rate-bias walk "
                f"{self.rate_bias_walk:g} rad/s/sqrt(s), seed {self.seed}")

    def scaled(self, noise: float = 1.0, **changes) -> "SensorParams":
        """A copy with every noise sigma multiplied by ``noise`` and other fields replaced."""
        return dataclasses.replace(self, position_std=self.position_std * noise, velocity_std=self.velocity_std * noise,
                                   attitude_std=self.attitude_std * noise, rate_std=self.rate_std * noise,
                                   rate_bias_walk=self.rate_bias_walk * noise, **changes)


PROFILES = {
    "mocap": SensorParams(rate_hz=200.0, latency_steps=3, position_std=0.0005, velocity_std=0.01,
                          attitude_std=math.radians(0.1), rate_std=0.005, rate_bias_walk=0.0, profile="mocap"),
    "onboard": SensorParams(rate_hz=200.0, latency_steps=3, position_std=0.02, velocity_std=0.05,
                            attitude_std=math.radians(0.5), rate_std=0.015, rate_bias_walk=0.001, profile="onboard"),
}

_FIELDS = {f.name for f in dataclasses.fields(SensorParams)} - {"profile"}


def sensors_from_spec(spec, where: str = "sensors") -> SensorParams | None:
    """A scenario's ``sensors:`` section: None/``off`` (perfect state), a profile name, or a mapping
    ``{profile: mocap, seed: 3, latency_steps: 6, ...}`` (fields override the profile's)."""
    if spec is None or spec is False or spec == "off":
        return None
    if isinstance(spec, str):
        spec = {"profile": spec}
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: expected off, a profile ({', '.join(PROFILES)}) or a mapping of "
                          f"{', '.join(sorted(_FIELDS | {'profile'}))}, got {spec!r}")
    unknown = sorted(map(str, set(spec) - _FIELDS - {"profile"}))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_FIELDS | {'profile'}))}")
    prof = spec.get("profile")
    if prof is None:
        base = SensorParams()
    elif prof in PROFILES:
        base = PROFILES[prof]
    else:
        raise ConfigError(f"{where}.profile: {prof!r} is not one of {', '.join(PROFILES)}")
    kw = {}
    for k, v in spec.items():
        if k == "profile":
            continue
        if k in ("latency_steps", "seed"):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < (2**32 if k == "seed" else 100_000):
                raise ConfigError(f"{where}.{k}: expected an integer >= 0{' (< 2^32)' if k == 'seed' else ''}, got {v!r}")
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{where}.{k}: expected a finite number >= 0, got {v!r}")
            v = float(v)
            if k == "rate_hz" and v <= 0:
                raise ConfigError(f"{where}.rate_hz: must be > 0 Hz")
        kw[k] = v
    out = dataclasses.replace(base, **kw)
    if prof is None or kw.keys() - {"seed"}:
        out = dataclasses.replace(out, profile=f"{prof or 'custom'}{'*' if prof and kw.keys() - {'seed'} else ''}")
    return out


def sample_divisor(params: SensorParams, plant_rate_hz: float) -> int:
    d = plant_rate_hz / params.rate_hz
    if abs(d - round(d)) > 1e-9 or round(d) < 1:
        ok = ", ".join(f"{plant_rate_hz / m:g}" for m in (1, 2, 3, 4, 5, 6, 10) if plant_rate_hz / m >= 1)
        raise ConfigError(f"sensors.rate_hz = {params.rate_hz:g} Hz must divide the plant rate {plant_rate_hz:g} Hz "
                          f"(samples fall on plant steps), e.g. {ok} Hz")
    return int(round(d))


_BLOCK = 2048
_ROW = struct.Struct("13d")     #: one noise row or one measured state, as 13 packed doubles
_pack_row = _ROW.pack
_NEVER = 1 << 62     #: SensorModel.next_change with no sample buffered


class SensorModel:
    """The measurement of one run: :meth:`record` at every sample instant (plant ticks k with k % div == 0),
    :meth:`measured` at the loop ticks. With :meth:`keep_history` it also keeps each delivered measurement (the
    in-process run's recording, :func:`vtolft_ros.core.simulation.simulate`; :meth:`deliveries`)."""

    def __init__(self, params: SensorParams, plant_rate_hz: float):
        self.params = params
        self.div = sample_divisor(params, plant_rate_hz)
        self.delay = int(params.latency_steps)
        self.ts = self.div / plant_rate_hz
        self.rng = np.random.default_rng(params.seed)
        #: no noise at all: the measurement is the (delayed, held) true state itself
        self.exact = not any((params.position_std, params.velocity_std, params.attitude_std, params.rate_std,
                              params.rate_bias_walk))
        self._bias = np.zeros(3)
        #: the noise rows, tuples (a new block when this one is used up; None without noise)
        self._rows: Iterator[Any] = repeat(None) if self.exact else iter(())
        #: the samples not yet delivered, oldest first: (tick j + D it becomes deliverable, tick j, true state,
        #: noise row)
        self.buf: deque[tuple[int, int, tuple, Any]] = deque()
        self._last_out: tuple | None = None      # the latest delivery (j, measured state): the hold
        #: :meth:`measured` at a tick k < next_change returns its previous output (the hold: no newer sample can be
        #: deliverable): the tick j + D of the oldest sample not yet delivered; -1 before the first call, _NEVER with
        #: none buffered
        self.next_change = -1
        #: with keep_history(): each delivered measurement, packed (13 doubles; not kept as tuples: the garbage
        #: collector would traverse them), and its sample's tick j (:meth:`deliveries`)
        self.history: list[bytes] | None = None
        self._history_j: list[int] = []

    def keep_history(self):
        """Keep every delivered measurement (memory grows with the run: in-process only); see :meth:`deliveries`."""
        self.history = []

    def deliveries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """With :meth:`keep_history`: per delivered sample, in order, the tick j + D from which it was deliverable,
        its tick j (int arrays) and the measured 13-vector (float array (n, 13), the state's units). Where
        :meth:`measured` was called, it returned the newest of these with j + D <= k (the first before any)."""
        j = np.array(self._history_j, np.int64)
        return j + self.delay, j, np.frombuffer(b"".join(self.history or ()), np.float64).reshape(-1, 13)

    def _noise_block(self):
        """Per sample: [dp(3), dv(3), dq(4), dw + bias(3)] for the next _BLOCK samples, an iterator of tuples."""
        p = self.params
        e = self.rng.standard_normal((_BLOCK, 15))
        th = p.attitude_std * e[:, 6:9]
        ang = np.sqrt((th * th).sum(axis=1))
        half = 0.5 * ang
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(ang > 0, np.sin(half) / np.where(ang > 0, ang, 1.0), 0.5)
        bias = self._bias + np.cumsum(p.rate_bias_walk * math.sqrt(self.ts) * e[:, 12:15], axis=0)
        self._bias = bias[-1].copy()
        out = np.empty((_BLOCK, 13))
        out[:, 0:3] = p.position_std * e[:, 0:3]
        out[:, 3:6] = p.velocity_std * e[:, 3:6]
        out[:, 6] = np.cos(half)
        out[:, 7:10] = s[:, None] * th
        out[:, 10:13] = p.rate_std * e[:, 9:12] + bias
        # each row becomes a tuple of floats only when it is used (record)
        return _ROW.iter_unpack(out.data)

    def record(self, k: int, x):
        """Sample instant ``k`` (a multiple of ``div``, ascending; callers check, it is the hot path) with true state
        ``x``."""
        try:
            r = next(self._rows)
        except StopIteration:
            self._rows = self._noise_block()
            r = next(self._rows)
        d = k + self.delay
        self.buf.append((d, k, x, r))
        if d < self.next_change:    # the oldest sample not yet delivered: the hold ends at its delivery
            self.next_change = d

    def measured(self, k: int):
        """(j, measured state) delivered at tick ``k``: the newest sample with j + D <= k (zero-order hold; before
        the first sample is available, the first sample). Between deliveries the same tuple (one comparison)."""
        if k < self.next_change:
            return self._last_out
        # the oldest buffered sample is deliverable (j + D <= k), or this is the first call (the first sample,
        # available or not); then any newer deliverable ones supersede it
        buf = self.buf
        e = buf.popleft()
        while buf and buf[0][0] <= k:
            e = buf.popleft()
        self.next_change = buf[0][0] if buf else _NEVER
        _d, j, x, r = e
        if r is None:
            m = x
        else:   # the module docstring's model: p + dp, v + dv, q (x) dq, w + dw + b (unpacked: the hot path)
            px, py, pz, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = x
            ex, ey, ez, eu, ev, ew, d0, d1, d2, d3, ep, eq, er = r
            m = (px + ex, py + ey, pz + ez, vx + eu, vy + ev, vz + ew,
                 q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3,
                 q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2,
                 q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1,
                 q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0,
                 wx + ep, wy + eq, wz + er)
        out = self._last_out = (j, m)
        h = self.history
        if h is not None:
            h.append(_pack_row(*m))
            self._history_j.append(j)
        return out
