# SPDX-License-Identifier: Apache-2.0
"""The bare three-process lockstep loop: the real loop's message pattern with no physics and no control.

``python -m vtolft_ros.bench.pingloop ROLE [options]`` (the bench starts three of them in one domain):

``plant``    ticks at 600 Hz sim; on every position (120 Hz) or attitude (200 Hz) tick publishes an
             ``odometry`` (and ``/clock`` every 15 ticks, 40 Hz as the lockstep plant); on attitude ticks
             waits for the ``rotor_thrust_cmd`` stamped with that tick. Writes its result (sim time, wall
             time of the loop proper, real-time factor) to ``--result`` and logs it (``PING_END {json}``).
``pos``      on odometry of a 120 Hz tick, replies ``attitude_setpoint`` and ``thrust_setpoint``, same stamp.
``att``      on odometry of a 200 Hz tick, waits for the setpoint pair of the latest position tick <= t,
             then replies ``rotor_thrust_cmd`` (4 efforts) stamped t.
``timers``   bare steady-clock timers at ``--rate`` Hz (default 120 and 200) for ``--duration`` wall s (or
             until SIGINT), same executor: ``{rate: [wall marks]}`` to ``--result`` (the realtime floor).
``observe``  the wall arrival time and stamp of each message on the ``--topic`` s; on SIGINT/SIGTERM
             writes them to ``--result`` (topic -> [[wall_s, stamp_s], ...]).

``--pattern full`` adds every side output the real nodes publish (plant: rotor_thrust, disturbance/force and
/torque at attitude ticks, wind_active at position ticks, sent after the next odometry; position: reference,
estimate; attitude: estimate, q_c_filtered): ``critical`` vs ``full`` separates the round trips from the
extra messages.
``--subscribers 3``: the plant also waits for a third odometry reader (the recorder beside ``full``);
``--recorder``: the position and attitude roles wait until the recorder has matched every output too (as the
nodes do with ``recorder_present``; a role that started first could otherwise publish its whole run before the
recorder found it: seen with the recorder on UDP, half of the loop's messages missing from the bag).

Same QoS, executor, serializers (:mod:`vtolft_ros.wire`), odometry reader and start handshake (inputs
taken once the outputs are matched) as the nodes (:mod:`vtolft_ros.nodes.common`); the values are constants.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from contextlib import suppress

from .. import wire as O
from ..core.loop_schedule import LoopSchedule, is_tick, last_tick_stamp
from ..core.params import Params

PLANT_HZ, POS_HZ, ATT_HZ = 600.0, 120.0, 200.0


class _Base:
    def __init__(self, name, ns, full=False):
        from rclpy.node import Node
        from rclpy.task import Future
        from ..nodes import convert as C
        from ..nodes.common import LOOP_QOS
        self.node = Node(name, namespace=ns, enable_rosout=False, start_parameter_services=False)
        self.C, self.qos, self.full = C, LOOP_QOS, full
        self.future = Future()      # done when the role has finished (main spins until then)

    def finish(self):
        if not self.future.done():
            self.future.set_result(True)

    #: a recorder is beside the loop (``--recorder``): every output waits for its reader too
    recorder = False

    def odometry_when_matched(self, pubs, rate, side=()):
        """Subscribe :meth:`on_odom` to the odometry ticks at ``rate`` (the nodes' lockstep reader) once every
        publisher of ``pubs`` is matched (the nodes' start handshake), and the recorder (if any) matched those
        and the ``side`` outputs (read by the recorder only)."""
        from ..nodes.common import subscribe_odometry, when_matched

        def start():
            self.node.mode = "lockstep"
            subscribe_odometry(self.node, self.on_odom, rate, self.qos)
        when_matched(self.node, [(p, 1) for p in pubs] + [(p, 0) for p in side], start, int(self.recorder))


class PlantLike(_Base):
    def __init__(self, ns, duration, full, subscribers=2):
        super().__init__("bench_plant", ns, full)
        self.subscribers = int(subscribers)
        from geometry_msgs.msg import Vector3Stamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock as ClockMsg
        from sensor_msgs.msg import JointState
        n = self.node
        self.pub_clock = n.create_publisher(ClockMsg, "/clock", self.qos)
        self.pub_odom = n.create_publisher(Odometry, "odometry", self.qos)
        if full:
            self.pub_thrust = n.create_publisher(JointState, "rotor_thrust", self.qos)
            self.pub_df = n.create_publisher(Vector3Stamped, "disturbance/force", self.qos)
            self.pub_dt = n.create_publisher(Vector3Stamped, "disturbance/torque", self.qos)
            self.pub_wind = n.create_publisher(Vector3Stamped, "wind_active", self.qos)
        n.create_subscription(JointState, "rotor_thrust_cmd", self.on_cmd, self.qos)
        self.dt = 1.0 / PLANT_HZ
        # the plant node's tick plan (default parameters: PLANT_HZ, POS_HZ, ATT_HZ)
        self.schedule = LoopSchedule(Params(), clock_div=15)
        self.n_ticks = int(round(duration / self.dt))
        self.k = 0
        self.waiting = None
        self.cmd_stamp = None
        self.deferred = []
        self.x = (0.1, 0.2, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.t0 = self.t1 = None
        self.started = False
        self.discovered = None
        from ..nodes.common import steady_timer
        self._timer = steady_timer(n, 0.05, self.try_start)

    def try_start(self):
        if self.started:
            return
        n = self.node
        if (self.pub_odom.get_subscription_count() < self.subscribers
                or n.count_publishers(n.resolve_topic_name("rotor_thrust_cmd")) < 1):
            return
        if self.discovered is None:
            self.discovered = time.monotonic()
        if time.monotonic() - self.discovered < 0.2:      # the real plant's start_delay
            return
        self.started = True
        self._timer.cancel()
        self.t0 = time.perf_counter()
        self.run_ticks()

    def on_cmd(self, msg):
        self.cmd_stamp = self.C.stamp_ns(msg.header.stamp)
        if self.waiting is not None and self.cmd_stamp == self.waiting:
            self.waiting = None
            self.k += 1
            self.run_ticks()

    def run_ticks(self):
        C, x = self.C, self.x
        due_at = self.schedule.due
        while self.k < self.n_ticks:
            k = self.k
            t_ns = int(round(k * 1e9 * self.dt))
            pos_due, att_due, ctl_due, _sense, clock_due, _status = due_at(k)
            if ctl_due:
                if clock_due:
                    self.pub_clock.publish(O.clock(t_ns))
                self.pub_odom.publish(O.odometry(t_ns, x))
            if self.deferred:
                for pub, msg in self.deferred:
                    pub.publish(msg)
                self.deferred.clear()
            if self.full:
                if att_due:
                    self.deferred += [(self.pub_thrust, O.joint_state(t_ns, effort=(4.0, 4.0, 4.0, 4.0))),
                                      (self.pub_df, O.vector3_stamped(t_ns, (0.0, 0.0, 0.1), C.WORLD)),
                                      (self.pub_dt, O.vector3_stamped(t_ns, (0.0, 0.0, 0.01), C.BODY))]
                if pos_due:
                    self.deferred.append((self.pub_wind, O.vector3_stamped(t_ns, (2.0, 0.0, 0.0), C.WORLD)))
            if att_due and self.cmd_stamp != t_ns:
                self.waiting = t_ns
                return
            self.k = k + 1
        self.t1 = time.perf_counter()
        sim = self.n_ticks * self.dt
        wall = self.t1 - self.t0
        self.result = {"t": sim, "wall_s": wall, "real_time_factor": sim / wall if wall > 0 else None,
                       "ticks": self.n_ticks, "window": [self.t0, self.t1, sim]}
        print("PING_END " + json.dumps(self.result), flush=True)
        self.finish()


class PosLike(_Base):
    def __init__(self, ns, full):
        super().__init__("bench_position", ns, full)
        from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        n = self.node
        self.pub_att = n.create_publisher(QuaternionStamped, "attitude_setpoint", self.qos)
        self.pub_thr = n.create_publisher(Vector3Stamped, "thrust_setpoint", self.qos)
        if full:
            self.pub_ref = n.create_publisher(MultiDOFJointTrajectory, "reference", self.qos)
            self.pub_est = n.create_publisher(Vector3Stamped, "position_controller/estimate", self.qos)
        self.odometry_when_matched([self.pub_att, self.pub_thr], POS_HZ, (self.pub_ref, self.pub_est) if full else ())
        self.ref = ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def on_odom(self, msg):
        C = self.C
        t_ns = C.stamp_ns(msg.header.stamp)
        if not is_tick(t_ns, POS_HZ):
            return
        C.from_odometry(msg)
        self.pub_att.publish(O.quaternion_stamped(t_ns, (1.0, 0.0, 0.0, 0.0)))
        self.pub_thr.publish(O.vector3_stamped(t_ns, (0.0, 0.0, 16.0), C.BODY))
        if self.full:
            self.pub_ref.publish(O.reference(t_ns, self.ref))
            self.pub_est.publish(O.vector3_stamped(t_ns, (0.0, 0.0, 0.0), C.WORLD))


class AttLike(_Base):
    def __init__(self, ns, full):
        super().__init__("bench_attitude", ns, full)
        from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
        from sensor_msgs.msg import JointState
        n = self.node
        self.pub_cmd = n.create_publisher(JointState, "rotor_thrust_cmd", self.qos)
        if full:
            self.pub_est = n.create_publisher(Vector3Stamped, "attitude_controller/estimate", self.qos)
            self.pub_qcf = n.create_publisher(QuaternionStamped, "attitude_controller/q_c_filtered", self.qos)
        n.create_subscription(QuaternionStamped, "attitude_setpoint", self.on_q, self.qos)
        n.create_subscription(Vector3Stamped, "thrust_setpoint", self.on_t, self.qos)
        self.sp_q, self.sp_t = {}, {}
        self.setpoint = None
        self.pending = None
        self.odometry_when_matched([self.pub_cmd], ATT_HZ, (self.pub_est, self.pub_qcf) if full else ())

    def on_q(self, msg):
        s = self.C.stamp_ns(msg.header.stamp)
        o = msg.quaternion
        self.sp_q[s] = (o.w, o.x, o.y, o.z)
        self._pair(s)

    def on_t(self, msg):
        s = self.C.stamp_ns(msg.header.stamp)
        self.sp_t[s] = msg.vector.z
        self._pair(s)

    def _pair(self, s):
        if s in self.sp_q and s in self.sp_t:
            self.setpoint = (s, self.sp_q.pop(s), self.sp_t.pop(s))
            for d in (self.sp_q, self.sp_t):
                for k in [k for k in d if k <= s]:
                    del d[k]
            if self.pending is not None:
                self._try()

    def on_odom(self, msg):
        t_ns = self.C.stamp_ns(msg.header.stamp)
        if is_tick(t_ns, ATT_HZ):
            self.pending = (t_ns, msg)
            self._try()

    def _try(self):
        t_ns, msg = self.pending
        need = last_tick_stamp(t_ns, POS_HZ)
        sp = self.setpoint
        if sp is None or abs(sp[0] - need) > 1000:
            return
        self.pending = None
        C = self.C
        C.from_odometry(msg)
        self.pub_cmd.publish(O.joint_state(t_ns, effort=(4.0, 4.0, 4.0, 4.0)))
        if self.full:
            self.pub_est.publish(O.vector3_stamped(t_ns, (0.0, 0.0, 0.0), C.BODY))
            self.pub_qcf.publish(O.quaternion_stamped(t_ns, sp[1]))


class Observer(_Base):
    """Wall arrival times per topic (topic:type pairs)."""

    def __init__(self, ns, topics):
        super().__init__("bench_observer", ns)
        import importlib
        self.result = {}        # topic -> arrivals
        for spec in topics:
            name, _, ty = spec.partition(":")
            pkg, _, cls = ty.replace("/msg/", "/").partition("/")
            msg_cls = getattr(importlib.import_module(f"{pkg}.msg"), cls)
            self.node.create_subscription(msg_cls, name, self._recorder(self.result.setdefault(name, [])), self.qos)
        print("observer ready", flush=True)

    @staticmethod
    def _recorder(lst, pc=time.perf_counter):
        """Callback appending [wall arrival (perf_counter s), message stamp (s)]."""
        def cb(m):
            now = pc()
            s = m.clock if hasattr(m, "clock") else m.header.stamp
            lst.append((now, s.sec + s.nanosec * 1e-9))
        return cb


class Timers(_Base):
    """Bare steady-clock timers at the loops' rates (the realtime jitter floor of this machine)."""

    def __init__(self, ns, rates, duration):
        super().__init__("bench_timers", ns)
        from ..nodes.common import steady_timer
        self.result = {}     # filled as they tick: what a SIGINT before the end writes
        for r in rates:
            lst = self.result.setdefault(f"{r:g}", [])
            steady_timer(self.node, 1.0 / r, (lambda lst: lambda: lst.append(time.perf_counter()))(lst))
        steady_timer(self.node, duration, self.finish)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vtolft_ros.bench.pingloop")
    ap.add_argument("role", choices=("plant", "pos", "att", "observe", "timers"))
    ap.add_argument("--rate", type=float, action="append", default=[], help="timers: rate in Hz (repeatable)")
    ap.add_argument("--ns", default="/vtol")
    ap.add_argument("--duration", type=float, default=5.0, help="plant: sim s to run; timers: wall s")
    ap.add_argument("--pattern", choices=("critical", "full"), default="critical")
    ap.add_argument("--subscribers", type=int, default=2, help="plant: odometry readers to await (3: a recorder too)")
    ap.add_argument("--recorder", action="store_true", help="pos, att: wait until the recorder matched every output")
    ap.add_argument("--topic", action="append", default=[], help="observe: TOPIC:pkg/msg/Type (repeatable)")
    ap.add_argument("--result", help="JSON file to write the role's result to (see the module docstring)")
    ap.add_argument("--timeout", type=float, default=120.0, help="wall seconds after which to give up")
    a = ap.parse_args(argv)

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from ..nodes.common import make_executor
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, frame: stop.set())
    full = a.pattern == "full"
    _Base.recorder = a.recorder
    obj = {"plant": lambda: PlantLike(a.ns, a.duration, full, a.subscribers), "pos": lambda: PosLike(a.ns, full),
           "att": lambda: AttLike(a.ns, full), "observe": lambda: Observer(a.ns, a.topic),
           "timers": lambda: Timers(a.ns, a.rate or [POS_HZ, ATT_HZ], a.duration)}[a.role]()
    ex = make_executor()
    ex.add_node(obj.node)
    deadline = time.monotonic() + a.timeout
    code = 0
    try:
        while not stop.is_set() and not obj.future.done():
            ex.spin_until_future_complete(obj.future, timeout_sec=0.05)
            if time.monotonic() > deadline:
                print(f"pingloop {a.role}: timed out after {a.timeout:g} s", file=sys.stderr, flush=True)
                code = 3
                break
        result = getattr(obj, "result", None)
        if a.result and result is not None:
            from ..bag.writer import atomic_write_text
            atomic_write_text(a.result, json.dumps(result))
        # as the nodes do: wait (after the measured window) until every reader acknowledged what this role
        # published, so a recorder beside the loop gets all of it before the writers are gone
        from ..nodes.common import drain_publishers
        drain_publishers(obj.node, 10.0)
    finally:
        obj.node.destroy_node()
        with suppress(Exception):
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
