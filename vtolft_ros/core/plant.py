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
        self.motor = (0.0, 0.0, 0.0, 0.0)   # thrust after saturation and lag, before faults
        self.thrust_actual = (0.0, 0.0, 0.0, 0.0)
        self.airborne = state[2] > 0.05
        self.crashed = None   # reason string once crashed
        self._dist_inputs = None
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
        if self.ground and n[2] <= 0.0:
            if self.airborne and n[5] < -self.crash_speed and self.crashed is None:
                self.crashed = f"ground impact at {-n[5]:.2f} m/s"
            n[2] = 0.0
            n[3] = n[4] = n[5] = 0.0
            self.airborne = False
        elif n[2] > 0.05:
            self.airborne = True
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
        """One classical RK4 step of eqs. (1)-(4), inputs held; written out in scalars for speed."""
        m, J0, J1, J2, g, cd = self.m, self.J[0], self.J[1], self.J[2], self.g, self.cd
        dt = self.dt
        wnx, wny, wnz = wind
        tx, ty, tz = tau
        tm = T / m
        ground = self.ground
        px, py, pz, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = x
        # accumulated weighted slopes
        apx = apy = apz = avx = avy = avz = aq0 = aq1 = aq2 = aq3 = awx = awy = awz = 0.0
        # stage state
        spz, svx, svy, svz = pz, vx, vy, vz
        s0, s1, s2, s3, swx, swy, swz = q0, q1, q2, q3, wx, wy, wz
        for c_next, weight in ((0.5 * dt, 1.0), (0.5 * dt, 2.0), (dt, 2.0), (0.0, 1.0)):
            ax, ay, az = svx - wnx, svy - wny, svz - wnz
            k = -cd * sqrt(ax * ax + ay * ay + az * az) / m
            dvx = tm * 2.0 * (s1 * s3 + s0 * s2) + k * ax
            dvy = tm * 2.0 * (s2 * s3 - s0 * s1) + k * ay
            dvz = tm * (s0 * s0 - s1 * s1 - s2 * s2 + s3 * s3) - g + k * az
            dpx, dpy, dpz = svx, svy, svz
            if ground and spz <= 0.0 and dvz <= 0.0:
                # resting on the ground: the normal force and friction cancel the net force
                dpx = dpy = dpz = dvx = dvy = dvz = 0.0
            dq0 = 0.5 * (-s1 * swx - s2 * swy - s3 * swz)
            dq1 = 0.5 * (s0 * swx - s3 * swy + s2 * swz)
            dq2 = 0.5 * (s3 * swx + s0 * swy - s1 * swz)
            dq3 = 0.5 * (-s2 * swx + s1 * swy + s0 * swz)
            jx, jy, jz = J0 * swx, J1 * swy, J2 * swz
            dwx = (tx - (swy * jz - swz * jy)) / J0
            dwy = (ty - (swz * jx - swx * jz)) / J1
            dwz = (tz - (swx * jy - swy * jx)) / J2
            apx += weight * dpx
            apy += weight * dpy
            apz += weight * dpz
            avx += weight * dvx
            avy += weight * dvy
            avz += weight * dvz
            aq0 += weight * dq0
            aq1 += weight * dq1
            aq2 += weight * dq2
            aq3 += weight * dq3
            awx += weight * dwx
            awy += weight * dwy
            awz += weight * dwz
            if c_next:
                spz = pz + c_next * dpz
                svx, svy, svz = vx + c_next * dvx, vy + c_next * dvy, vz + c_next * dvz
                s0, s1, s2, s3 = q0 + c_next * dq0, q1 + c_next * dq1, q2 + c_next * dq2, q3 + c_next * dq3
                swx, swy, swz = wx + c_next * dwx, wy + c_next * dwy, wz + c_next * dwz
        h = dt / 6.0
        return [px + h * apx, py + h * apy, pz + h * apz, vx + h * avx, vy + h * avy, vz + h * avz,
                q0 + h * aq0, q1 + h * aq1, q2 + h * aq2, q3 + h * aq3, wx + h * awx, wy + h * awy, wz + h * awz]

    def _deriv(self, x, T, tau, wind):
        """Right-hand side of eqs. (1)-(4) (reference form; :meth:`_rk4` inlines it)."""
        m, J = self.m, self.J
        vx, vy, vz = x[3], x[4], x[5]
        q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
        wx, wy, wz = x[10], x[11], x[12]
        ax, ay, az = vx - wind[0], vy - wind[1], vz - wind[2]
        k = -self.cd * sqrt(ax * ax + ay * ay + az * az) / m
        tm = T / m
        # (2): v' = -g e3 + T/m R e3 + d_t/m
        dvx = tm * 2.0 * (q1 * q3 + q0 * q2) + k * ax
        dvy = tm * 2.0 * (q2 * q3 - q0 * q1) + k * ay
        dvz = tm * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) - self.g + k * az
        if self.ground and x[2] <= 0.0 and dvz <= 0.0:
            # resting on the ground: the normal force and friction cancel the net force
            vx = vy = vz = dvx = dvy = dvz = 0.0
        # (3): q' = P(q) w
        dq0 = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
        dq1 = 0.5 * (q0 * wx - q3 * wy + q2 * wz)
        dq2 = 0.5 * (q3 * wx + q0 * wy - q1 * wz)
        dq3 = 0.5 * (-q2 * wx + q1 * wy + q0 * wz)
        # (4): J w' = -w x Jw + tau + d_tau
        jx, jy, jz = J[0] * wx, J[1] * wy, J[2] * wz
        dwx = (tau[0] - (wy * jz - wz * jy)) / J[0]
        dwy = (tau[1] - (wz * jx - wx * jz)) / J[1]
        dwz = (tau[2] - (wx * jy - wy * jx)) / J[2]
        return (vx, vy, vz, dvx, dvy, dvz, dq0, dq1, dq2, dq3, dwx, dwy, dwz)
