# SPDX-License-Identifier: Apache-2.0
"""Offboard-loss failsafe of the attitude controller (pure Python, no rclpy; not the paper's law).

PX4 anchor: when offboard setpoints stop for ``COM_OF_LOSS_T`` (default 1 s) PX4 switches to a
failsafe; without a position estimate its choice is *Descend*: level attitude, thrust for a slow
descent (``MPC_LAND_SPEED``, 0.7 m/s). Here: after ``setpoint_timeout`` without a fresh setpoint
the attitude controller commands level attitude (q_c = identity, through the same attitude law, so
its estimator still compensates rotor faults, passively) and the collective thrust

    T0 = m (g + k_v (v_z* - v_z)),  clipped to [0, 4 f_max],

with v_z* = 0 for ``hold`` seconds (hover thrust, vertical speed damped) and then
v_z* = -``descent_rate`` (controlled descent). Once on the ground (z <= 0.02 m during the descent)
the thrust is cut (PX4 disarms after landing). Nothing here reads the fault vector.
"""

from __future__ import annotations

LEVEL = (1.0, 0.0, 0.0, 0.0)
K_V = 2.0            # 1/s, vertical speed gain
LANDED_Z = 0.02      # m


def failsafe_phase(elapsed: float, hold: float, z: float) -> str:
    """'hold' (level, hover), 'descend' or 'landed' for ``elapsed`` s in failsafe at height ``z``."""
    if elapsed < hold:
        return "hold"
    return "landed" if z <= LANDED_Z else "descend"


def failsafe_thrust(phase: str, mass: float, g: float, vz: float, descent_rate: float, t_max: float) -> float:
    """Collective thrust (N) of the failsafe phase; ``vz`` is the world vertical speed (m/s)."""
    if phase == "landed":
        return 0.0
    target = 0.0 if phase == "hold" else -descent_rate
    t = mass * (g + K_V * (target - vz))
    if not t > 0.0:      # also catches NaN
        return 0.0
    return t_max if t > t_max else t


def hover_rotor_thrusts(mass: float, g: float, f_max: float):
    """Equal rotor thrusts for hover (N), the output used if the attitude law itself fails."""
    f = mass * g / 4.0
    f = f_max if f > f_max else f
    return (f, f, f, f)
