# SPDX-License-Identifier: Apache-2.0
"""Topic names, message types, units and frames of the closed loop (no ROS imports).

All names are relative to the vehicle namespace (default ``/vtol``), so they remap with it.
Frames: ``world`` is ENU (REP 103/105), ``base_link`` is body FLU. Rotor order follows Remark 1
of the paper.

The README's topic table is generated from / checked against this list.
"""

from contextlib import suppress
from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    name: str        #: relative name (no leading slash) or absolute ("/clock")
    type: str        #: ROS type, e.g. "nav_msgs/msg/Odometry"
    publisher: str   #: node that publishes it ("orchestrator/user" for inputs)
    rate: str        #: nominal rate
    description: str  #: content, units, frame
    #: on-change state published latched (reliable, transient local, keep last 1): a late subscriber
    #: (``ros2 topic echo``, Foxglove, a second recorder) gets the value in force at once
    latched: bool = False


ODOMETRY = Topic("odometry", "nav_msgs/msg/Odometry", "plant_simulator", "280 Hz (every 120 Hz and 200 Hz tick)",
                 "the state the controllers use: pose of base_link in world (m, quaternion); twist in base_link "
                 "(m/s, rad/s), REP 105; with `sensors` on, the measurement (noise, latency, sample-and-hold; "
                 "stamped with the tick it is delivered at), else the true state")
GROUND_TRUTH = Topic("ground_truth/odometry", "nav_msgs/msg/Odometry", "plant_simulator",
                     "280 Hz, with `sensors` on", "the true state (as odometry) when odometry carries a measurement; "
                     "the metrics and the analysis use it")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", "plant_simulator",
              "lockstep: `clock_rate` (40 Hz), at input barriers and at the end; realtime: with odometry", "sim time")
ATTITUDE_SETPOINT = Topic("attitude_setpoint", "geometry_msgs/msg/QuaternionStamped", "position_controller", "120 Hz",
                          "commanded attitude q_c (eq. 17), world <- base_link, zero yaw")
THRUST_SETPOINT = Topic("thrust_setpoint", "geometry_msgs/msg/Vector3Stamped", "position_controller", "120 Hz",
                        "collective thrust T0 = m ‖u0‖ (eq. 15) as [0, 0, T0] N in base_link; same stamp as attitude_setpoint")
REFERENCE_USED = Topic("reference", "trajectory_msgs/msg/MultiDOFJointTrajectory", "position_controller", "120 Hz",
                       "reference used: one point, p0 (m), p0' (m/s), p0'' (m/s^2) in world")
REFERENCE_IN = Topic("reference_in", "trajectory_msgs/msg/MultiDOFJointTrajectory", "user", "any",
                     "external reference (first point: transform, velocity, acceleration), overrides the built-in trajectory")
POSITION_ESTIMATE = Topic("position_controller/estimate", "geometry_msgs/msg/Vector3Stamped", "position_controller", "120 Hz",
                          "dynamics estimate u_u^ (eq. 12), m/s^2, world")
ATTITUDE_ESTIMATE = Topic("attitude_controller/estimate", "geometry_msgs/msg/Vector3Stamped", "attitude_controller", "200 Hz",
                          "dynamics estimate tau_u^ (eq. 25), N m, base_link")
Q_C_FILTERED = Topic("attitude_controller/q_c_filtered", "geometry_msgs/msg/QuaternionStamped", "attitude_controller",
                     "200 Hz", "command filter output q_c used in the attitude error (20), world <- base_link")
ROTOR_COMMAND = Topic("rotor_thrust_cmd", "sensor_msgs/msg/JointState", "attitude_controller", "200 Hz",
                      "per-rotor thrust command after mixer saturation: effort[i] in N, names rotor_1..rotor_4")
ROTOR_THRUST = Topic("rotor_thrust", "sensor_msgs/msg/JointState", "plant_simulator", "200 Hz",
                     "actual rotor thrust f_i = (1 - v_i) sat(f_cmd_i): effort[i] in N")
DISTURBANCE_FORCE = Topic("disturbance/force", "geometry_msgs/msg/Vector3Stamped", "plant_simulator", "200 Hz",
                          "true lumped force disturbance d_t/m - T_f R e3/m, m/s^2, world")
DISTURBANCE_TORQUE = Topic("disturbance/torque", "geometry_msgs/msg/Vector3Stamped", "plant_simulator", "200 Hz",
                           "true lumped torque disturbance d_tau - tau_f, N m, base_link")
FAULT_IN = Topic("fault", "std_msgs/msg/Float64MultiArray", "orchestrator/user", "any",
                 "loss of effectiveness v_i in [0, 1) for the 4 rotors; effective at the next plant step")
WIND_IN = Topic("wind", "geometry_msgs/msg/Vector3Stamped", "orchestrator/user", "any",
                "mean wind velocity, m/s, world; effective at the next plant step")
FAULT_ACTIVE = Topic("fault_active", "sensor_msgs/msg/JointState", "plant_simulator", "on change",
                     "fault vector in force: position[i] = v_i", latched=True)
WIND_ACTIVE = Topic("wind_active", "geometry_msgs/msg/Vector3Stamped", "plant_simulator", "120 Hz",
                    "total wind (mean + turbulence + gusts) acting on the vehicle, m/s, world")
