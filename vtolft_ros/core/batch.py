# SPDX-License-Identifier: Apache-2.0
"""Batched (vectorised) closed loop: N vehicles with the same controller and parameters, numpy over N.

The same control laws, plant, RK4, wind and multi-rate schedule (:mod:`vtolft_ros.core.loop_schedule`, the same
tick plan object) as :func:`vtolft_ros.core.simulation.simulate`, with every scalar of the scalar core replaced by
an array over the vehicles ("rows") and every floating-point operation in the same order, so a row reproduces the
scalar run to rounding (a few ulp, from numpy's vs libm's sin/cos/exp; test_batch_kernels compares each kernel
with the scalar one at 1e-9 over every controller and plant option). Rows may differ in trajectory, initial
state, fault and wind schedules and turbulence seed, but share the controller, the parameter set and the tick
pattern (rows may start at different ticks as long as their loop phases agree, which :meth:`Batch.take`
snapshots rely on).

Used by the fault-tolerance sweep (vtolft_ros.studies.sweep): bisection over many runs, with snapshots at the
fault onset and early termination of rows that have lost tracking (:meth:`Batch.compact`). Not covered: the
scalar loop's per-step timing (MT) and its full series (the batch records p, p0 at position ticks on request).
Intermittent and periodic faults are fault events like any other; a scenario with measured state
(``sensors``), gusts or a controller ``model_error`` is refused (:func:`check_supported`): run it with
``simulate()``.

The kernels do not guard floating-point errors: their callers ignore them (``with np.errstate(all="ignore")``
around the tick loop, as :meth:`Batch.run`); a diverging row is flagged (its crash code), not reported.
"""

from __future__ import annotations

import copy
import math
from typing import Union

import numpy as np

from ..errors import ConfigError
from .command_filter import discretise_second_order
from .controllers import estimator_spec
from .params import Params
from .pid import ROTOR_SIGNS, PidAttitudeController, PidPositionController
from .plant import initial_state
from .envelope import envelope_code
from .loop_schedule import EVENT_TOL_S, LoopSchedule
from .mixer import thrusts_from_wrench
from .wind import Turbulence

_TRAJ_KINDS = ("circle", "hover", "figure_eight")


def _f(x):
    return np.ascontiguousarray(x, dtype=float)


def _clip(x, lo, hi):
    """np.clip(x, lo, hi) without its Python wrapper (two ufunc calls; NaN stays NaN, as in np.clip)."""
    return np.minimum(np.maximum(x, lo), hi)


def _any(mask) -> bool:
    """mask.any() for a bool array, through count_nonzero (a quarter of the call cost at sweep batch sizes)."""
    return bool(np.count_nonzero(mask))


Array = np.ndarray
#: a gain that is one float for every row, or an array over the rows (:meth:`Batch.set_row_gains`)
Gain = Union[float, np.ndarray]


def _filtered_rate(x, prev, d, init, beta, idt):
    """The PID's filtered derivative of ``x`` per row (3, N): ``d + beta ((x - prev) idt - d)`` where ``init``
    (a previous ``x`` exists), else ``d`` unchanged; the scalar PID's operations in its order (core/pid.py)."""
    nd = x - prev
    nd *= idt
    nd -= d
    nd *= beta
    nd += d
    return np.where(init, nd, d)


class _Rows:
    """Per-row arrays listed in ``_fields`` (rows on the last axis); take/concat them. Everything else an object
    holds (parameters, gains) is shared by a copy (:func:`copy.copy`)."""
    _fields: tuple[str, ...] = ()
    _blk: tuple | None = None     # the constant blocks of _blocks

    def _take_into(self, new, idx):
        for name in self._fields:
            a = getattr(self, name)
            setattr(new, name, a[..., idx].copy() if a.ndim > 1 else a[idx].copy())

    def _blocks(self, n, columns):
        """The columns (k values each) that ``columns()`` returns as full (k, N) blocks, kept while N is unchanged
        (a same-shape operation costs a third of a broadcast one)."""
        have = self._blk
        if have is None or have[0].shape[1] != n:
            have = self._blk = tuple(np.repeat(_f(c)[:, None], n, axis=1) for c in columns())
        return have

    def rows(self):
        """The parts with per-row state: this object and its estimator (if any)."""
        est = getattr(self, "est", None)
        return [self] if est is None else [self, est]


# ------------------------------------------------------------------------------------------------
# trajectory, vectorised (trajectory.py, same operation order)

class _TrajRows(_Rows):
    """The rows' reference trajectories (kind index into _TRAJ_KINDS, centre c (3, N) m, climb h m and rate k 1/s,
    radius r m, angular rate w rad/s, phase phi rad, figure-eight amplitude amp m)."""
    _fields = ("kind", "c", "h", "k", "r", "w", "phi", "amp")
    kind: Array
    c: Array
    h: Array
    k: Array
    r: Array
    w: Array
    phi: Array
    amp: Array

    @classmethod
    def from_specs(cls, trajs):
        self = cls()
        self.kind = np.array([_TRAJ_KINDS.index(t.kind) for t in trajs], dtype=np.int64)
        self.c = _f([t.c for t in trajs]).T.copy()           # (3, N)
        for name, attr in (("h", "h"), ("k", "k"), ("r", "r"), ("w", "w"), ("phi", "phi"), ("amp", "a")):
            setattr(self, name, _f([getattr(t, attr, 0.0) for t in trajs]))
        return self

    def _uniform(self):
        """(every row climbs, every row is a circle): the common case's shortcut (the same expressions without
        the row selection), for these rows' arrays."""
        have = getattr(self, "_uni", None)
        if have is None or have[0] is not self.kind or have[1] is not self.k:
            have = self._uni = (self.kind, self.k, bool((self.k > 0.0).all()), bool((self.kind == 0).all()))
        return have[2], have[3]

    def _circle(self, t):
        """x, y of (p0, p0', p0'') of a circle (trajectory.Circle)."""
        r, w = self.r, self.w
        a = w * t + self.phi
        ca, sa = np.cos(a), np.sin(a)
        return self.c[0] + r * ca, self.c[1] + r * sa, -r * w * sa, r * w * ca, -r * w * w * ca, -r * w * w * sa

    def _figure_eight(self, t):
        """x, y of (p0, p0', p0'') of a figure eight (trajectory.FigureEight)."""
        A, w = self.amp, self.w
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        return (self.c[0] + A * s1, self.c[1] + 0.5 * A * s2, A * w * c1, A * w * c2, -A * w * w * s1,
                -2 * A * w * w * s2)

    def __call__(self, t):
        """(p0, p0', p0'') of the rows at their times ``t`` (N,), as three tuples of three rows."""
        h, k = self.h, self.k
        e = np.exp(-k * t)
        all_climb, all_circle = self._uniform()
        if all_climb:
            z, zd, zdd = self.c[2] + h * (1.0 - e), h * k * e, -h * k * k * e
        else:
            climb = k > 0.0
            z = np.where(climb, self.c[2] + h * (1.0 - e), self.c[2] + h)
            zd = np.where(climb, h * k * e, 0.0)
            zdd = np.where(climb, -h * k * k * e, 0.0)
        if all_circle:
            px, py, vx, vy, ax, ay = self._circle(t)
        else:
            zero = np.zeros_like(t)
            px, py, vx, vy, ax, ay = self.c[0].copy(), self.c[1].copy(), zero, zero, zero, zero
            for kind, xy in ((0, self._circle), (2, self._figure_eight)):
                m = self.kind == kind
                if _any(m):
                    px, py, vx, vy, ax, ay = (np.where(m, a, b) for a, b in zip(xy(t), (px, py, vx, vy, ax, ay)))
        return (px, py, z), (vx, vy, zd), (ax, ay, zdd)


