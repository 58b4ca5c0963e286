# SPDX-License-Identifier: Apache-2.0
"""plant_simulator node: the 6-DOF plant (eqs. 1-6) with faults and wind; owns sim time (/clock).

Subscribes: ``rotor_thrust_cmd`` (JointState effort, N), ``fault`` (Float64MultiArray, 4 values
v_i in [0, 1)), ``wind`` (Vector3Stamped, mean wind m/s, world). Inputs take effect at the next
plant step. ``reference`` (the reference the position controller used) for the flight-envelope check
(vtolft_ros.core.envelope) at every position tick: the newest one stamped at or before the tick (in
lockstep the tick's own, or the previous position tick's if that message has not been taken yet);
the scenario's trajectory until the first arrives.
Publishes: ``/clock`` (lockstep: at ``clock_rate``, 40 Hz by default as ``ros2 bag play`` does, and at
input barriers and the end; realtime: with every odometry), ``odometry`` (at every position and
attitude tick), ``rotor_thrust`` (actual f_i, at attitude ticks), ``disturbance/force`` and
``disturbance/torque`` (the true lumped disturbances, attitude ticks), ``fault_active`` (on change, latched: transient local),
``wind_active`` (position ticks), ``/diagnostics``.

Measured state (parameter ``sensors``, or the scenario's ``sensors`` section; :mod:`vtolft_ros.core.sensors`):
``odometry`` then carries the measurement (noise, latency, sample-and-hold; stamped with the tick it is
delivered at) and ``ground_truth/odometry`` the true state at the same ticks. Gusts of the scenario are
added to the wind at every step (:mod:`vtolft_ros.core.wind`).

lockstep: the plant advances only after the rotor commands stamped with the current attitude
tick have arrived. Optional input barriers (``input_barriers`` times with cumulative
``input_barrier_counts``) make it hold at scheduled times until the orchestrator's fault/wind
messages for that time have arrived, so scheduled inputs act at exactly the scheduled step.
realtime: paced to the wall clock (``time_scale`` x), holding the latest rotor command.

Its run state is on the latched ``plant_simulator/status`` (``diagnostic_msgs/msg/DiagnosticStatus``,
:data:`vtolft_ros.topics.PLANT_STATUS`): ``waiting`` (for its subscribers), ``running``, and, when the run
ends (duration reached, crash, divergence, stall), ``ended`` with the end report (end_reason, t,
crashed, exit_code, loop_wall_s, ...): what an orchestrator waits for. The same report is logged for
people (one line ``VTOLFT_END {json}`` on stdout); then the node exits (status 0; 4 for a stall).

Inputs are validated (:mod:`vtolft_ros.nodes.guard`; a rejected fault/wind does not count towards the
input barriers). lockstep: a missing rotor command for the current tick stalls the loop until
``stall_timeout``, then the run ends naming it. realtime: without a valid rotor command for
``cmd_timeout`` s the plant holds the last one, then cuts thrust until commands return
(docs/what_happens_when.md).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from contextlib import suppress

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.plant import Plant, initial_state
from ..core.envelope import check_envelope
from ..core.sensors import SensorModel, sensors_from_spec
from ..core.loop_schedule import LoopSchedule, clock_divisor, loop_divisors
from ..core.wind import WindField
from ..errors import ConfigError
from .. import topics as T
from .. import wire as O
from ..wire import CdrError, parse_reference
from . import convert as C
from . import guard as G
from .common import (DRAIN_TIMEOUT_S, LATCHED_QOS, LOOP_QOS, PublishBlocked, StartupError, VtolftNode, latched_publisher,
                     process_alive, recorder_pid, run_node, safe_publisher, steady_timer, subscribe_fast)
from ..core import params as P
from rclpy.serialization import deserialize_message

#: node exit status when the realtime loop falls more than ``max_lag`` behind the wall clock
CANNOT_KEEP_UP = 5


_FAULT_MARK = G.SCHEDULE_MARK.encode()
_WIND_MARK = G.SCHEDULE_WIND_FRAME.encode()


def _marked(topic: str, data: bytes) -> bool:
    """Does the CDR message carry the schedule marker (fault: layout.dim[0].label, wind: frame_id)?
    Little-endian CDR only (what rclpy publishes); anything else counts as unmarked."""
    try:
        if data[1] != 1:
            return False
        if topic == "fault":     # u32 dim count at 4, then dim[0]: u32 label length (incl. NUL) at 8, label at 12
            n = int.from_bytes(data[4:8], "little")
            ln = int.from_bytes(data[8:12], "little")
            return n >= 1 and ln == len(_FAULT_MARK) + 1 and data[12:12 + ln - 1] == _FAULT_MARK
        # wind: stamp at 4..12, frame_id length at 12, frame_id at 16
        ln = int.from_bytes(data[12:16], "little")
        return ln == len(_WIND_MARK) + 1 and data[16:16 + ln - 1] == _WIND_MARK
    except IndexError:
        return False


class PlantSimulatorNode(VtolftNode):
    def __init__(self, **kw):
        super().__init__("plant_simulator", **kw)
        #: runtime options (core.params.PlantOptions: declared read-only, validated against the schema)
        o = self.plant_options = self.declare_options(P.PlantOptions, {"duration": float(self.scenario.duration)})
        self.stall_timeout, self.max_lag, self.cmd_timeout = o.stall_timeout, o.max_lag, o.cmd_timeout
        self.lag = 0.0                 # realtime: wall s behind the wall clock at the last tick
        self.duration = o.duration
        if len(o.input_barriers) != len(o.input_barrier_counts):
            raise StartupError("input_barriers and input_barrier_counts must have the same length")
        self.barriers = [(t, int(c)) for t, c in zip(o.input_barriers, o.input_barrier_counts) if t >= 0.0]
        prm, sc = self.params, self.scenario
        try:
            # (the /clock rate is checked in both modes; realtime publishes /clock with every odometry)
            clock_div = clock_divisor(o.clock_rate, prm.plant.rate_hz, loop_divisors(prm)[0])
            sens = sc.sensors if o.sensors == "" else sensors_from_spec(o.sensors, "parameter sensors")
            self.sensors = SensorModel(sens, prm.plant.rate_hz) if sens is not None else None
        except ConfigError as exc:
            raise StartupError(str(exc)) from None
        self.dt = 1.0 / prm.plant.rate_hz
        x0 = initial_state(sc.initial_position, tuple(math.radians(a) for a in sc.initial_euler_deg))
        self.plant = Plant(prm.vehicle, prm.plant, x0)
        self.wind = WindField(sc.turbulence, self.dt, gusts=sc.gusts)
        #: the tick plan, shared with the in-process loop (vtolft_ros.core.loop_schedule)
        self.schedule = LoopSchedule(prm, sense_div=self.sensors.div if self.sensors is not None else None,
                                     clock_div=clock_div if self.mode == "lockstep" else None)
        self.n_ticks = int(round(self.duration / self.dt)) if self.duration > 0 else None
        self.k = 0
        self.phase = "start"
        self.fault = (0.0, 0.0, 0.0, 0.0)
        self.pending_fault = None
        self.pending_wind = None
        self.inputs_received = 0   # scheduled (marked) fault/wind inputs accepted: what the barriers count
        self.user_inputs = 0       # unmarked fault/wind inputs accepted (applied, never counted for barriers)
        self._latest = {"fault": None, "wind": None}   # unmarked raw message waiting for the next plant step
        self.rotor_cmd = (0.0, 0.0, 0.0, 0.0)
        self.cmd = None            # (stamp_ns, values) latest accepted
        self.cmd_rx_k = 0          # realtime: plant tick at which it arrived
        self.cmd_cut = False       # realtime: thrust cut after cmd_timeout
        self.wind_stamp = -1
        self.f_max = prm.vehicle.rotor_thrust_max
        self.guard = G.InputGuard(self, ("rotor_thrust_cmd", "fault", "wind"))
        self.started = False
        self.loop_wall0 = None      # perf_counter at the start of the loop (for its real-time factor)
        self.finished = False
        self.stopping = False       # set on SIGINT/SIGTERM: the realtime thread ends before the node is destroyed
        self._rt_thread = None
        self.exit_code = 0
        self.fault_published = None
        self._last_progress = (time.monotonic(), 0)
        self.deferred = []
        pub = lambda ty, topic: safe_publisher(self, ty, topic, LOOP_QOS, self.stall_timeout)  # noqa: E731
        self.pub_clock = pub(ClockMsg, "/clock")
        self.pub_odom = pub(Odometry, "odometry")
        #: the true state, when odometry carries a measurement (sensors on)
        self.truth_pub = pub(Odometry, "ground_truth/odometry") if self.sensors is not None else None
        self.pub_thrust = pub(JointState, "rotor_thrust")
        self.pub_df = pub(Vector3Stamped, "disturbance/force")
        self.pub_dt = pub(Vector3Stamped, "disturbance/torque")
        # latched on-change state: a late subscriber gets the fault in force at once
        self.pub_fault = latched_publisher(self, JointState, "fault_active", self.stall_timeout)
        self.pub_wind = pub(Vector3Stamped, "wind_active")
        self.pub_diag = pub(DiagnosticArray, "/diagnostics")
        # the run state, latched (never blocks: keep last 1); the orchestrator waits for "ended"
        self.pub_status = self.create_publisher(DiagnosticStatus, T.PLANT_STATUS.name, LATCHED_QOS)
        self.end_report = None
        self.publish_status(T.WAITING, "waiting for the controllers' (and the recorder's) subscriptions")
        subscribe_fast(self, JointState, "rotor_thrust_cmd", self.on_cmd)
        # user inputs: raw, O(1) callbacks (a flood cannot starve the rotor commands); an unmarked message
        # waits for the next plant step, where only the latest one is decoded and used
        self.create_subscription(Float64MultiArray, "fault", lambda d: self.on_user_raw("fault", d), LOOP_QOS,
                                 raw=True)
        self.create_subscription(Vector3Stamped, "wind", lambda d: self.on_user_raw("wind", d), LOOP_QOS, raw=True)
        self._start_timer = steady_timer(self, 0.05, self.try_start)
        steady_timer(self, 1.0, self.check_stall)
        self._discovered_at = None
        self.traj = sc.trajectory()
        self.ref_used = None       # (stamp_ns, p0) newest reference from the position controller
        self.create_subscription(MultiDOFJointTrajectory, "reference", self.on_reference, LOOP_QOS, raw=True)
        self.get_logger().info(f"plant at {prm.plant.rate_hz:g} Hz, mode {self.mode}, scenario {sc.name}, "
                               f"duration {self.duration:g} s")

    # -- inputs ---------------------------------------------------------------------------------
    def now_ns(self) -> int:
        return int(round(self.k * self.dt * 1e9))

    def on_cmd(self, msg):
        try:
            s = G.check_stamp(msg.header.stamp)
            if self.mode == "lockstep" and s > self.k * self.dt * 1e9 + 1000:
                raise G.Rejected(f"stamp {s * 1e-9:.6f} s is ahead of the plant's sim time {self.k * self.dt:.6f} s "
                                 "(lockstep: a command answers odometry the plant published; is another node "
                                 "publishing odometry or rotor_thrust_cmd?)")
            G.check_not_ahead(s, self.now_ns(), G.FUTURE_TOL_PLANT_S, "the plant's sim time")
            cur = self.cmd
            if cur is not None and s < cur[0]:
                raise G.Rejected(f"stamp {s * 1e-9:.6f} s is older than the command in force ({cur[0] * 1e-9:.6f} s)")
            values = G.check_rotor_cmd(msg.effort, self.f_max)
        except G.Rejected as exc:
            self.guard.reject("rotor_thrust_cmd", str(exc))
            return
        self.cmd = (s, values)
        self.cmd_rx_k = self.k
        if self.mode == "lockstep" and self.phase == "await_cmd":
            self.run_ticks()

    def on_user_raw(self, topic: str, data: bytes):
        """A fault/wind message as CDR bytes: scheduled (marked) ones are used at once (the barriers count
        them); any other replaces the one waiting for the next plant step (the replaced one is counted)."""
        self.guard.arrived(topic)
        if _marked(topic, data):
            if self._latest[topic] is not None:      # older than this one: superseded
                self._latest[topic] = None
                self.guard.supersede(topic)
            self._decode_and_apply(topic, data)
            return
        if self._latest[topic] is not None:
            self.guard.supersede(topic)
        self._latest[topic] = data

    def take_user_inputs(self):
        """At a plant step: decode and apply the latest unmarked fault and wind (bounded work per step)."""
        for topic in ("fault", "wind"):
            data = self._latest[topic]
            if data is not None:
                self._latest[topic] = None
                self._decode_and_apply(topic, data)

    def _decode_and_apply(self, topic, data):
        ty = Float64MultiArray if topic == "fault" else Vector3Stamped
        try:
            msg = deserialize_message(data, ty)
        except Exception as exc:  # undecodable bytes
            self.guard.reject(topic, f"undecodable message ({exc})", "; not counted as a scheduled input")
            return
        (self.on_fault if topic == "fault" else self.on_wind)(msg)

    def on_reference(self, data):
        """The reference the position controller used (serialized): kept for the envelope check."""
        try:
            t_ns, ref = parse_reference(data)
            p0 = tuple(float(x) for x in ref[0])
            if not all(math.isfinite(x) for x in p0):
                raise ValueError("non-finite p0")
        except (CdrError, ValueError, TypeError, IndexError):
            return      # the position controller's own guard rejects bad references; keep the last good one
        cur = self.ref_used
        if cur is None or t_ns >= cur[0]:
            self.ref_used = (t_ns, p0)

    def envelope_reference(self, k):
        """p0 for the envelope check at tick k: the newest reference used at or before the tick, else the scenario's."""
        cur = self.ref_used
        t_ns = int(round(k * 1e9 * self.dt))
        return cur[1] if cur is not None and cur[0] <= t_ns + 1000 else self.traj(k * self.dt)[0]

    def on_fault(self, msg):
        dim = msg.layout.dim
        marked = bool(dim) and dim[0].label == G.SCHEDULE_MARK
        try:
            self.pending_fault = G.check_fault(msg.data)
        except G.Rejected as exc:
            self.guard.reject("fault", str(exc), "; not counted as a scheduled input")
            return
        self._accepted(marked)

    def on_wind(self, msg):
        marked = msg.header.frame_id == G.SCHEDULE_WIND_FRAME
        try:
            s = G.check_stamp(msg.header.stamp)
            G.check_not_ahead(s, self.now_ns(), G.FUTURE_TOL_PLANT_S, "the plant's sim time")
            if s < self.wind_stamp:
                raise G.Rejected(f"stamp {s * 1e-9:.6f} s is older than the wind in force ({self.wind_stamp * 1e-9:.6f} s)")
            self.pending_wind = G.check_wind(msg)
        except G.Rejected as exc:
            self.guard.reject("wind", str(exc), "; not counted as a scheduled input")
            return
        self.wind_stamp = s
        self._accepted(marked)

    def _accepted(self, marked: bool):
        if not marked:
            self.user_inputs += 1
            return
        self.inputs_received += 1
        if self.mode == "lockstep" and self.phase == "barrier":
            self.run_ticks()

    # -- start / stall --------------------------------------------------------------------------
    def try_start(self):
        if self.started or self.finished:
            return
        # both modes: start once the controllers (and the recorder) hear every output
        extra = 1 if self.options.recorder_present else 0
        ready = (self.pub_odom.get_subscription_count() >= self.plant_options.wait_subscribers
                 and self.count_publishers(self.resolve_topic_name("rotor_thrust_cmd")) >= 1
                 and all(p.get_subscription_count() >= extra for p in (
                     self.pub_clock, self.pub_thrust, self.pub_df, self.pub_dt, self.pub_fault, self.pub_wind,
                     self.pub_diag) + ((self.truth_pub,) if self.truth_pub is not None else ())))
        if not ready:
            return
        if self._discovered_at is None:
            self._discovered_at = time.monotonic()
        if time.monotonic() - self._discovered_at < self.plant_options.start_delay:
            return
        self.started = True
        self.loop_wall0 = time.perf_counter()
        self._start_timer.cancel()
        self._last_progress = (time.monotonic(), 0)
        self.get_logger().info("starting")
        self.publish_status(T.RUNNING, f"running: {self.mode}, duration {self.duration:g} s")
        if self.mode == "lockstep":
            self.run_ticks()
        else:
            self._rt_thread = threading.Thread(target=self.realtime_loop, name="realtime_loop", daemon=True)
            self._rt_thread.start()

    def check_stall(self):
        if not self.started or self.finished or self.mode != "lockstep":
            return
        now = time.monotonic()
        t_last, k_last = self._last_progress
        if self.k != k_last:
            self._last_progress = (now, self.k)
        elif now - t_last > self.stall_timeout:
            self.end(f"stalled: no progress for {self.stall_timeout:g} s at t = {self.k * self.dt:.4f} s, "
                     f"waiting for {self.missing_input()}", code=4)

    def missing_input(self) -> str:
        """What the lockstep loop is waiting for, for the stall message."""
        t = self.k * self.dt
        if self.phase == "await_cmd":
            cmd = self.cmd
            last = f"last accepted stamped {cmd[0] * 1e-9:.4f} s" if cmd is not None else "none accepted yet"
            rej = self.guard.total.get("rotor_thrust_cmd", 0)
            rej_s = (f"; {rej} rejected, last: {self.guard.last_reason['rotor_thrust_cmd']}" if rej else "")
            return (f"rotor_thrust_cmd stamped {t:.4f} s from attitude_controller ({last}{rej_s}); it computes on "
                    "odometry and the position controller's setpoints: is it running, or did a controller reject "
                    "its input? (see its log and /diagnostics)")
        if self.phase == "barrier":
            need = self.barriers[0][1] if self.barriers else self.inputs_received
            return (f"the scheduled fault/wind inputs for t = {self.barriers[0][0] if self.barriers else t:g} s on "
                    f"fault and wind ({self.inputs_received} of {need} scheduled inputs received; is the orchestrator "
                    "running?)")
        return self.phase

    # -- the tick machine -----------------------------------------------------------------------
    def run_ticks(self):
        """Advance ticks until the plant must wait (lockstep) or the run ends (a stalled subscriber ends it)."""
        plant = self.plant
        try:
            while not self.finished:
                k = self.k
                t_ns = int(round(k * 1e9 * self.dt))
                if self.phase in ("start", "barrier"):
                    if self.n_ticks is not None and k >= self.n_ticks:
                        self.end("completed")
                        return
                    if self.barriers and k * self.dt >= self.barriers[0][0] - 1e-9:
                        if self.inputs_received < self.barriers[0][1]:
                            if self.phase != "barrier":
                                self.phase = "barrier"
                                self.pub_clock.publish(O.clock(t_ns))
                            return
                        self.barriers.pop(0)
                        continue
                    self.phase = "start"
                    due = self.begin_tick(k, t_ns)
                    self.phase = "await_cmd" if due.attitude else "step"   # lockstep: the attitude tick waits here
                if self.phase == "await_cmd":
                    cmd = self.cmd
                    if cmd is None or abs(cmd[0] - t_ns) > 1000:
                        return
                    self.rotor_cmd = cmd[1]
                    self.phase = "step"
                if self.phase == "step":
                    self.step_tick(k, t_ns)
                    self.phase = "start"
                    if plant.crashed is not None:
                        self.end("crashed: " + plant.crashed)
                        return
        except PublishBlocked as exc:
            self.end(f"stalled: {exc}", code=4)

    def begin_tick(self, k, t_ns):
        """Phases ``events``, ``sense`` and ``control`` of tick k (vtolft_ros.core.loop_schedule): inputs take
        effect, the sensor samples, the controllers' input goes out (odometry). Returns what is due at k."""
        self.take_user_inputs()
        if self.pending_fault is not None:
            self.fault, self.pending_fault = self.pending_fault, None
        if self.pending_wind is not None:
            self.wind.set_mean(self.pending_wind)
            self.pending_wind = None
        due = self.schedule.due(k)
        sens = self.sensors
        if due.sense:
            sens.record(k, self.plant.state)
        if due.control:
            # the controllers' input first (the critical path), then what only the bag needs
            if due.clock:
                self.pub_clock.publish(O.clock(t_ns))
            if sens is None:
                self.pub_odom.publish(O.odometry(t_ns, self.plant.state))
            else:
                # stamped with this tick (the controllers' lockstep key); the sample it holds was
                # taken at tick floor((k - D) / S) S (S plant steps per sample, D latency steps)
                self.pub_odom.publish(O.odometry(t_ns, sens.measured(k)[1]))
                self.deferred.append((self.truth_pub, O.odometry(t_ns, self.plant.state)))
        self.flush_outputs()
        if self.fault != self.fault_published:
            self.pub_fault.publish(O.joint_state(t_ns, position=self.fault))
            self.fault_published = self.fault
        return due

    def step_tick(self, k, t_ns):
        """Phase ``plant`` of tick k: one plant step; on a position tick the envelope check first (state at this
        tick, the reference in use): a violation sets plant.crashed and ends the run at this tick (no step, k
        unchanged). Then the tick's recorded outputs (on position / attitude ticks) and the status."""
        plant = self.plant
        due = self.schedule.due(k)
        if due.position and plant.crashed is None:
            reason = check_envelope(plant, self.envelope_reference(k))
            if reason:
                plant.crashed = reason
                return
        w = self.wind.step(k * self.dt)
        plant.step(self.rotor_cmd, self.fault, w)
        out = self.deferred
        if due.attitude:
            out.append((self.pub_thrust, O.joint_state(t_ns, effort=plant.thrust_actual)))
            out.append((self.pub_df, O.vector3_stamped(t_ns, plant.disturbance_force, C.WORLD)))
            out.append((self.pub_dt, O.vector3_stamped(t_ns, plant.disturbance_torque, C.BODY)))
        if due.position:
            out.append((self.pub_wind, O.vector3_stamped(t_ns, w, C.WORLD)))
        if due.status:
            vals = {"t": f"{k * self.dt:.3f}", "inputs_received": self.inputs_received, "user_inputs": self.user_inputs,
                    "thrust_cut": self.cmd_cut}
            level, message = G.OK, "running"
            if self.mode == "realtime":
                vals["behind_wall_s"] = f"{self.lag:.3f}"
                if self.lag > 0.5:
                    level, message = G.WARN, (f"realtime: {self.lag:.2f} s behind the wall clock (time_scale "
                                              f"{self.time_scale:g}): the loop is not keeping up")
            if self.cmd_cut:
                level, message = G.ERROR, f"no valid rotor_thrust_cmd for > {self.cmd_timeout:g} s: thrust cut"
            level, message = self.guard.diag(vals, level, message)
            out.append((self.pub_diag, C.diagnostics(t_ns, "vtolft/plant_simulator", level, message, vals)))
        self.k = k + 1

    def flush_outputs(self):
        """Publish the recorded-only outputs of the previous step(s) (after the next odometry went out)."""
        for pub, msg in self.deferred:
            pub.publish(msg)
        self.deferred.clear()
        self.pub_fault.pump()      # fault changes that waited for a lagging reader (the recorder)

    # -- realtime -------------------------------------------------------------------------------
    def realtime_loop(self):
        # absolute deadlines (a late wake-up never shifts the later ticks); the start-up heap frozen and
        # the cyclic collector run only in a tick's slack (:mod:`.realtime`)
        from .realtime import DeadlineSleeper, SlackCollector, gc_in_slack_enabled, scheduling_from_env
        sleeper = DeadlineSleeper()
        collector = SlackCollector(min_slack_s=0.0005)
        scheduling_from_env()
        if gc_in_slack_enabled():
            collector.start()
        clock = time.monotonic
        t0 = clock()
        period = self.dt / self.time_scale
        try:
            while not self.finished and not self.stopping:
                k = self.k
                if self.n_ticks is not None and k >= self.n_ticks:
                    self.end("completed")
                    return
                target = t0 + k * period
                now = clock()
                delay = target - now
                if delay > 0:
                    self.lag = 0.0
                    sleeper.until(target)
                else:
                    self.lag = -delay
                    if self.lag > self.max_lag and self.lag > 0.5 * (now - t0):
                        # far behind, and at less than half the requested rate: not a hiccup of a loaded
                        # machine (those are caught up), the loop cannot be real time at this time scale
                        self.end(f"cannot keep up: {self.lag:.2f} s behind the wall clock at t = {k * self.dt:.3f} s "
                                 f"with time_scale {self.time_scale:g} (the loop manages "
                                 f"~{k * self.dt / (now - t0):.2f}x real time); lower --time-scale",
                                 code=CANNOT_KEEP_UP)
                        return
                t_ns = int(round(k * 1e9 * self.dt))
                self.begin_tick(k, t_ns)
                self.realtime_command(k)
                self.step_tick(k, t_ns)
                if self.plant.crashed is not None:
                    self.end("crashed: " + self.plant.crashed)
                    return
                collector.in_slack(t0 + (k + 1) * period - clock())
        except PublishBlocked as exc:
            self.end(f"stalled: {exc}", code=4)

    def realtime_command(self, k):
        """Hold the latest valid command for cmd_timeout, then cut thrust until commands return."""
        cmd = self.cmd
        age = (k - self.cmd_rx_k) * self.dt
        if age <= self.cmd_timeout and cmd is not None:
            if self.cmd_cut:
                self.cmd_cut = False
                self.get_logger().warning(f"rotor commands are back at t = {k * self.dt:.3f} s: thrust restored")
            self.rotor_cmd = cmd[1]
        elif cmd is not None and not self.cmd_cut:   # (before the first command the rotors are at 0 anyway)
            self.cmd_cut = True
            self.rotor_cmd = (0.0, 0.0, 0.0, 0.0)
            self.get_logger().error(f"no valid rotor_thrust_cmd for {age:.3f} s (cmd_timeout {self.cmd_timeout:g} s) "
                                    f"at t = {k * self.dt:.3f} s: held the last command, now thrust cut (all rotors "
                                    "0) until commands return")

    # -- end ------------------------------------------------------------------------------------
    def publish_status(self, state: str, message: str, report: dict | None = None, level: int = 0):
        """The latched run status (:data:`vtolft_ros.topics.PLANT_STATUS`)."""
        self.pub_status.publish(C.status("vtolft/plant_simulator", level, message,
                                         T.status_values({"state": state, **(report or {})})))

    def on_shutdown(self):
        """Called by run_node on SIGINT/SIGTERM before the drain and destroy_node: stop the realtime
        thread and wait for it, so nothing publishes on a destroyed node (``InvalidHandle``) and the
        plant does not run on (cutting thrust for lack of commands) while the process drains."""
        self.stopping = True
        t = self._rt_thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=5.0)
        self.flush_outputs()
        self.flush_fault_changes()

    def flush_fault_changes(self):
        """Send the fault changes still waiting for a lagging reader (bounded; not for a recorder that is gone)."""
        rec_pid = recorder_pid(self)
        self.pub_fault.flush(DRAIN_TIMEOUT_S, alive=lambda: process_alive(rec_pid))

    def end(self, reason: str, code: int = 0):
        if self.finished:
            return
        self.finished = True
        self.exit_code = code
        t = self.k * self.dt
        level = 0 if code == 0 and not reason.startswith("crashed") else 2
        vals = {"t": f"{t:.3f}", "end_reason": reason, "inputs_received": self.inputs_received,
                "user_inputs": self.user_inputs}
        level, _msg = self.guard.diag(vals, level, reason)
        with suppress(PublishBlocked):   # (the reason already says a subscriber stopped taking messages)
            self.flush_outputs()
            self.flush_fault_changes()
            if self.started and self.mode == "lockstep":
                self.pub_clock.publish(O.clock(int(round(t * 1e9))))   # where the sim time ended
            self.pub_diag.publish(C.diagnostics(int(round(t * 1e9)), "vtolft/plant_simulator", level, reason, vals))
        wall = time.perf_counter() - self.loop_wall0 if self.loop_wall0 is not None else None
        self.end_report = {"end_reason": reason, "t": t, "crashed": self.plant.crashed, "exit_code": code,
                           "loop_wall_s": wall, "cannot_keep_up": code == CANNOT_KEEP_UP,
                           "superseded": dict(self.guard.superseded),
                           "flood_periods": dict(self.guard.flood_periods)}
        self.publish_status(T.ENDED, reason, self.end_report, level)
        print("VTOLFT_END " + json.dumps(self.end_report), flush=True)     # the log, for people
        if code:
            self.get_logger().error(reason)
        fut = getattr(self, "finish_future", None)
        if fut is not None and not fut.done():
            fut.set_result(reason)


def main(args=None) -> int:
    return run_node(PlantSimulatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
