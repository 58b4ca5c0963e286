# SPDX-License-Identifier: Apache-2.0
"""The flight envelope: when a run ends early, beyond the crashes the plant detects in its own step.

ONE implementation for every loop (vtolft_ros.core.simulation, vtolft_ros.core.batch, the
plant_simulator node, the benchmarks). The plant itself ends a run at the step where it happens on
a ground impact faster than ``plant.crash_speed`` or a non-finite state (vtolft_ros.core.plant).
Beyond that, at EVERY position tick (every ``plant.rate_hz`` / ``position.rate_hz`` plant steps:
:func:`vtolft_ros.core.loop_schedule.loop_divisors`), the state at that tick is checked against the reference
the position controller uses at that tick:

- diverged: |p - p0| > :data:`DIVERGENCE_M`;
- flipped: airborne with tilt > 90 deg (body z below the horizon, R33 = q0^2 - q1^2 - q2^2 + q3^2 < 0);
- unplanned touchdown: back on the ground after having been airborne while the reference is above
  :data:`TOUCHDOWN_REF_Z`.

A violation ends the run AT that tick (crash time = the tick's time; the tick's samples and every
later one are not part of the run), so a crash is reported within one position period of the event.
"""

from __future__ import annotations

DIVERGENCE_M = 50.0       #: |p - p0| beyond which a run is ended as diverged (m)
TOUCHDOWN_REF_Z = 0.3     #: back on the ground while the reference is above this height (m) = crash

#: crash codes (the batch stores them per row; 0 = flying)
OK, GROUND_IMPACT, NON_FINITE, DIVERGED, FLIPPED, TOUCHDOWN = 0, 1, 2, 3, 4, 5
CODE_NAMES = {GROUND_IMPACT: "ground impact", NON_FINITE: "non-finite state", DIVERGED: "diverged",
              FLIPPED: "flipped", TOUCHDOWN: "unplanned touchdown"}


def envelope_code(p, p0, q, airborne, ever_airborne):
    """Crash code (:data:`OK`, :data:`DIVERGED`, :data:`FLIPPED`, :data:`TOUCHDOWN`) of each vehicle.

    ``p``, ``p0``: position and reference position (m, world), 3 floats each or arrays (3, N); ``q``:
    attitude quaternion, scalar first, 4 floats or (4, N); ``airborne``, ``ever_airborne``: the plant's
    ground-contact flags, bools or bool arrays (N,). Returns an int (scalar inputs) or an int array (N,).
    Earlier conditions take precedence. Written with arithmetic and ``&``/``^`` only, so the same
    expression serves plain floats (fast, for the scalar loops) and numpy arrays (the batch).
    """
    dx, dy, dz = p[0] - p0[0], p[1] - p0[1], p[2] - p0[2]
    diverged = (dx * dx + dy * dy + dz * dz <= DIVERGENCE_M * DIVERGENCE_M) ^ True      # NaN counts as diverged
    r33 = q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3]                          # cos(tilt)
    flipped = airborne & (r33 < 0.0)
    touchdown = ever_airborne & (airborne ^ True) & (p0[2] > TOUCHDOWN_REF_Z)
    stay = diverged ^ True
    return DIVERGED * diverged + stay * (FLIPPED * flipped + (flipped ^ True) * (TOUCHDOWN * touchdown))


def reason(code: int, p0=None) -> str | None:
    """The end reason of a crash code (None for :data:`OK`), as the loops report it."""
    code = int(code)
    if code == OK:
        return None
    if code == DIVERGED:
        return f"diverged: |p - p0| > {DIVERGENCE_M:g} m"
    if code == FLIPPED:
        return "flipped: tilt > 90 deg"
    if code == TOUCHDOWN:
        z = f" at z = {float(p0[2]):.2f} m" if p0 is not None else f" above {TOUCHDOWN_REF_Z:g} m"
        return f"unplanned touchdown: on the ground while the reference is{z}"
    return CODE_NAMES.get(code, f"crash code {code}")


def check_envelope(plant, p0) -> str | None:
    """The envelope check of one :class:`vtolft_ros.core.plant.Plant` against the reference position ``p0``
    (m, world) in use: the reason to end the run now, or None."""
    s = plant.state
    return reason(envelope_code(s[0:3], p0, s[6:10], plant.airborne, plant.ever_airborne), p0)