# ------------------------------------------------------------------------------------------------
# estimators (estimator.py / observer.py), vectorised

class _EstRows(_Rows):
    """Dynamics estimator (kind 'est') or disturbance observer (kind 'obs') on (3, N) inputs."""
    _fields = ("s1", "s2")
    alpha: Gain      # s, estimator time constant (kind 'est')
    beta: Gain       # its discrete coefficient 1 - exp(-dt / alpha)
    decay: float     # observer's exp(-L dt) (kind 'obs')
    gain: Gain       # 1/s, the discrete 1/alpha or L

    def __init__(self, kind, param, dt, n):
        self.kind = kind
        if kind == "est":
            self.alpha = param
            self.beta = 1.0 - math.exp(-dt / param)
            self.gain = self.beta / dt           # DynamicsEstimator3.gain, the discrete 1/alpha
        else:
            self.decay = math.exp(-param * dt)
            self.gain = (1.0 - self.decay) / dt   # DisturbanceObserver3.gain, the discrete L
        self.s1 = np.zeros((3, n))   # yx or xi
        self.s2 = np.zeros((3, n))   # yf (estimator only)

    def estimate(self, X):
        """The estimate (3, N) for the input ``X`` (3, N): (X - yx) c + yf, or xi + L X."""
        if self.kind == "est":
            e = X - self.s1
            e *= self.gain
            e += self.s2
            return e
        e = X * self.gain
        e += self.s1
        return e

    def update(self, X, F):
        if self.kind == "est":
            b = self.beta
            yx, yf = self.s1, self.s2
            s1 = X - yx
            s1 *= b
            s1 += yx                  # yx + b (x - yx)
            s2 = F - yf
            s2 *= b
            s2 += yf                  # yf + b (f - yf)
            self.s1, self.s2 = s1, s2
        else:
            a, L, xi = self.decay, self.gain, self.s1
            b = 1.0 - a
            s1 = F - L * X
            s1 *= b
            s1 += a * xi              # a xi + b (f - L x)
            self.s1 = s1


def _smooth_sat(x, a, b):
    up, down = x > a, x < -a
    if not (_any(up) or _any(down)):     # every entry in the linear range: x itself
        return x
    hi = a + b * (1.0 - np.exp(-(x - a) / b))
    lo = -a - b * (1.0 - np.exp((x + a) / b))
    return np.where(up, hi, np.where(down, lo, x))


def _extract(u0x, u0y, u0z):
    """extract_attitude (17), vectorised: (q_c components, singular)."""
    n = np.sqrt(u0x * u0x + u0y * u0y + u0z * u0z)
    c = (1.0 + u0z / n) * 0.5
    q0 = np.sqrt(c)
    k = 1.0 / (2.0 * n * q0)
    q1 = -u0y * k
    q2 = u0x * k
    sing = (n <= 0.0) | ~(c > 1e-12)
    zero = np.zeros_like(n)
    if not _any(sing):
        return (q0, q1, q2, zero), sing
    one = np.ones_like(n)
    return (np.where(sing, one, q0), np.where(sing, zero, q1), np.where(sing, zero, q2), zero), sing


def _mix(thrust, t0, t1, t2, l, c, fm):
    """thrusts_from_wrench + saturate; returns (unsaturated (4,N), saturated (4,N))."""
    f = np.array(thrusts_from_wrench(thrust, (t0, t1, t2), l, c))
    return f, _clip(f, 0.0, fm)


# ------------------------------------------------------------------------------------------------
# controllers, vectorised

class _ProposedPos(_Rows):
    """ProposedPositionController (position_control.py) over rows."""
    _fields = ()

    def __init__(self, params: Params, est):
        v, g = params.vehicle, params.position
        self.m, self.g = v.mass, v.gravity
        self.k1, self.k2 = tuple(g.k1), tuple(g.k2)
        self.u_bar, self.du_bar = g.u_bar, g.delta_u_bar
        self.est = est

    def step(self, p, v, p0, p0d, p0dd):
        """(q_c rows, thrust) for positions ``p``, velocities ``v`` and the reference ``p0``, ``p0d``, ``p0dd``
        ((3, N) arrays or three rows each): the scalar law's operations per row, on (3, N) blocks."""
        g = self.g
        P, V, P0, P0D = _rows(p, 3), _rows(v, 3), _rows(p0, 3), _rows(p0d, 3)
        k1, k2 = self._blocks(P.shape[1], lambda: (self.k1, self.k2))
        VE = V - P0D
        Z = P - P0
        Z *= k1
        Z += VE                                  # ve + k1 pe
        ZZ = Z * Z
        nz = 1.0 + ZZ[0]
        nz += ZZ[1]
        nz += ZZ[2]
        nz = 1.0 / np.sqrt(nz)                   # 1 / sqrt(((1 + z0 z0) + z1 z1) + z2 z2)
        VV = VE * VE
        nv = 1.0 + VV[0]
        nv += VV[1]
        nv += VV[2]
        nv = 1.0 / np.sqrt(nv)
        Z *= nz
        VV = VE * nv
        Z += VV
        Z *= k2                                  # k2 (z nz + ve nv)
        A = np.array(p0dd, dtype=float)
        A[2] += g                                # p0dd0, p0dd1, g + p0dd2
        u0 = A - Z
        est = self.est
        if est is not None:       # (11) minus the saturated estimate, in the scalar law's operation order
            uh = est.estimate(VE)
            u0 -= _smooth_sat(uh, self.u_bar, self.du_bar)
            est.update(VE, A - u0)
        UU = u0 * u0
        tn = UU[0] + UU[1]
        tn += UU[2]
        thrust = self.m * np.sqrt(tn)
        qc, _ = _extract(u0[0], u0[1], u0[2])
        return qc, thrust