FAULT_ESTIMATE = Topic("fault_estimate", "sensor_msgs/msg/JointState", "fault_estimator", "`diagnosis.publish_rate_hz` (50 Hz)",
                       "fault diagnosis from the estimators: position[i] = estimated v_i in [0, 1), effort[i] = its "
                       "confidence 0..1; onsets and clearances on `/diagnostics`; no controller reads it")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "all nodes", "1 Hz sim",
                    "status, input rejection counters, controller step compute time; fault_estimator: detection events")

ALL_TOPICS = (ODOMETRY, GROUND_TRUTH, CLOCK, ATTITUDE_SETPOINT, THRUST_SETPOINT, REFERENCE_USED, REFERENCE_IN, POSITION_ESTIMATE,
              ATTITUDE_ESTIMATE, Q_C_FILTERED, ROTOR_COMMAND, ROTOR_THRUST, DISTURBANCE_FORCE, DISTURBANCE_TORQUE, FAULT_IN, WIND_IN,
              FAULT_ACTIVE, WIND_ACTIVE, FAULT_ESTIMATE, DIAGNOSTICS)

#: the run status of the processes (latched: reliable, transient local, keep last 1), what an
#: orchestrator (``vtolft run``, the bench, a launch file's event handler, a script) waits for instead of
#: reading logs. ``diagnostic_msgs/msg/DiagnosticStatus``: ``message`` the state in words, ``values``
#: the fields of :data:`STATUS_FIELDS` (key ``state`` first; nested counters as ``superseded.<topic>``).
#: Not recorded by ``vtolft run`` (the run's end is in ``vtolft_run.json`` beside the bag).
RECORDER_STATUS = Topic("recorder/status", "diagnostic_msgs/msg/DiagnosticStatus", "recorder",
                        "once, when every subscription exists",
                        "state `ready` (values: topics, output): from then on every message of the recorded "
                        "topics is taken; not recorded", latched=True)
PLANT_STATUS = Topic("plant_simulator/status", "diagnostic_msgs/msg/DiagnosticStatus", "plant_simulator",
                     "on change: `waiting`, `running`, `ended`",
                     "the run's state; at the end (values): end_reason, t (s of sim time reached), crashed, "
                     "exit_code, loop_wall_s (wall s of the loop proper), cannot_keep_up, superseded.<topic>, "
                     "flood_periods.<topic>; not recorded", latched=True)
STATUS_TOPICS = (RECORDER_STATUS, PLANT_STATUS)

#: the status states
READY, WAITING, RUNNING, ENDED = "ready", "waiting", "running", "ended"

#: typed fields of a status message (any other key is text; ``superseded.*`` and ``flood_periods.*`` are counts)
STATUS_FIELDS = {"state": str, "end_reason": str, "t": float, "crashed": str, "exit_code": int,
                 "loop_wall_s": float, "cannot_keep_up": bool, "topics": int, "output": str}
_COUNT_PREFIXES = ("superseded.", "flood_periods.")

DEFAULT_NAMESPACE = "/vtol"


def status_values(report: dict) -> list:
    """A status report (flat fields, ``None`` for "none", nested ``{name: count}`` dicts) as the
    ``(key, value)`` text pairs of a DiagnosticStatus: floats exact (``repr``), booleans ``true``/``false``,
    None as the empty string, dict ``d`` under key ``k`` as ``k.<name>`` pairs."""
    out = []
    for k, v in report.items():
        if isinstance(v, dict):
            out.extend((f"{k}.{n}", str(int(c))) for n, c in sorted(v.items()))
        elif v is None:
            out.append((k, ""))
        elif isinstance(v, bool):
            out.append((k, "true" if v else "false"))
        elif isinstance(v, float):
            out.append((k, repr(v)))
        else:
            out.append((k, str(v)))
    return out


def parse_status(pairs) -> dict:
    """The inverse of :func:`status_values` for the typed :data:`STATUS_FIELDS` (a value that does not
    parse is kept as text; an empty one is None)."""
    out: dict = {}
    for k, v in pairs:
        prefix = next((p for p in _COUNT_PREFIXES if k.startswith(p)), None)
        if prefix is not None:
            with suppress(ValueError):
                out.setdefault(prefix[:-1], {})[k[len(prefix):]] = int(v)
            continue
        ty = STATUS_FIELDS.get(k, str)
        if v == "" and (ty is not str or k == "crashed"):
            out[k] = None
        elif ty is bool:
            out[k] = v == "true"
        else:
            out[k] = v
            if ty in (int, float):
                with suppress(ValueError):
                    out[k] = ty(v)
    return out


def resolve(topic: Topic, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Absolute name of ``topic`` under ``namespace``."""
    return topic.name if topic.name.startswith("/") else namespace.rstrip("/") + "/" + topic.name


def is_latched(name: str, namespace: str = DEFAULT_NAMESPACE) -> bool:
    """True if the absolute topic ``name`` is a latched contract topic (under ``namespace`` or any other)."""
    return any(t.latched and (name == resolve(t, namespace) or (not t.name.startswith("/") and name.endswith("/" + t.name)))
               for t in (*ALL_TOPICS, *STATUS_TOPICS))


def markdown_table(namespace: str = DEFAULT_NAMESPACE) -> str:
    """The README's topic table (a test keeps the README in sync with this list)."""
    rows = ["| topic | type | publisher | rate | content, units, frame |", "|---|---|---|---|---|"]
    for t in (*ALL_TOPICS, *STATUS_TOPICS):
        rate = f"{t.rate}; **latched**" if t.latched else t.rate
        rows.append(f"| `{resolve(t, namespace)}` | `{t.type}` | {t.publisher} | {rate} | {t.description} |")
    return "\n".join(rows)
