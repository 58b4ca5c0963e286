# SPDX-License-Identifier: Apache-2.0
"""The simulated VTOL plant: eqs. (1)-(6), quaternion state, RK4, faults, drag, ground contact.

State (world ENU / body FLU): p (m), v (m/s, world), q (body -> world, scalar-first), w (rad/s,
body). Inputs held over one step (zero-order hold): rotor thrust commands f_cmd (N), the fault
vector v_i (loss of effectiveness, 0 <= v_i < 1) and the wind velocity (m/s, world).

Actual rotor thrust (PAPER_NOTES): f_i = (1 - v_i) sat(f_cmd_i) with sat to [0, f_max], after an
optional first-order motor lag on sat(f_cmd_i) (updated exactly once per step, held over it).
Wrench from thrusts by Remark 1. Disturbance force: air-relative quadratic drag
d_t = -c_d (v - w)|v - w|; disturbance torque d_tau constant (default 0).

Ground contact at z = 0: the vehicle cannot go below the ground; while in contact its linear
velocity is zero (it sits, it does not slide); rotation stays free. Touching down faster than
``crash_speed`` after having been airborne is a crash.
"""

from math import exp, isfinite, sqrt

from .mixer import wrench_from_thrusts
from .quaternion import body_z, from_euler


class PlantState(tuple):
    """(p, v, q, w) as a flat 13-tuple with accessors."""
    __slots__ = ()
    p = property(lambda s: s[0:3])
    v = property(lambda s: s[3:6])
    q = property(lambda s: s[6:10])
    w = property(lambda s: s[10:13])


def initial_state(position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                  rates=(0.0, 0.0, 0.0)) -> PlantState:
    """Initial state from position (m), Z-Y-X Euler angles (rad), velocity and body rates."""
    q = from_euler(*euler)
    return PlantState(tuple(float(x) for x in (*position, *velocity, *q, *rates)))