class _ProposedAtt(_Rows):
    """ProposedAttitudeController (attitude_control.py, command filter, mixer) over rows."""
    _fields = ("fx", "fxd", "finit")
    k4: Gain         # N m s/rad, one value or one per row (Batch.set_row_gains)

    def __init__(self, params: Params, est, n):
        v, a = params.vehicle, params.attitude
        self.J = tuple(v.inertia)
        self.k3, self.k4 = a.k3, a.k4
        self.jq = self.J if a.qr_inertia else (1.0, 1.0, 1.0)
        self.shortest = a.shortest_path
        self.est = est
        self.phi, self.gam = discretise_second_order(a.cmd_filter_wn, a.cmd_filter_zeta, 1.0 / a.rate_hz)
        self.l, self.c, self.fm = v.arm_length, v.yaw_moment_coeff, v.rotor_thrust_max
        self.fx = np.zeros((4, n))
        self.fxd = np.zeros((4, n))
        self.finit = np.zeros(n, dtype=bool)

    def _filter(self, u):
        x, xd = self.fx, self.fxd
        new = ~self.finit
        fresh = _any(new)
        if fresh:
            x = np.where(new, u, x)
            xd = np.where(new, 0.0, xd)
            self.finit = np.ones_like(self.finit)
        UX = u * x
        dot = UX[0] + UX[1]
        dot += UX[2]
        dot += UX[3]                                  # ((u0 x0 + u1 x1) + u2 x2) + u3 x3
        flip = dot < 0.0
        if fresh:
            flip &= ~new
        if _any(flip):
            u = np.where(flip, -u, u)
        XX = x * x
        n = XX[0] + XX[1]
        n += XX[2]
        n += XX[3]
        np.sqrt(n, n)
        q = x / n
        d = xd / n
        QD = q * d
        r = QD[0] + QD[1]
        r += QD[2]
        r += QD[3]
        d -= r * q
        wc = _body_rate_rows(q, d)
        (p00, p01), (p10, p11) = self.phi
        g0, g1 = self.gam
        self.fx = p00 * x + p01 * xd + g0 * u
        self.fxd = p10 * x + p11 * xd + g1 * u
        return q, wc

    def step(self, q, w, qc_raw, thrust):
        """Rotor thrust commands (4, N) for attitudes ``q`` (4, N), body rates ``w`` (3, N) (arrays or rows), the
        raw attitude command and the thrust: the scalar law's operations per row, on blocks (see _rk4)."""
        k3, k4 = self.k3, self.k4
        Q, W = _rows(q, 4), _rows(w, 3)
        Jf, HJQ = self._blocks(W.shape[1], lambda: (self.J, [0.5 * self.k3 * j for j in self.jq]))   # J, (k3 / 2) jq
        qc, wc = self._filter(np.array(qc_raw))
        E = _conj_mul_rows(qc, Q)                     # (20): e = qc^-1 (.) q
        if self.shortest:
            fl = E[0] < 0.0
            if _any(fl):
                E = np.where(fl, -E, E)
        # R~^T w_c = rotate((e0, -e1, -e2, -e3), w_c): v + q0 t + qr x t with t = 2 qr x v
        LQ = np.concatenate((E, -E)).take(_ROT_Q, axis=0)
        P = LQ * wc.take(_CYC, axis=0)
        T = P[0:3] - P[3:6]
        T *= 2.0
        P = LQ * T.take(_CYC, axis=0)
        WCB = E[0] * T
        WCB += wc
        WCB += P[0:3] - P[3:6]
        ER = E[1:4]
        WE = W - WCB
        S = ER * k3
        S += WE                                       # we + k3 er
        JW = Jf * W
        # w x Jw, we x wcb, er x we: one product of two gathers
        P = np.concatenate((W, JW, WE, WCB, ER))
        P = P.take(_CROSS_L, axis=0) * P.take(_CROSS_R, axis=0)
        X3 = P[0:9] - P[9:18]
        D = E[0] * WE
        D += X3[6:9]                                  # (er x we) + e0 we
        QR = Jf * X3[3:6]
        QR -= X3[0:3]                                 # g + J c, g = -(w x Jw)
        D *= HJQ
        QR += D                                       # (g + J c) + (h jq) d
        JS = Jf * S
        TAU = -ER
        TAU -= k4 * S
        TAU -= QR                                     # ((-er) - k4 s) - qr
        est = self.est
        if est is not None:
            TAU -= est.estimate(JS)
            est.update(JS, -QR - TAU)
        _, cmd = _mix(thrust, TAU[0], TAU[1], TAU[2], self.l, self.c, self.fm)
        return cmd


# index tables of the gathers of _conj_mul_rows and _ProposedAtt.step (rows of the stacked arrays named there)
_QM_L = np.array([0, 0, 0, 0, 1, 5, 1, 5, 2, 6, 6, 2, 3, 3, 7, 7], dtype=np.intp)    # [a; -a]
_QM_R = np.array([0, 1, 2, 3, 1, 0, 3, 2, 2, 3, 0, 1, 3, 2, 1, 0], dtype=np.intp)    # b
_ROT_Q = np.array([6, 7, 5, 7, 5, 6], dtype=np.intp)        # [e; -e]: q2, q3, q1, q3, q1, q2 of (e0, -e1, -e2, -e3)
_CYC = np.array([2, 0, 1, 1, 2, 0], dtype=np.intp)          # v2, v0, v1, v1, v2, v0
# a x b for (a, b) = (w, Jw), (we, wcb), (er, we) in [w; Jw; we; wcb; er]: a_{i+1} b_{i+2} - a_{i+2} b_{i+1}
_CROSS_L = np.array([a + i for a in (0, 6, 12) for i in (1, 2, 0)] + [a + i for a in (0, 6, 12) for i in (2, 0, 1)],
                    dtype=np.intp)
_CROSS_R = np.array([b + i for b in (3, 9, 6) for i in (2, 0, 1)] + [b + i for b in (3, 9, 6) for i in (1, 2, 0)],
                    dtype=np.intp)
#: omega = 4 P(q)^T q' (quaternion.body_rate_from_quat_rate): column j of the four terms, in [q; -q] and in q'
_BR_L = np.array([5, 6, 7, 0, 7, 2, 3, 0, 5, 6, 1, 0], dtype=np.intp)
_BR_R = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3], dtype=np.intp)


def _conj_mul_rows(a, b):
    """quat_mul((a0, -a1, -a2, -a3), b) over rows (4, N): (((t0 + t1) + t2) + t3) per component, as four (4, N)
    blocks."""
    L = np.concatenate((a, -a)).take(_QM_L, axis=0)
    L *= b.take(_QM_R, axis=0)
    E = L[0:4] + L[4:8]
    E += L[8:12]
    E += L[12:16]
    return E


def _body_rate_rows(q, qd):
    """body_rate_from_quat_rate over rows: 2 (((t0 + t1) + t2) + t3) per component, as four (3, N) blocks."""
    L = np.concatenate((q, -q)).take(_BR_L, axis=0)
    L *= qd.take(_BR_R, axis=0)
    W = L[0:3] + L[3:6]
    W += L[6:9]
    W += L[9:12]
    W *= 2.0
    return W


def _rows(x, k):
    """A (k, N) float array of k rows (itself if it is one)."""
    return x if isinstance(x, np.ndarray) and x.ndim == 2 else np.array(x, dtype=float)


class _PidPos(_Rows):
    """PidPositionController (pid.py) over rows."""
    _fields = ("vint", "vprev", "vdot", "vinit")
    est = None      # (no estimator)

    def __init__(self, params: Params, n):
        self.dt = 1.0 / params.position.rate_hz
        s = PidPositionController(params.vehicle, params.pid, self.dt)     # its gains, as the scalar core has them
        self.m, self.g, self.kp, self.kv, self.ki, self.kd = s.m, s.g, s.kp, s.kv, s.ki, s.kd
        self.vmax_xy, self.vmax_z, self.tan_tilt = s.vmax_xy, s.vmax_z, s.tan_tilt
        self.a_min, self.a_max, self.acc_ff, self.d_beta, self.arw = s.a_min, s.a_max, s.acc_ff, s.d_beta, s.arw
        self.vint = np.zeros((3, n))
        self.vprev = np.zeros((3, n))
        self.vdot = np.zeros((3, n))
        self.vinit = np.zeros(n, dtype=bool)

    def step(self, p, v, p0, p0d, p0dd):
        g = self.g
        P, V = _rows(p, 3), _rows(v, 3)
        KP, KV, KI, KD = self._blocks(V.shape[1], lambda: (self.kp, self.kv, self.ki, self.kd))
        vs = _rows(p0, 3) - P
        vs *= KP
        vs += _rows(p0d, 3)                      # kp (p0 - p) + p0d
        nxy = np.sqrt(vs[0] * vs[0] + vs[1] * vs[1])
        lim_xy = nxy > self.vmax_xy
        if _any(lim_xy):                         # (a factor 1.0 elsewhere: x * 1.0 = x)
            s = np.where(lim_xy, self.vmax_xy / nxy, 1.0)
            vs[0] *= s
            vs[1] *= s
        vs[2] = _clip(vs[2], -self.vmax_z, self.vmax_z)
        ev = vs - V
        self.vdot = vd = _filtered_rate(V, self.vprev, self.vdot, self.vinit, self.d_beta, 1.0 / self.dt)
        self.vprev = V.copy()
        self.vinit = np.ones_like(self.vinit)
        vi = self.vint
        a = KV * ev
        a += vi
        a -= KD * vd                             # (kv ev + vi) - kd vd
        if self.acc_ff:
            a += _rows(p0dd, 3)
        hx, hy = a[0], a[1]
        hn = np.sqrt(hx * hx + hy * hy)
        lim = self.tan_tilt * g
        tilt = hn > lim
        if _any(tilt):
            s = np.where(tilt, lim / hn, 1.0)
            hx = hx * s
            hy = hy * s
        inv = 1.0 / np.sqrt(hx * hx + hy * hy + g * g)
        n = (hx * inv, hy * inv, g * inv)
        tc = (a[2] + g) / n[2]
        at_min = tc <= self.a_min
        any_min = _any(at_min)
        if any_min:
            tc = np.where(at_min, self.a_min, tc)
        tv = [tc * n[0], tc * n[1], tc * n[2]]
        at_max = tv[2] >= self.a_max
        any_max = _any(at_max)
        if any_max:
            tv[2] = np.where(at_max, self.a_max, tv[2])
        rem = self.a_max * self.a_max - tv[2] * tv[2]
        txy_max = np.sqrt(np.where(rem > 0.0, rem, 0.0))
        txy = np.sqrt(tv[0] * tv[0] + tv[1] * tv[1])
        lim_txy = txy > txy_max
        if _any(lim_txy):
            s = np.where(lim_txy, txy_max / txy, 1.0)
            tv[0] = tv[0] * s
            tv[1] = tv[1] * s
        if any_min or any_max:
            evz = np.where((at_min & (ev[2] <= 0.0)) | (at_max & (ev[2] >= 0.0)), 0.0, ev[2])
        else:
            evz = ev[2]
        sat = a[0] * a[0] + a[1] * a[1] > tv[0] * tv[0] + tv[1] * tv[1]
        if _any(sat):
            evx = np.where(sat, ev[0] - self.arw[0] * (a[0] - tv[0]), ev[0])
            evy = np.where(sat, ev[1] - self.arw[1] * (a[1] - tv[1]), ev[1])
        else:
            evx, evy = ev[0], ev[1]
        dt = self.dt
        ie = np.array([evx, evy, evz])
        ie *= KI
        ie *= dt
        ie += vi                                 # vi + (ki e) dt
        self.vint = _clip(ie, -g, g)
        thrust = self.m * np.sqrt(tv[0] * tv[0] + tv[1] * tv[1] + tv[2] * tv[2])
        qc, _ = _extract(tv[0], tv[1], tv[2])
        return qc, thrust


