# SPDX-License-Identifier: Apache-2.0
"""Per-rotor loss-of-effectiveness diagnosis from the two dynamics estimators (a diagnostic only).

The paper's scheme is passive: the estimators absorb a rotor fault into the lumped disturbances
tau_u and u_u, and no controller needs to know which rotor failed. This module reads that
information back out of the estimates. It never feeds back: nothing in the control loop reads its
output, and it reads no fault topic (only the plant, the recorder and the analysis see v).

Derivation (units: N, N m, m/s^2; frames: body FLU for torques, world ENU for u_u)
----------------------------------------------------------------------------------
Plant, eq. (6) with Remark 1: rotor i delivers f_i (1 - v_i) where f_i is the command *after*
the mixer's saturation (the ``rotor_thrust_cmd`` topic), so with A the 4x4 map of Remark 1
(rows T, tau_x, tau_y, tau_z; A = [[1, 1, 1, 1], [0, -l, 0, l], [l, 0, -l, 0], [C, -C, C, -C]])::

    [T; tau] = A f - A diag(f) v,   i.e.   T_f = sum_i v_i f_i,   tau_f = A_tau diag(f) v.

Attitude: eq. (23) lumps tau_u = d_tau - tau_f - J R~^T omega_c', and the estimator (25)-(27)
runs on x = J s, so tau_u^ is a *torque* in N m, body frame (J enters through x, not as a scale
of the estimate); Proposition 2's proof reads it as alpha_a tau_u^' + tau_u^ = tau_u. With
d_tau = 0 and omega_c' small, tau_u^ = filt_a(-A_tau diag(f) v).

Position: eq. (8) lumps u_u = d_t/m - T_f R_c e3/m (m/s^2, world), estimated by (12)-(14) as
alpha_p u_u^' + u_u^ = u_u. The collective-thrust residual is d_T = -T_f. Projecting on the body
z axis b3 = R e3 would leave the drag's component along b3, d_t.b3/m, in it (in 4 m/s wind about
0.06 N at the ~4.5 deg tilt the vehicle holds into the wind). Treating the aerodynamic force as
horizontal (d_t.e3 = 0: the wind is horizontal and the vehicle's climb speed is small) the world
z component isolates the thrust: u_u,z = -T_f b3_z/m, so d_T = m u_u^_z / b3_z (with R = R_c; the
form projected on b3, d_T = m u_u^.b3, is ``diagnosis.drag_horizontal: false``).

So the residuals are linear in v (the relation of the issue)::

    [d_T; d_tau] = -A diag(f) v                                         (*)

Estimator lag. Each estimate is a first-order-filtered residual with its own time constant
(alpha_a for tau_u^, alpha_p for u_u^). For a constant v, filt(-A diag(f) v) = -A diag(filt(f)) v
exactly, so (*) holds between the filtered estimates and the filtered commands. To use one
regressor for all four rows, each estimate is passed once more through the *other* estimator's
filter (cross-filtering): Y = filt_p(tau_u^), Z = filt_a(m u_u^_z / b3_z) and F = filt_a(filt_p(f)),
all exact discrete first-order updates at the attitude rate (as in core/estimator.py, with the
same one-tick delay: the estimate at tick k holds the residual up to tick k-1, so F takes in the
command of tick k-1). Then [Z; Y] = -A diag(F) v for constant v, and after a step of v the
estimate rises monotonically to it with the combined lag of both filters (~alpha_a + alpha_p).

Bounded least squares. The rows of A are orthogonal (norms 2, sqrt(2) l, sqrt(2) l, 2C), so
with W = diag(1/4, 1/(2 l^2), 1/(2 l^2), 1/(4 C^2)) (each residual row expressed as the rotor
thrust that makes it) A^T W A = I and, with w = -A^-1 [Z; Y] (the precomputed exact inverse of
the mixer, in N per rotor)::

    || W^1/2 (A diag(F) v + [Z; Y]) ||^2 = || diag(F) v - w ||^2 = sum_i (F_i v_i - w_i)^2.

The problem separates per rotor, and the bounded solution 0 <= v_i <= v_max (< 1) is exactly
v_i = clip(w_i / F_i, 0, v_max). The residual norm r = || diag(F) v - w || (N) is the part of the
lumped estimate that no loss of effectiveness explains (a rotor apparently producing *more* than
commanded: wind, ground contact, manoeuvres).

Confounders and their treatment
- wind drag along body z: removed by the horizontal-drag reading above (``drag_horizontal``);
  what is left (vertical drag, c_d v_z^2) enters d_T, i.e. 1/4 of it per rotor in w.
- estimator lag: cross-filtering makes the relation exact for constant v; during a change of v
  the estimate lags (the detection delay below includes it).
- saturation: with a rotor at 0 or f_max the controllers' torque/thrust commands differ from
  A f by an amount this module does not see, and the estimates absorb it. A saturation indicator
  (1 at a tick with a rotor within ``sat_tolerance`` of a bound) is filtered like F (S, the share
  of saturated ticks in the estimators' memory); it lowers the confidence by S, and while it is
  above ``sat_hold`` (default 1: never) the estimate is held (not updated).
- near-zero commands: v_i is unobservable when F_i ~ 0 (w_i ~ 0 too); below ``min_command`` the
  rotor's estimate is held and its confidence is 0 (the output stays in [0, v_max]).
- attitude tracking error (R != R_c), omega_c' in tau_u, vertical drag, ground contact before
  take-off: not modelled; they show as the no-fault spread of the estimate and in r.

Confidence (per rotor, 0..1): (1 - S) * s^2/(s^2 + r^2) * [F_i >= min_command], S the filtered
saturation indicator, s = ``noise_floor`` (N, the no-fault spread of w).

Onset detector (per rotor): a rotor is *detected* when v_i^ >= ``threshold`` (with confidence >=
``min_confidence``) holds without interruption for ``hold_s``; the event carries the confirmation
time and the start of that run (the estimated onset). It is *cleared* when v_i^ < threshold *
``clear_ratio`` for ``hold_s``. Pure Python on 4-tuples (~a few us per tick).
"""