class Plant:
    """6-DOF rigid body (eqs. 1-4) with rotor faults (6); RK4 at a fixed step ``dt``."""

    def __init__(self, vehicle, plant_params, state: PlantState):
        self.m = vehicle.mass
        self.g = vehicle.gravity
        self.J = tuple(vehicle.inertia)
        self.l = vehicle.arm_length
        self.c = vehicle.yaw_moment_coeff
        self.f_max = vehicle.rotor_thrust_max
        self.cd = plant_params.drag_coefficient
        self.tau_m = plant_params.motor_time_constant
        self.dtau = tuple(plant_params.torque_disturbance)
        self.ground = plant_params.ground
        self.crash_speed = plant_params.crash_speed
        self.dt = 1.0 / plant_params.rate_hz
        self.motor_beta = 1.0 - exp(-self.dt / self.tau_m) if self.tau_m > 0 else 1.0
        self.state = PlantState(state)
        self.motor: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)   # thrust after saturation and lag, before faults
        self.thrust_actual = (0.0, 0.0, 0.0, 0.0)
        self.airborne = state[2] > 0.05
        self.ever_airborne = self.airborne
        self.crashed: str | None = None   # reason string once crashed
        #: (state before the step, motor thrusts, actual thrusts, wind) of the last step
        self._dist_inputs: tuple | None = None
        self.last_wind = (0.0, 0.0, 0.0)

    def step(self, f_cmd, fault, wind):
        """Advance one step of ``dt`` with inputs held; returns the new state."""
        fm = self.f_max
        c0, c1, c2, c3 = f_cmd
        sat = (0.0 if c0 < 0.0 else (fm if c0 > fm else c0), 0.0 if c1 < 0.0 else (fm if c1 > fm else c1),
               0.0 if c2 < 0.0 else (fm if c2 > fm else c2), 0.0 if c3 < 0.0 else (fm if c3 > fm else c3))
        if self.tau_m > 0:
            b = self.motor_beta
            mot = tuple(m + b * (s - m) for m, s in zip(self.motor, sat))
        else:
            mot = sat
        self.motor = mot
        fa = (mot[0] * (1.0 - fault[0]), mot[1] * (1.0 - fault[1]), mot[2] * (1.0 - fault[2]), mot[3] * (1.0 - fault[3]))
        self.thrust_actual = fa
        self.last_wind = wind
        T, tau = wrench_from_thrusts(fa, self.l, self.c)
        tau = (tau[0] + self.dtau[0], tau[1] + self.dtau[1], tau[2] + self.dtau[2])
        x = self.state
        n = self._rk4(x, T, tau, wind)
        qn = sqrt(n[6] * n[6] + n[7] * n[7] + n[8] * n[8] + n[9] * n[9])   # renormalise q (PAPER_NOTES)
        n[6] /= qn
        n[7] /= qn
        n[8] /= qn
        n[9] /= qn
        if self.ground and n[2] <= 0.0:
            if self.airborne and n[5] < -self.crash_speed and self.crashed is None:
                self.crashed = f"ground impact at {-n[5]:.2f} m/s"
            n[2] = 0.0
            n[3] = n[4] = n[5] = 0.0
            self.airborne = False
        elif n[2] > 0.05:
            self.airborne = self.ever_airborne = True
        if self.crashed is None and not isfinite(sum(n)):
            self.crashed = "non-finite state"
        self.state = PlantState(n)
        self._dist_inputs = (x, mot, fa, wind)
        return self.state

    @property
    def disturbance_force(self):
        """True lumped force disturbance of the last step, d_t/m - T_f R e3/m (m/s^2, world), at the step's start."""
        if self._dist_inputs is None:
            return (0.0, 0.0, 0.0)
        x, mot, fa, wind = self._dist_inputs
        tf = (mot[0] - fa[0]) + (mot[1] - fa[1]) + (mot[2] - fa[2]) + (mot[3] - fa[3])   # T_f
        ez = body_z(x[6:10])
        d = self._drag(x[3:6], wind)
        m = self.m
        return ((d[0] - tf * ez[0]) / m, (d[1] - tf * ez[1]) / m, (d[2] - tf * ez[2]) / m)

    @property
    def disturbance_torque(self):
        """True lumped torque disturbance of the last step, d_tau - tau_f (N m, body)."""
        if self._dist_inputs is None:
            return tuple(self.dtau)
        _, mot, fa, _ = self._dist_inputs
        _, tauf = wrench_from_thrusts(tuple(a - b for a, b in zip(mot, fa)), self.l, self.c)
        return (self.dtau[0] - tauf[0], self.dtau[1] - tauf[1], self.dtau[2] - tauf[2])

    def _drag(self, v, wind):
        ax, ay, az = v[0] - wind[0], v[1] - wind[1], v[2] - wind[2]
        k = -self.cd * sqrt(ax * ax + ay * ay + az * az)
        return (k * ax, k * ay, k * az)

    def _rk4(self, x, T, tau, wind):
        """One classical RK4 step of eqs. (1)-(4) with inputs held, written out in scalars for speed.

        Each stage evaluates: v' = -g e3 + (T/m) R(q) e3 + d_t/m with d_t the air-relative drag
        (eq. 2); q' = P(q) w (eq. 3); J w' = -w x Jw + tau (eq. 4); p' = v (eq. 1). While resting on
        the ground (z <= 0 and net vertical force down) the translational derivatives are zero.
        """
        m, g, dt = self.m, self.g, self.dt
        J0, J1, J2 = self.J
        iJ0, iJ1, iJ2 = 1.0 / J0, 1.0 / J1, 1.0 / J2
        wnx, wny, wnz = wind
        tx, ty, tz = tau
        tm = T / m
        tm2 = 2.0 * tm
        cdm = -self.cd / m
        ground = self.ground
        h = 0.5 * dt
        px, py, pz, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = x
        # stage 1
        ax, ay, az = vx - wnx, vy - wny, vz - wnz
        k = cdm * sqrt(ax * ax + ay * ay + az * az)
        dvx1 = tm2 * (q1 * q3 + q0 * q2) + k * ax
        dvy1 = tm2 * (q2 * q3 - q0 * q1) + k * ay
        dvz1 = tm * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) - g + k * az
        dpx1, dpy1, dpz1 = vx, vy, vz
        if ground and pz <= 0.0 and dvz1 <= 0.0:
            dpx1 = dpy1 = dpz1 = dvx1 = dvy1 = dvz1 = 0.0
        dq01 = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
        dq11 = 0.5 * (q0 * wx - q3 * wy + q2 * wz)
        dq21 = 0.5 * (q3 * wx + q0 * wy - q1 * wz)
        dq31 = 0.5 * (-q2 * wx + q1 * wy + q0 * wz)
        dwx1 = (tx - (wy * J2 * wz - wz * J1 * wy)) * iJ0
        dwy1 = (ty - (wz * J0 * wx - wx * J2 * wz)) * iJ1
        dwz1 = (tz - (wx * J1 * wy - wy * J0 * wx)) * iJ2
        pz2 = pz + h * dpz1
        vx2 = vx + h * dvx1
        vy2 = vy + h * dvy1
        vz2 = vz + h * dvz1
        q02 = q0 + h * dq01
        q12 = q1 + h * dq11
        q22 = q2 + h * dq21
        q32 = q3 + h * dq31
        wx2 = wx + h * dwx1
        wy2 = wy + h * dwy1
        wz2 = wz + h * dwz1
        # stage 2
        ax, ay, az = vx2 - wnx, vy2 - wny, vz2 - wnz
        k = cdm * sqrt(ax * ax + ay * ay + az * az)
        dvx2 = tm2 * (q12 * q32 + q02 * q22) + k * ax
        dvy2 = tm2 * (q22 * q32 - q02 * q12) + k * ay
        dvz2 = tm * (q02 * q02 - q12 * q12 - q22 * q22 + q32 * q32) - g + k * az
        dpx2, dpy2, dpz2 = vx2, vy2, vz2
        if ground and pz2 <= 0.0 and dvz2 <= 0.0:
            dpx2 = dpy2 = dpz2 = dvx2 = dvy2 = dvz2 = 0.0
        dq02 = 0.5 * (-q12 * wx2 - q22 * wy2 - q32 * wz2)
        dq12 = 0.5 * (q02 * wx2 - q32 * wy2 + q22 * wz2)
        dq22 = 0.5 * (q32 * wx2 + q02 * wy2 - q12 * wz2)
        dq32 = 0.5 * (-q22 * wx2 + q12 * wy2 + q02 * wz2)
        dwx2 = (tx - (wy2 * J2 * wz2 - wz2 * J1 * wy2)) * iJ0
        dwy2 = (ty - (wz2 * J0 * wx2 - wx2 * J2 * wz2)) * iJ1
        dwz2 = (tz - (wx2 * J1 * wy2 - wy2 * J0 * wx2)) * iJ2
        pz3 = pz + h * dpz2
        vx3 = vx + h * dvx2
        vy3 = vy + h * dvy2
        vz3 = vz + h * dvz2
        q03 = q0 + h * dq02
        q13 = q1 + h * dq12
        q23 = q2 + h * dq22
        q33 = q3 + h * dq32
        wx3 = wx + h * dwx2
        wy3 = wy + h * dwy2
        wz3 = wz + h * dwz2
        # stage 3
        ax, ay, az = vx3 - wnx, vy3 - wny, vz3 - wnz
        k = cdm * sqrt(ax * ax + ay * ay + az * az)
        dvx3 = tm2 * (q13 * q33 + q03 * q23) + k * ax
        dvy3 = tm2 * (q23 * q33 - q03 * q13) + k * ay
        dvz3 = tm * (q03 * q03 - q13 * q13 - q23 * q23 + q33 * q33) - g + k * az
        dpx3, dpy3, dpz3 = vx3, vy3, vz3
        if ground and pz3 <= 0.0 and dvz3 <= 0.0:
            dpx3 = dpy3 = dpz3 = dvx3 = dvy3 = dvz3 = 0.0
        dq03 = 0.5 * (-q13 * wx3 - q23 * wy3 - q33 * wz3)
        dq13 = 0.5 * (q03 * wx3 - q33 * wy3 + q23 * wz3)
        dq23 = 0.5 * (q33 * wx3 + q03 * wy3 - q13 * wz3)
        dq33 = 0.5 * (-q23 * wx3 + q13 * wy3 + q03 * wz3)
        dwx3 = (tx - (wy3 * J2 * wz3 - wz3 * J1 * wy3)) * iJ0
        dwy3 = (ty - (wz3 * J0 * wx3 - wx3 * J2 * wz3)) * iJ1
        dwz3 = (tz - (wx3 * J1 * wy3 - wy3 * J0 * wx3)) * iJ2
        pz4 = pz + dt * dpz3
        vx4 = vx + dt * dvx3
        vy4 = vy + dt * dvy3
        vz4 = vz + dt * dvz3
        q04 = q0 + dt * dq03
        q14 = q1 + dt * dq13
        q24 = q2 + dt * dq23
        q34 = q3 + dt * dq33
        wx4 = wx + dt * dwx3
        wy4 = wy + dt * dwy3
        wz4 = wz + dt * dwz3
        # stage 4
        ax, ay, az = vx4 - wnx, vy4 - wny, vz4 - wnz
        k = cdm * sqrt(ax * ax + ay * ay + az * az)
        dvx4 = tm2 * (q14 * q34 + q04 * q24) + k * ax
        dvy4 = tm2 * (q24 * q34 - q04 * q14) + k * ay
        dvz4 = tm * (q04 * q04 - q14 * q14 - q24 * q24 + q34 * q34) - g + k * az
        dpx4, dpy4, dpz4 = vx4, vy4, vz4
        if ground and pz4 <= 0.0 and dvz4 <= 0.0:
            dpx4 = dpy4 = dpz4 = dvx4 = dvy4 = dvz4 = 0.0
        dq04 = 0.5 * (-q14 * wx4 - q24 * wy4 - q34 * wz4)
        dq14 = 0.5 * (q04 * wx4 - q34 * wy4 + q24 * wz4)
        dq24 = 0.5 * (q34 * wx4 + q04 * wy4 - q14 * wz4)
        dq34 = 0.5 * (-q24 * wx4 + q14 * wy4 + q04 * wz4)
        dwx4 = (tx - (wy4 * J2 * wz4 - wz4 * J1 * wy4)) * iJ0
        dwy4 = (ty - (wz4 * J0 * wx4 - wx4 * J2 * wz4)) * iJ1
        dwz4 = (tz - (wx4 * J1 * wy4 - wy4 * J0 * wx4)) * iJ2
        s6 = dt / 6.0
        return [px + s6 * (dpx1 + 2.0 * (dpx2 + dpx3) + dpx4),
                py + s6 * (dpy1 + 2.0 * (dpy2 + dpy3) + dpy4),
                pz + s6 * (dpz1 + 2.0 * (dpz2 + dpz3) + dpz4),
                vx + s6 * (dvx1 + 2.0 * (dvx2 + dvx3) + dvx4),
                vy + s6 * (dvy1 + 2.0 * (dvy2 + dvy3) + dvy4),
                vz + s6 * (dvz1 + 2.0 * (dvz2 + dvz3) + dvz4),
                q0 + s6 * (dq01 + 2.0 * (dq02 + dq03) + dq04),
                q1 + s6 * (dq11 + 2.0 * (dq12 + dq13) + dq14),
                q2 + s6 * (dq21 + 2.0 * (dq22 + dq23) + dq24),
                q3 + s6 * (dq31 + 2.0 * (dq32 + dq33) + dq34),
                wx + s6 * (dwx1 + 2.0 * (dwx2 + dwx3) + dwx4),
                wy + s6 * (dwy1 + 2.0 * (dwy2 + dwy3) + dwy4),
                wz + s6 * (dwz1 + 2.0 * (dwz2 + dwz3) + dwz4)]