class _PidAtt(_Rows):
    """PidAttitudeController (pid.py) over rows."""
    _fields = ("rint", "wprev", "wdot", "winit")
    est = None

    def __init__(self, params: Params, n):
        self.dt = 1.0 / params.attitude.rate_hz
        s = PidAttitudeController(params.vehicle, params.pid, self.dt)     # its gains, as the scalar core has them
        self.tq, self.ka, self.kp, self.ki, self.kd, self.i_lim = s.tq, s.kp_att, s.kp, s.ki, s.kd, s.i_lim
        self.w_max, self.d_beta, self.ifr = s.w_max, s.d_beta, s.i_factor_rate
        self.l, self.c, self.fm = s.l, s.c, s.f_max
        self.rint = np.zeros((3, n))
        self.wprev = np.zeros((3, n))
        self.wdot = np.zeros((3, n))
        self.winit = np.zeros(n, dtype=bool)

    def step(self, q, w, q_c, thrust):
        """Rotor thrust commands (4, N): the scalar law's operations per row, on (3, N) blocks."""
        Q, W = _rows(q, 4), _rows(w, 3)
        KA2, WLO, WHI, KP, KI, KD, TQ = self._blocks(W.shape[1], lambda: (
            [2.0 * k for k in self.ka], [-m for m in self.w_max], self.w_max, self.kp, self.ki, self.kd, self.tq))
        E = _conj_mul_rows(Q, _rows(q_c, 4))              # q_e = q^-1 (.) q_c
        e = E[1:4]
        fl = E[0] < 0.0
        if _any(fl):
            e = np.where(fl, -e, e)
        ws = np.minimum(np.maximum(KA2 * e, WLO), WHI)     # _clip((2 ka) e, -wm, wm)
        er = ws - W
        self.wdot = wd = _filtered_rate(W, self.wprev, self.wdot, self.winit, self.d_beta, 1.0 / self.dt)
        self.wprev = W.copy()
        self.winit = np.ones_like(self.winit)
        ri = self.rint
        u = KP * er
        u += ri
        u -= KD * wd                                       # (kp er + ri) - kd wd
        tau = TQ * u
        f, cmd = _mix(thrust, tau[0], tau[1], tau[2], self.l, self.c, self.fm)
        # a rotor above f_max stops e growing in the direction of its sign, one below 0 the other way (ROTOR_SIGNS)
        ou = np.concatenate((f > self.fm, f < 0.0)).astype(float)
        PN = np.dot(_PID_PUSH, ou) > 0.0                  # (6, N): pos (3), neg (3)
        ei = np.where(PN[0:3] & (er > 0.0), 0.0, er)
        ei = np.where(PN[3:6] & (ei < 0.0), 0.0, ei)
        fac = ei / self.ifr
        fac = 1.0 - fac * fac
        fac = np.where(fac < 0.0, 0.0, fac)
        fac *= KI
        fac *= ei
        fac *= self.dt
        fac += ri                                          # ri + ((fac ki) ei) dt
        self.rint = _clip(fac, -self.i_lim, self.i_lim)
        return cmd


#: which rotors push each axis' rate error: rows pos_0..2, neg_0..2 over [over_0..3; under_0..3] (from ROTOR_SIGNS:
#: pos_i = any(s_ri > 0 and over_r, or s_ri < 0 and under_r), neg_i the other way)
_PID_PUSH = np.array([[1.0 if sg * s[i] * (1 if j < 4 else -1) > 0 else 0.0 for j, s in enumerate(ROTOR_SIGNS * 2)]
                      for sg in (1, -1) for i in range(3)])


def _make_controllers(name, params, n):
    if name == "pid":
        return _PidPos(params, n), _PidAtt(params, n)
    if name not in ("proposed", "nonsingular", "observer"):
        raise ConfigError(f"batch: unknown controller {name!r}")
    sp, sa = (estimator_spec(name, params, loop) for loop in ("position", "attitude"))
    ep = _EstRows(sp[0], sp[1], 1.0 / params.position.rate_hz, n) if sp is not None else None
    ea = _EstRows(sa[0], sa[1], 1.0 / params.attitude.rate_hz, n) if sa is not None else None
    return _ProposedPos(params, ep), _ProposedAtt(params, ea, n)


# ------------------------------------------------------------------------------------------------
# turbulence: the scalar generator's exact sequence, cached per parameter set

_TURB_CACHE: dict = {}


def turbulence_sequence(tp, dt, n):
    """(n, 3) array: the wind.Turbulence samples of ``tp`` for ticks 0..n-1 (exactly the scalar sequence)."""
    key = (tp, dt)
    have = _TURB_CACHE.get(key)
    if have is not None and len(have) >= n:
        return have[:n]
    gen = Turbulence(tp, dt)
    seq = np.array([gen.sample() for _ in range(n)], dtype=float) if gen.enabled else np.zeros((n, 3))
    if len(_TURB_CACHE) > 64:
        _TURB_CACHE.clear()
    _TURB_CACHE[key] = seq
    return seq


# ------------------------------------------------------------------------------------------------

class RowSpec:
    """One vehicle of a batch: what a Scenario gives the scalar loop (``tag``: the caller's label for it)."""
    __slots__ = ("trajectory", "x0", "fault_events", "wind_events", "turbulence", "tag")

    def __init__(self, trajectory, x0, fault_events, wind_events, turbulence, tag=None):
        self.trajectory, self.x0 = trajectory, tuple(x0)
        self.fault_events, self.wind_events = list(fault_events), list(wind_events)
        self.turbulence, self.tag = turbulence, tag

    @classmethod
    def from_scenario(cls, sc, tag=None):
        check_supported(sc)
        x0 = initial_state(sc.initial_position, tuple(math.radians(a) for a in sc.initial_euler_deg))
        return cls(sc.trajectory(), x0, sc.fault_events(), sc.wind_events(), sc.turbulence, tag)