from __future__ import annotations

from math import exp, isfinite

from .mixer import thrusts_from_wrench


class FaultEstimate(tuple):
    """(v, confidence, residual, saturation, events) of one tick.

    ``v``: estimated loss of effectiveness per rotor (4-tuple in [0, v_max]); ``confidence``: per
    rotor (0..1); ``residual``: r in N; ``saturation``: the filtered saturation indicator S (0..1);
    ``events``: detector events of this tick, each (kind 'onset' | 'cleared', rotor index 0..3,
    t at confirmation (s), t the run started (s), v at confirmation).
    """
    __slots__ = ()
    v = property(lambda s: s[0])
    confidence = property(lambda s: s[1])
    residual = property(lambda s: s[2])
    saturation = property(lambda s: s[3])
    events = property(lambda s: s[4])


class FaultEstimator:
    """Online v_i estimate from (f_cmd, tau_u^, u_u^, q) at each attitude tick; see the module docstring."""

    __slots__ = ("m", "l", "c", "f_max", "ba", "bp", "cfg", "world_z", "v_max", "h", "F", "Y", "Z", "hs", "S",
                 "f_prev", "sat_prev", "v", "raw", "conf", "r", "t0", "arm_s", "above", "below", "active", "n")

    def __init__(self, vehicle, alpha_a: float, alpha_p: float, dt: float, cfg):
        """``vehicle``: VehicleParams (nominal m, l, C, f_max); ``alpha_a``, ``alpha_p``: the estimators'
        time constants (s); ``dt``: attitude period (s); ``cfg``: DiagnosisParams."""
        self.m, self.l, self.c, self.f_max = vehicle.mass, vehicle.arm_length, vehicle.yaw_moment_coeff, \
            vehicle.rotor_thrust_max
        self.ba = 1.0 - exp(-dt / alpha_a)
        self.bp = 1.0 - exp(-dt / alpha_p)
        self.cfg = cfg
        self.world_z = cfg.drag_horizontal
        self.v_max = cfg.v_max
        self.arm_s = cfg.arm_factor * (alpha_a + alpha_p)
        self.reset()

    def reset(self):
        z4 = (0.0, 0.0, 0.0, 0.0)
        self.h = self.F = z4          # filt_a(f), then filt_p of it
        self.Y = (0.0, 0.0, 0.0)      # filt_p(tau_u^), N m body
        self.Z = 0.0                  # filt_a(d_T), N
        self.hs = self.S = 0.0        # saturation indicator, filtered the same way as F
        self.f_prev = z4
        self.sat_prev = 0.0
        self.v: tuple[float, ...] = z4
        self.raw: tuple[float, ...] = z4                 # unbounded per-rotor solution w_i / F_i (0 where unobservable)
        self.t0 = None                # time of the first tick (the detector arms arm_s after it)
        self.conf = z4
        self.r = 0.0
        self.above = [None] * 4       # t the current run above threshold started
        self.below = [None] * 4       # t the current run below the clearing level started
        self.active = [False] * 4
        self.n = 0

    def step(self, t: float, f_cmd, tau_hat, u_hat, q) -> FaultEstimate:
        """One attitude tick at sim time ``t`` (s): ``f_cmd`` the 4 rotor commands after saturation (N),
        ``tau_hat`` = tau_u^ (N m, body), ``u_hat`` = u_u^ (m/s^2, world), ``q`` the attitude (body -> world)."""
        ba, bp = self.ba, self.bp
        # regressor and saturation indicator: the command of the previous tick (the estimate at tick k
        # holds the residual up to tick k-1), filtered as the residual is: filt_a, then filt_p
        fp, h, F = self.f_prev, self.h, self.F
        h = (h[0] + ba * (fp[0] - h[0]), h[1] + ba * (fp[1] - h[1]), h[2] + ba * (fp[2] - h[2]),
             h[3] + ba * (fp[3] - h[3]))
        F = (F[0] + bp * (h[0] - F[0]), F[1] + bp * (h[1] - F[1]), F[2] + bp * (h[2] - F[2]),
             F[3] + bp * (h[3] - F[3]))
        self.h, self.F = h, F
        self.hs += ba * (self.sat_prev - self.hs)
        self.S += bp * (self.hs - self.S)
        # residuals: tau_u^ through filt_p, the thrust residual through filt_a (cross-filtering)
        Y = self.Y
        Y = (Y[0] + bp * (tau_hat[0] - Y[0]), Y[1] + bp * (tau_hat[1] - Y[1]), Y[2] + bp * (tau_hat[2] - Y[2]))
        self.Y = Y
        q0, q1, q2, q3 = q
        if self.world_z:
            b3z = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3          # e3 . R e3
            d_t = self.m * u_hat[2] / b3z if b3z > 0.1 else 0.0
        else:
            b3 = (2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
            d_t = self.m * (u_hat[0] * b3[0] + u_hat[1] * b3[1] + u_hat[2] * b3[2])
        if isfinite(d_t):
            self.Z += ba * (d_t - self.Z)
        # inputs for the next tick
        fmax, tol = self.f_max - self.cfg.sat_tolerance, self.cfg.sat_tolerance
        f0, f1, f2, f3 = self.f_prev = tuple(f_cmd)
        self.sat_prev = 1.0 if (f0 <= tol or f1 <= tol or f2 <= tol or f3 <= tol or f0 >= fmax or f1 >= fmax
                                or f2 >= fmax or f3 >= fmax) else 0.0
        self.n += 1
        # w = A^-1 [Z; Y] (the mixer's exact inverse, N per rotor); F_i v_i = -w_i
        w = thrusts_from_wrench(self.Z, Y, self.l, self.c)
        cfg = self.cfg
        fmin, vmax = cfg.min_command, self.v_max
        hold = self.S > cfg.sat_hold
        vn = list(self.v)
        raw = [0.0, 0.0, 0.0, 0.0]
        r2 = 0.0
        for i in (0, 1, 2, 3):
            Fi = F[i]
            if Fi >= fmin:
                wi = -w[i]
                raw[i] = x = wi / Fi
                if not hold:
                    vn[i] = 0.0 if not x > 0.0 else (vmax if x > vmax else x)
                e = Fi * vn[i] - wi
                r2 += e * e
        self.v = v = tuple(vn)
        self.raw = tuple(raw)
        r = self.r = r2 ** 0.5
        if self.t0 is None:
            self.t0 = t
        if t - self.t0 >= self.arm_s - 1e-9:
            s2 = cfg.noise_floor * cfg.noise_floor
            g = (1.0 - (self.S if self.S < 1.0 else 1.0)) * s2 / (s2 + r2)
            conf = (g if F[0] >= fmin else 0.0, g if F[1] >= fmin else 0.0, g if F[2] >= fmin else 0.0,
                    g if F[3] >= fmin else 0.0)
        else:
            conf = (0.0, 0.0, 0.0, 0.0)
        self.conf = conf
        th = cfg.threshold
        if (v[0] >= th or v[1] >= th or v[2] >= th or v[3] >= th or self.above[0] is not None
                or self.above[1] is not None or self.above[2] is not None or self.above[3] is not None
                or True in self.active):
            events = self._detect(t, v, conf)
        else:
            events = ()
        return FaultEstimate((v, conf, r, self.S, events))

    def _detect(self, t, v, conf):
        cfg = self.cfg
        th, hold, clear, cmin = cfg.threshold, cfg.hold_s, cfg.threshold * cfg.clear_ratio, cfg.min_confidence
        events: tuple[tuple, ...] = ()
        for i in range(4):
            on = self.active[i]
            run, other = (self.below, self.above) if on else (self.above, self.below)   # run: towards the change
            if (v[i] < clear) if on else (v[i] >= th and conf[i] >= cmin):
                if run[i] is None:
                    run[i] = t
                if t - run[i] >= hold - 1e-9:
                    self.active[i] = not on
                    other[i] = None
                    events += (("cleared" if on else "onset", i, t, run[i], v[i]),)
            else:
                run[i] = None
        return events

    @property
    def detected(self):
        """Rotors (0-based) whose fault is currently detected."""
        return tuple(i for i in range(4) if self.active[i])


def estimator_time_constants(controller: str, params):
    """(alpha_a, alpha_p) of the estimates ``controller`` publishes, or None if it has none.

    The dynamics estimator of the proposed controller filters with alpha_a, alpha_p; the
    disturbance observer baseline is the same first-order filter with 1/L_a, 1/L_p (PAPER_NOTES);
    'nonsingular' and 'pid' estimate nothing.
    """
    if controller == "proposed" and params.attitude.estimator and params.position.estimator:
        return params.attitude.alpha_a, params.position.alpha_p
    if controller == "observer" and params.attitude.estimator and params.position.estimator:
        return 1.0 / params.observer.l_a, 1.0 / params.observer.l_p
    return None


def make_fault_estimator(controller: str, params):
    """The FaultEstimator for a run of ``controller`` with ``params`` (None if disabled or no estimates)."""
    tc = estimator_time_constants(controller, params)
    if tc is None or not params.diagnosis.enabled:
        return None
    return FaultEstimator(params.vehicle, tc[0], tc[1], 1.0 / params.attitude.rate_hz, params.diagnosis)


def event_text(event) -> str:
    """One line for a detector event (kind, rotor 0..3, t confirmed, t started, v)."""
    kind, i, t, t0, v = event
    if kind == "onset":
        return (f"rotor {i + 1}: loss of effectiveness since t = {t0:.3f} s (confirmed at {t:.3f} s, v^ = {v:.3f} "
                f"then; the fault_estimate topic has the settled value)")
    return f"rotor {i + 1} fault cleared (below the clearing level since t = {t0:.3f} s, confirmed at {t:.3f} s)"


DIAG_NAME = "vtolft/fault_estimator"   #: the /diagnostics status name of the diagnosis


def event_values(event) -> dict:
    """The /diagnostics key/values of a detector event (the analysis reads them back from bags)."""
    kind, i, t, t0, v = event
    return {"event": kind, "rotor": i + 1, "t_confirmed": repr(float(t)), "t_start": repr(float(t0)),
            "v": repr(float(v))}


def publish_due(t: float, attitude_rate_hz: float, publish_rate_hz: float) -> bool:
    """True at the attitude ticks where ``fault_estimate`` is published (every round(rate ratio) ticks)."""
    every = max(1, int(round(attitude_rate_hz / publish_rate_hz)))
    return int(round(t * attitude_rate_hz)) % every == 0