def check_supported(sc):
    """Refuse what the batch does not model (it would silently fly the perfect-state, gust-free, exact-model loop)."""
    what = [w for w, on in (("sensors (measured state)", sc.sensors is not None), ("wind gusts", bool(sc.gusts)),
                            ("model_error (controller model vs vehicle)", sc.has_model_error)) if on]
    if what:
        raise ConfigError(f"scenario {sc.name}: the batched sweep simulator (vtolft sweep, core/batch.py) does not "
                          f"model {', '.join(what)}; run it with `vtolft sim` / simulate(), or remove those sections")


def _event_table(lists, width):
    """Event times (M, N) and values (M, width, N), padded with t = inf (rows on the last axis)."""
    n = len(lists)
    m = max(1, max((len(x) for x in lists), default=0))
    tt = np.full((m + 1, n), np.inf)
    vv = np.zeros((m + 1, width, n))
    for i, evs in enumerate(lists):
        for j, (t, v) in enumerate(evs):
            tt[j, i] = t
            vv[j, :, i] = v
    return tt, vv


# ------------------------------------------------------------------------------------------------
# RK4 stage layout (Batch._rk4): the stage state B (20, N) is x (13 rows: p, v, a0..a3, ox, oy, oz), -a0..-a3
# (rows 13-16) and the air-relative velocity v - wind (rows 17-19); every product of a stage is L[r] R[r] with
# L = B.take(_RK_IL), R = B.take(_RK_IR) (rows 7-19 of L first times _RK4Buffers.jj: J, ones, -J):
#   0-2    a1 a3, a2 a3, a0 a0                      | 10-12  a0 a2, -a0 a1, -a1 a1    (R(q) e3: 0-2 + 10-12, then
#   3-6    [-a1, a0, a3, -a2] ox                    | 13-16  [-a2, -a3, a0, a1] oy     20, 21 into the third)
#   7-9    (oy J2) oz, (oz J0) ox, (ox J1) oy       | 17-19  (oz -J1) oy, (ox -J2) oz, (oy -J0) ox   (w x J w)
#   20-21  -a2 a2, a3 a3;  22-25  [-a3, a2, -a1, a0] oz  (q' = P(q) w: 3-6 + 13-16, then + 22-25);  26-28  air^2
# so one sum L[0:10] + L[10:20] makes the first additions of the thrust direction, q' and w x J w together.
_RK_IL = np.array([7, 8, 6, 14, 6, 9, 15, 11, 12, 10,
                   6, 13, 14, 15, 16, 6, 7, 12, 10, 11,
                   15, 9, 16, 8, 14, 6, 17, 18, 19], dtype=np.intp)
_RK_IR = np.array([9, 9, 6, 10, 10, 10, 10, 12, 10, 11,
                   8, 7, 7, 11, 11, 11, 11, 11, 12, 10,
                   8, 9, 12, 12, 12, 12, 17, 18, 19], dtype=np.intp)
_TAU_A = np.array([3, 0, 0], dtype=np.intp)      # the body torques from the rotor thrusts: f3 - f1, f0 - f2, f0 - f1
_TAU_B = np.array([1, 2, 1], dtype=np.intp)


class _RK4Buffers:
    """Work arrays of Batch._rk4 for N rows and their views (reused from tick to tick: nothing in them outlives a
    step), and the inertia constants as full (k, N) blocks (as :meth:`_Rows._blocks`)."""

    def __init__(self, n, J):
        J0, J1, J2 = J
        self.n = n
        self.B = B = np.empty((20, n))
        self.B13, self.Bv, self.Bz, self.Bq, self.Bqn, self.Bair = B[0:13], B[3:6], B[2], B[6:10], B[13:17], B[17:20]
        self.d = [np.empty((13, n)) for _ in range(4)]
        self.dv = [(d[0:3], d[3:6], d[5], d[6:10], d[10:13]) for d in self.d]
        self.s10 = s10 = np.empty((10, n))
        self.tt, self.tt2, self.q4, self.w3 = s10[0:3], s10[2], s10[3:7], s10[7:10]
        self.air, self.tm = np.empty((3, n)), np.empty((3, n))
        self.k = np.empty(n)
        self.low = np.empty(n, dtype=bool)
        self.jj = np.repeat(np.array([J2, J0, J1] + [1.0] * 7 + [-J1, -J2, -J0], dtype=float)[:, None], n, axis=1)
        self.ij = np.repeat(np.array([1.0 / J0, 1.0 / J1, 1.0 / J2])[:, None], n, axis=1)


_RK_BUFS: dict = {}


def _rk4_buffers(n, J) -> _RK4Buffers:
    key = (n, J)
    bf = _RK_BUFS.get(key)
    if bf is None:
        if len(_RK_BUFS) > 64:
            _RK_BUFS.clear()
        bf = _RK_BUFS[key] = _RK4Buffers(n, J)
    return bf


class Batch(_Rows):
    """N closed loops stepped together. Build with :meth:`from_scenarios` or :meth:`from_rows`."""

    _fields = ("X", "motor", "airborne", "ever_airborne", "crashed", "k", "qc", "thrust", "cmd", "ref0", "fault", "wmean",
               "f_t", "f_v", "f_i", "w_t", "w_v", "w_i", "turb_id", "end_k", "ec_sum", "ec_n")

    # shared by every row (set by from_rows; copied by take/concat)
    controller: str
    params: Params
    schedule: LoopSchedule
    dt: float                   # s, plant step
    m: float                    # kg
    g: float                    # m/s^2
    J: tuple[float, float, float]        # kg m^2, principal inertia
    l: float                    # m, arm length
    cy: float                   # m, yaw moment coefficient
    fm: float                   # N, rotor thrust limit
    cd: float                   # N s^2/m^2, drag coefficient
    tau_m: float                # s, motor time constant (0: no lag)
    dtau: tuple[float, float, float]     # N m, disturbance torque
    ground: bool
    crash_speed: float          # m/s
    motor_beta: float           # motor lag's discrete coefficient
    turb: Array                 # (U, T, 3) m/s: the turbulence sequences of the distinct parameter sets
    traj: _TrajRows
    pos: Union[_ProposedPos, _PidPos]
    att: Union[_ProposedAtt, _PidAtt]
    row_gains: bool = False
    _bf = None                  # _RK4Buffers for this many rows
    _omf = None                 # (fault, 1 - fault): the effectiveness, while ``fault`` is that array unchanged
    _air_all = None             # (airborne, ever_airborne) arrays known to be all True
    _tb = None                  # (L, 3, N) turbulence samples of the next ticks (_turbulence_now)
    _tb_j = 0                   # the next one
    _tb_k = None                # the ``k`` array they were gathered for (None: gather again)
    _ev_wait: int               # ticks before any row's next event can be due
    # per row (the last axis; listed in _fields)
    X: Array                    # (13, N) state: p (m), v (m/s), q (scalar first), w (rad/s, body)
    motor: Array                # (4, N) N, lagged rotor thrusts
    airborne: Array             # (N,) bool
    ever_airborne: Array        # (N,) bool
    crashed: Array              # (N,) int, crash code of vtolft_ros.core.envelope (0 = flying)
    k: Array                    # (N,) int, tick count
    qc: Array                   # (4, N) attitude command
    thrust: Array               # (N,) N, thrust command
    cmd: Array                  # (4, N) N, rotor thrust commands
    ref0: Array                 # (3, N) m, reference position at the last position tick
    fault: Array                # (4, N) loss of effectiveness in force
    wmean: Array                # (3, N) m/s, mean wind in force
    f_t: Array                  # (M, N) s, fault event times (inf: none)
    f_v: Array                  # (M, 4, N) fault event values
    f_i: Array                  # (N,) int, next fault event
    w_t: Array                  # (M, N) s, wind event times
    w_v: Array                  # (M, 3, N) m/s, wind event values
    w_i: Array                  # (N,) int, next wind event
    turb_id: Array              # (N,) int, row of ``turb``
    end_k: Array                # (N,) int, tick at which the row ended (crash), -1 = running
    ec_sum: Array               # (N,) N, sum of the total actual thrust over attitude ticks
    ec_n: Array                 # (N,) attitude ticks counted in ec_sum

    # construction -----------------------------------------------------------------------------
    @classmethod
    def from_scenarios(cls, scenarios, controller=None, params=None, horizon_s=None):
        rows = [RowSpec.from_scenario(sc) for sc in scenarios]
        ctrl = controller or scenarios[0].controller
        prm = params or scenarios[0].params
        if params is None and any(sc.params != prm for sc in scenarios):
            raise ConfigError("batch: all scenarios must use the same parameters (pass params= to override)")
        horizon = horizon_s if horizon_s is not None else max(sc.duration for sc in scenarios)
        return cls.from_rows(rows, ctrl, prm, horizon)

    @classmethod
    def from_rows(cls, rows, controller, params: Params, horizon_s: float):
        self = cls()
        n = len(rows)
        self.controller, self.params = controller, params
        self.schedule = LoopSchedule(params)     # the tick plan, shared with the scalar loop
        self.dt = 1.0 / params.plant.rate_hz
        v, pl = params.vehicle, params.plant
        self.m, self.g, self.J = v.mass, v.gravity, tuple(v.inertia)
        self.l, self.cy, self.fm = v.arm_length, v.yaw_moment_coeff, v.rotor_thrust_max
        self.cd, self.tau_m, self.dtau = pl.drag_coefficient, pl.motor_time_constant, tuple(pl.torque_disturbance)
        self.ground, self.crash_speed = pl.ground, pl.crash_speed
        self.motor_beta = 1.0 - math.exp(-self.dt / self.tau_m) if self.tau_m > 0 else 1.0
        self.traj = _TrajRows.from_specs([r.trajectory for r in rows])
        self.X = _f([r.x0 for r in rows]).T.copy()      # (13, N)
        self.motor = np.zeros((4, n))
        self.airborne = self.X[2] > 0.05
        self.ever_airborne = self.airborne.copy()
        self.crashed = np.zeros(n, dtype=np.int64)      # crash codes of vtolft_ros.core.envelope (OK ... TOUCHDOWN)
        self.k = np.zeros(n, dtype=np.int64)
        self.qc = np.zeros((4, n))
        self.qc[0] = 1.0
        self.thrust = np.zeros(n)
        self.cmd = np.zeros((4, n))
        self.ref0 = np.zeros((3, n))
        self.fault = np.zeros((4, n))
        self.wmean = np.zeros((3, n))
        self.f_t, self.f_v = _event_table([r.fault_events for r in rows], 4)
        self.w_t, self.w_v = _event_table([r.wind_events for r in rows], 3)
        self.f_i = np.zeros(n, dtype=np.int64)
        self.w_i = np.zeros(n, dtype=np.int64)
        self._ev_wait = 0
        # turbulence: one exact sequence per distinct parameter set
        n_ticks = int(round(horizon_s / self.dt)) + 2
        uniq = list(dict.fromkeys(r.turbulence for r in rows))
        self.turb = np.stack([turbulence_sequence(tp, self.dt, n_ticks) for tp in uniq])   # (U, T, 3)
        self.turb_id = np.array([uniq.index(r.turbulence) for r in rows], dtype=np.int64)
        self.end_k = np.full(n, -1, dtype=np.int64)     # tick count at which a row ended (crash), -1 = running
        self.ec_sum = np.zeros(n)                       # sum of total actual thrust over attitude ticks
        self.ec_n = np.zeros(n)
        self.pos, self.att = _make_controllers(controller, params, n)
        return self

    @property
    def n(self):
        return self.X.shape[1]

    def set_row_gains(self, alpha_p=None, k4=None) -> "Batch":
        """Per-row values of the proposed controller's alpha_p (s) and kappa4 (N m s/rad), for parameter studies:
        the same arithmetic with the scalar gain replaced by an array over the rows (each row equals a run with
        its own scalar value; test_batch_row_gains). Such a batch cannot be taken or concatenated."""
        pos, att = self.pos, self.att
        if self.controller != "proposed" or not isinstance(pos, _ProposedPos) or not isinstance(att, _ProposedAtt):
            raise ConfigError("batch.set_row_gains: only for the proposed controller")
        dt = 1.0 / self.params.position.rate_hz
        if alpha_p is not None:
            a = _f(alpha_p)
            if a.shape != (self.n,) or not (a > 0).all():
                raise ConfigError(f"batch.set_row_gains: alpha_p needs {self.n} positive values")
            est = pos.est
            if est is None:
                raise ConfigError("batch.set_row_gains: alpha_p needs the position estimator (position.estimator: true)")
            est.alpha = a
            est.beta = 1.0 - np.exp(-dt / a)
            est.gain = est.beta / dt
        if k4 is not None:
            k = _f(k4)
            if k.shape != (self.n,) or not (k > 0).all():
                raise ConfigError(f"batch.set_row_gains: k4 needs {self.n} positive values")
            att.k4 = k
        self.row_gains = True
        return self

    def _parts(self):
        return [self, self.traj] + self.pos.rows() + self.att.rows()

    def _copy(self) -> "Batch":
        """A copy sharing the parameters and gains, with its own trajectory, controller and estimator objects
        (take / concat set their rows)."""
        new = copy.copy(self)
        new.traj = copy.copy(self.traj)
        new.pos, new.att = copy.copy(self.pos), copy.copy(self.att)
        for c in (new.pos, new.att):
            if c.est is not None:
                c.est = copy.copy(c.est)
        return new

    def take(self, idx) -> "Batch":
        """A new batch with rows ``idx`` (copies: the snapshot of those rows' complete state)."""
        if self.row_gains:
            raise ConfigError("batch.take: a batch with per-row gains (set_row_gains) cannot be taken")
        idx = np.asarray(idx, dtype=np.int64)
        new = self._copy()
        for old, nw in zip(self._parts(), new._parts()):
            old._take_into(nw, idx)
        return new

    @staticmethod
    def concat(batches) -> "Batch":
        """Rows of several batches (same controller and parameters, tick phases aligned) in one batch."""
        b0 = batches[0]
        if any(b.row_gains for b in batches):
            raise ConfigError("batch.concat: a batch with per-row gains (set_row_gains) cannot be concatenated")
        new = b0._copy()
        # turbulence tables: stack and re-index
        T = max(b.turb.shape[1] for b in batches)
        tabs = [np.pad(b.turb, ((0, 0), (0, T - b.turb.shape[1]), (0, 0))) for b in batches]
        offs = np.cumsum([0] + [t.shape[0] for t in tabs[:-1]])
        # event tables may have different widths: padded with t = inf
        for tn, vn in (("f_t", "f_v"), ("w_t", "w_v")):
            m = max(getattr(b, tn).shape[0] for b in batches)
            for b in batches:
                pad = m - getattr(b, tn).shape[0]
                if pad:
                    setattr(b, tn, np.pad(getattr(b, tn), ((0, pad), (0, 0)), constant_values=np.inf))
                    setattr(b, vn, np.pad(getattr(b, vn), ((0, pad), (0, 0), (0, 0))))
        for parts in zip(*[b._parts() for b in batches], new._parts()):
            *olds, nw = parts
            _concat_rows(olds, nw)
        new.turb = np.concatenate(tabs, axis=0)
        new.turb_id = np.concatenate([b.turb_id + off for b, off in zip(batches, offs)])
        new._ev_wait = 0
        if len({b0.schedule.phase(int(x)) for x in new.k}) > 1:
            raise ConfigError("batch.concat: rows' tick phases differ (loops would not be due together)")
        return new

    def set_fault_events(self, events_per_row):
        """Replace every row's fault schedule: a list (per row) of (t, fault vector) events."""
        self.f_t, self.f_v = _event_table(events_per_row, 4)
        self.f_i = np.zeros(self.n, dtype=np.int64)
        self._ev_wait = 0
        # events already in the past relative to the row's time apply at the next tick, as in the scalar loop

    def compact(self, keep) -> "Batch":
        return self.take(np.flatnonzero(keep))

    # stepping ---------------------------------------------------------------------------------
    def time(self):
        return self.k * self.dt

    def _apply_events(self, t):
        """The rows' fault and wind events due at their times ``t``; sets the countdown of ticks before the next
        can be due (:meth:`tick`)."""
        rows = np.arange(self.n)
        for tt, vv, ii, target in ((self.f_t, self.f_v, "f_i", "fault"), (self.w_t, self.w_v, "w_i", "wmean")):
            i = getattr(self, ii)
            while True:
                nxt = tt[i, rows]
                due = nxt <= t + EVENT_TOL_S
                if not _any(due):
                    break
                cur = getattr(self, target)
                cur[:, due] = vv[i[due], :, rows[due]].T
                self._omf = None               # the fault array changed in place
                i = i + due
                setattr(self, ii, i)
        slack = min(float(np.min(self.f_t[self.f_i, rows] - t)), float(np.min(self.w_t[self.w_i, rows] - t)))
        self._ev_wait = int(min(slack / self.dt, 1e9)) - 2 if math.isfinite(slack) else 1 << 40

    def tick(self, record=None):
        """One plant tick for every row on the schedule (:mod:`vtolft_ros.core.loop_schedule`): events, due loops,
        plant step. Returns True on a position tick."""
        k0 = int(self.k[0])
        if self._ev_wait > 0:          # no row's next event can be due yet (a conservative count of ticks)
            self._ev_wait -= 1
        else:
            self._apply_events(self.k * self.dt)
        X = self.X
        pos_due, att_due, _ctl, _sense, _clock, _status = self.schedule.due(k0)
        if pos_due:
            t = self.k * self.dt
            ref = self.traj(t)
            self.ref0 = np.array(ref[0])
            self._check_envelope()
            if record is not None:
                record(self, t, ref)
            qc, thrust = self.pos.step(X[0:3], X[3:6], self.ref0, ref[1], ref[2])
            self.qc = np.array(qc)
            self.thrust = thrust
        if att_due:
            self.cmd = self.att.step(X[6:10], X[10:13], self.qc, self.thrust)
        wind = self.wmean + self._turbulence_now(k0)
        self._plant_step(self.cmd, self.fault, wind)
        if att_due:
            live = self.end_k < 0          # as simulate(): samples before the row's end time
            self.ec_sum = self.ec_sum + np.where(live, self._T, 0.0)     # _T: ((f0 + f1) + f2) + f3 of this step
            self.ec_n = self.ec_n + live
        k = self.k = self.k + 1
        if self._tb_k is not None:
            self._tb_k = k
        return pos_due

    def _turbulence_now(self, k0):
        """``turb[turb_id, k].T`` (3, N), the rows' turbulence samples at this tick, from a block of the next
        ticks' samples gathered once (every row advances one tick per tick, so a row's samples are consecutive;
        the block is rebuilt when it runs out or when ``k`` was replaced other than by :meth:`tick`)."""
        if self.k is not self._tb_k or self._tb_j >= self._tb.shape[0]:
            self._tb_k = None
            length = min(600, max(8, 1_500_000 // (3 * self.n)), self.turb.shape[1] - int(self.k.max()))   # <= 12 MB
            if length <= 0:
                return self.turb[self.turb_id, self.k].T
            off = self.k - k0
            pairs, inv = np.unique(np.stack([self.turb_id, off]), axis=1, return_inverse=True)
            blk = np.empty((length, 3, pairs.shape[1]))
            for g, (u, o) in enumerate(pairs.T.tolist()):
                blk[:, :, g] = self.turb[u, k0 + o:k0 + o + length, :]
            self._tb = blk.take(inv.reshape(-1), axis=2)        # (length, 3, N)
            self._tb_j = 0
            self._tb_k = self.k
        j = self._tb_j
        self._tb_j = j + 1
        return self._tb[j]

    def _check_envelope(self):
        """The envelope check of vtolft_ros.core.envelope at a position tick, on the state at this tick against
        this tick's reference; a row that violates it ends HERE (end_k = this tick, as simulate())."""
        X = self.X
        code = envelope_code(X[0:3], self.ref0, X[6:10], self.airborne, self.ever_airborne)
        newly = (self.crashed == 0) & (code != 0)
        if _any(newly):
            self.crashed = np.where(newly, code, self.crashed)
            self.end_k = np.where(newly & (self.end_k < 0), self.k, self.end_k)

    def _plant_step(self, f_cmd, fault, wind):
        """Plant.step over rows: saturation, motor lag, fault, RK4, renormalisation, ground, crash flags.

        ``f_cmd`` (4, N) commanded rotor thrusts (N), ``fault`` (4, N) loss of effectiveness, ``wind`` (3, N) m/s.
        Returns the actual rotor thrusts (4, N) (their sum, the total thrust, is kept in ``_T``). The common case
        (no row on the ground, every state finite) takes the short path: the same values with fewer numpy calls."""
        sat = np.minimum(np.maximum(f_cmd, 0.0), self.fm)       # _clip
        if self.tau_m > 0:
            mot = self.motor + self.motor_beta * (sat - self.motor)
        else:
            mot = sat
        self.motor = mot
        omf = self._omf
        if omf is None or omf[0] is not fault:
            omf = self._omf = (fault, 1.0 - fault)
        fa = mot * omf[1]
        f0, f1, f2, f3 = fa
        T = f0 + f1
        T += f2
        T += f3                                                   # ((f0 + f1) + f2) + f3, as Plant.step
        LC, DT = self._blocks(self.X.shape[1], lambda: ((self.l, self.l, self.cy), self.dtau))   # (l, l, c), dtau
        tau = fa.take(_TAU_A, axis=0)
        tau -= fa.take(_TAU_B, axis=0)                            # f3 - f1, f0 - f2, f0 - f1
        t2 = tau[2]
        t2 += f2
        t2 -= f3
        tau *= LC
        tau += DT                     # l (f3 - f1) + dtau_x, l (f0 - f2) + dtau_y, c (((f0 - f1) + f2) - f3) + dtau_z
        n = self._rk4(self.X, T, tau, wind)
        Q = n[6:10]
        QQ = Q * Q
        s = QQ[0] + QQ[1]
        s += QQ[2]
        s += QQ[3]
        Q /= np.sqrt(s)                                           # renormalise q, as Plant.step
        z = n[2]
        below = z <= 0.0
        if self.ground and np.count_nonzero(below):
            impact = below & self.airborne & (n[5] < -self.crash_speed) & (self.crashed == 0)
            self.crashed = np.where(impact, 1, self.crashed)
            n[2:6, below] = 0.0
            up = z > 0.05
            self.airborne = np.where(below, False, self.airborne | up)
            self.ever_airborne = self.ever_airborne | up
        else:
            known = self._air_all
            if known is None or known[0] is not self.airborne or known[1] is not self.ever_airborne:
                up = z > 0.05                  # (once every row is and was airborne, a | up stays all True)
                air = self.airborne = self.airborne | up
                ever = self.ever_airborne = self.ever_airborne | up
                if np.count_nonzero(air) == air.shape[0] and np.count_nonzero(ever) == ever.shape[0]:
                    self._air_all = (air, ever)
        if not math.isfinite(n.sum()):        # a finite sum: every entry finite (else the exact per-row test)
            fin = np.isfinite(n).all(axis=0)
            bad = ~fin & (self.crashed == 0)
            self.crashed = np.where(bad, 2, self.crashed)
        self.X = n
        self._T = T
        return fa

    def _rk4(self, x, T, tau, wind):
        """Plant._rk4 over rows: the same four stages, each row with the same operations in the same order (bit
        for bit). ``x`` (13, N) state, ``T`` (N,) total thrust (N), ``tau`` (3, N) (or three (N,)) body torques
        (N m), ``wind`` (3, N) air velocity (m/s, world frame). A stage is a few calls on same-shape blocks (the
        layout above; why: docs/performance.md, "Cheaper ticks")."""
        m, g, dt = self.m, self.g, self.dt
        add, sub, mul = np.add, np.subtract, np.multiply
        bf = self._bf
        if bf is None or bf.n != x.shape[1]:
            bf = self._bf = _rk4_buffers(x.shape[1], self.J)
        TM = bf.tm
        tm = TM[2]
        np.divide(T, m, tm)                  # tm = T / m
        mul(tm, 2.0, TM[0])                  # tm2 = 2 tm
        TM[1] = TM[0]
        TAU = tau if isinstance(tau, np.ndarray) and tau.shape == (3, x.shape[1]) else np.array(tau, dtype=float)
        cdm = -self.cd / m
        ground = self.ground
        B, B13, BV, BZ, BQ, BQN, BAIR = bf.B, bf.B13, bf.Bv, bf.Bz, bf.Bq, bf.Bqn, bf.Bair
        AIR, K, S10, TT, TT2, Q4, W3 = bf.air, bf.k, bf.s10, bf.tt, bf.tt2, bf.q4, bf.w3
        JJ, IJ, LOW = bf.jj, bf.ij, bf.low
        IL, IR = _RK_IL, _RK_IR

        def stage(D, views):
            # the stage state is B[0:13], with -q in B[13:17]
            D03, D36, D5, D610, D1013 = views
            D03[...] = BV
            sub(BV, wind, BAIR)
            L = B.take(IL, axis=0)
            L7 = L[7:20]
            mul(L7, JJ, L7)
            mul(L, B.take(IR, axis=0), L)    # every product of the stage, one per row (_RK_IL / _RK_IR)
            add(L[26], L[27], K)
            add(K, L[28], K)
            np.sqrt(K, K)
            mul(K, cdm, K)                   # cdm sqrt((ax ax + ay ay) + az az)
            mul(BAIR, K, AIR)                # k ax, k ay, k az
            add(L[0:10], L[10:20], S10)      # a1 a3 + a0 a2, a2 a3 - a0 a1, a0 a0 - a1 a1; (P w)'s first sums; w x Jw
            add(TT2, L[20], TT2)
            add(TT2, L[21], TT2)             # ((a0 a0 - a1 a1) - a2 a2) + a3 a3
            mul(TT, TM, TT)                  # tm2 (.), tm2 (.), tm (.)
            sub(TT2, g, TT2)
            add(TT, AIR, D36)
            if ground:
                np.less_equal(BZ, 0.0, LOW)
                if np.count_nonzero(LOW):
                    rest = LOW & (D5 <= 0.0)
                    if _any(rest):
                        D[0:6, rest] = 0.0
            # q' = P(q) w; 0.5 ((-a1 ox - a2 oy) - a3 oz) as in Plant._rk4
            add(Q4, L[22:26], Q4)
            mul(Q4, 0.5, D610)
            # J w' = tau - w x Jw
            sub(TAU, W3, W3)
            mul(W3, IJ, D1013)

        def state(d, c):                     # B = x + c d (and -q)
            mul(d, c, B13)
            add(B13, x, B13)
            np.negative(BQ, BQN)

        (d1, d2, d3, d4), (v1, v2, v3, v4) = bf.d, bf.dv
        B13[...] = x
        np.negative(BQ, BQN)
        h = 0.5 * dt
        stage(d1, v1)
        state(d1, h)
        stage(d2, v2)
        state(d2, h)
        stage(d3, v3)
        state(d3, dt)
        stage(d4, v4)
        add(d2, d3, d2)
        mul(d2, 2.0, d2)
        add(d2, d1, d2)
        add(d2, d4, d2)
        mul(d2, dt / 6.0, d2)
        return x + d2                        # x + (dt / 6) (d1 + 2 (d2 + d3) + d4)

    # running ----------------------------------------------------------------------------------
    def run(self, n_ticks: int, record=None):
        """Advance every row ``n_ticks`` ticks. Rows that crash keep being stepped (their state is frozen in
        ``end_k``)."""
        with np.errstate(all="ignore"):
            for _ in range(n_ticks):
                self.tick(record)
                if np.count_nonzero(self.crashed):
                    newly = (self.crashed != 0) & (self.end_k < 0)
                    if _any(newly):
                        self.end_k = np.where(newly, self.k, self.end_k)
        return self


def _concat_rows(olds, new):
    for name in olds[0]._fields:
        arrs = [getattr(o, name) for o in olds]
        setattr(new, name, np.concatenate(arrs, axis=-1) if arrs[0].ndim > 1 else np.concatenate(arrs))


# ------------------------------------------------------------------------------------------------
# convenience: the scalar simulate()'s p/p0 series and metrics for a batch of scenarios

def simulate_batch(scenarios, controller=None, params=None, duration=None, row_gains=None):
    """Run scenarios as one batch (same controller and parameters). Returns a list of dicts per row:
    ``t``, ``p``, ``p0`` at position ticks (like SimResult.pos), ``crashed``, ``end_time``, ``ec_n``.
    ``row_gains``: {"alpha_p": [...], "k4": [...]} per row (:meth:`Batch.set_row_gains`).
    Rows that crash keep their series before their end time, like simulate(): up to the tick whose plant step
    crashed, or up to (excluding) the position tick at which the envelope check failed."""
    dur = duration if duration is not None else max(sc.duration for sc in scenarios)
    b = Batch.from_scenarios(scenarios, controller, params, horizon_s=dur)
    if row_gains:
        b.set_row_gains(**row_gains)
    n_ticks = int(round(dur / b.dt))
    ts, ps, p0s = [], [], []

    def rec(batch, t, ref):
        ts.append(t.copy())
        ps.append(batch.X[0:3].copy())
        p0s.append(np.array(ref[0]))

    done = 0
    while done < n_ticks:             # in blocks, stopping once every row has ended (crashed)
        step = min(600, n_ticks - done)
        b.run(step, record=rec)
        done += step
        if (b.end_k >= 0).all():
            break
    T = np.array(ts)          # (K, N)
    P = np.array(ps)          # (K, 3, N)
    P0 = np.array(p0s)
    out = []
    for i in range(b.n):
        end = b.end_k[i]
        m = T[:, i] < end * b.dt - 1e-12 if end >= 0 else np.ones(len(T), dtype=bool)
        out.append({"t": T[m, i], "p": P[m, :, i], "p0": P0[m, :, i], "crashed": bool(b.crashed[i]),
                    "crash_code": int(b.crashed[i]),
                    "end_time": (end if end >= 0 else n_ticks) * b.dt,
                    "ec_n": float(b.ec_sum[i] / max(b.ec_n[i], 1.0))})
    return out
