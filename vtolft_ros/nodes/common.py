# SPDX-License-Identifier: Apache-2.0
"""What every vtolft node shares: parameters from the core's dataclasses, validation, spinning.

Parameters (README, "One source of truth for parameters"): the groups of
:class:`vtolft_ros.core.params.Params` the node uses (:func:`vtolft_ros.core.params.node_groups`) are
declared as ``group.field`` with unit, description and range in the descriptor, defaults from the
node's scenario, params file or ``-p`` overrides winning; the other groups of a params file are taken
into the node's parameter set (the paper's conditions are checked on the whole set) but not declared.
Runtime options (:class:`~vtolft_ros.core.params.NodeOptions`, ...) are declared read-only under their
own names. An invalid set, or a parameter the node does not declare (a typo such as ``position.k11``),
exits with status 2 and the reason; a ``set_parameters`` that breaks a rule is refused with the reason.

Vehicle parameters: the plant declares ``vehicle.*``, the truth; the controllers ``model.*``, their
nominal model of it (``vehicle.*`` on a controller is refused with the reason; README, "Controller model
vs vehicle"). A params file's ``vehicle`` group is the vehicle a controller's model is built from.

Every node validates each input message (:mod:`vtolft_ros.nodes.guard`), counts rejections per
topic and reports them in its ``/diagnostics`` status.
"""

from __future__ import annotations

import difflib
import signal
import sys
import time
from collections import deque
from contextlib import suppress

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import params as P
from ..core.loop_schedule import is_tick
from ..core.scenario import apply_model_error, load_scenario
from ..errors import NODE_EXIT_NOT_ACKNOWLEDGED, ConfigError, VtolftError
from ..wire import (STAMP, CdrError, parse_joint_state_effort, parse_odometry, parse_quaternion_stamped,
                    parse_vector3_stamped)
from . import convert as C
from . import guard as G
from .realtime import RealtimeLoop, StepTimer  # noqa: F401  (StepTimer: the step statistics, bounded memory)

#: QoS of every loop topic: reliable, volatile, keep all. Lockstep and the bag must lose nothing: a
#: slow reader (the recorder under load) gets back-pressure instead of overwritten samples.
LOOP_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_ALL, depth=1000)

#: QoS of the latched on-change state topics (``Topic.latched``, e.g. fault_active): reliable,
#: transient local, keep last 1, so a late subscriber gets the value in force at once (ROS 1 "latched").
LATCHED_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST, depth=1)


class StartupError(VtolftError):
    """A node cannot start (bad parameters or scenario): printed, exit status 2."""


class VtolftNode(Node):
    """Base node: declares the core parameters it uses and its runtime options, validates, rebuilds on change."""

    def __init__(self, name: str, **kw):
        super().__init__(name, **kw)
        #: the executable's node (its default name; the groups and options it declares follow from it)
        self.kind = name
        #: the name the vehicle group is declared under: "vehicle" (the plant: the truth) or "model"
        #: (a controller, the fault_estimator: its nominal model of the vehicle; core.params.vehicle_name)
        self.VEHICLE_AS = P.vehicle_name(name)
        #: the options every loop node has (scenario, controller, mode, ...; core.params.NodeOptions)
        self.options = self.declare_options(P.NodeOptions)
        self.mode = self.options.mode
        self.time_scale = self.options.time_scale
        try:
            self.scenario = load_scenario(self.get_parameter("scenario").value)
        except VtolftError as exc:
            raise StartupError(f"parameter scenario: {exc}") from None
        self.controller_name = self.options.controller or self.scenario.controller
        self.params = self._declare_core(self.scenario.params)
        self._check(self.params)
        self._pending_params = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        #: the plant reported the run's end on its latched status (:meth:`watch_plant_end`)
        self.plant_ended = False

    # -- parameters ---------------------------------------------------------------------------
    def declare_options(self, cls, defaults: dict | None = None):
        """Declare the runtime options ``cls`` (a :mod:`vtolft_ros.core.params` options dataclass) as read-only
        parameters under their own names, with unit, description and range in the descriptor (``defaults``
        replace the schema's, e.g. the scenario's duration); returns the validated values (a ``cls``)."""
        values = {}
        for name, m in P.describe_options(cls).items():
            default = (defaults or {}).get(name, m["default"])
            default = list(default) if isinstance(default, tuple) else default
            desc = m["description"] + (f" [{m['unit']}]" if m["unit"] else "")
            pd = ParameterDescriptor(description=desc, read_only=True)
            if m["choices"] is not None:
                pd.additional_constraints = "one of: " + ", ".join(repr(c) for c in m["choices"])
            if m["min"] is not None and m["max"] is not None and not isinstance(default, (bool, list)):
                lo = "(" if m["lo_open"] else "["
                pd.description += f"; range {lo}{m['min']:g}, {m['max']:g}]"
                if isinstance(default, float):
                    pd.floating_point_range = [FloatingPointRange(from_value=float(m["min"]),
                                                                  to_value=float(m["max"]), step=0.0)]
                elif isinstance(default, int):
                    pd.integer_range = [IntegerRange(from_value=int(m["min"]), to_value=int(m["max"]), step=1)]
            try:
                param = self.declare_parameter(name, default, pd)
            except Exception as exc:  # rclpy raises several types for bad overrides (a wrong type, out of range)
                given = (getattr(self, "_parameter_overrides", {}) or {}).get(name)
                try:     # the schema's own reason (rclpy's range message does not say what was wrong)
                    P.make_group(cls, {name: _plain(given.value)} if given is not None else {})
                except ConfigError as why:
                    raise StartupError(f"parameter {why}") from None
                raise StartupError(f"parameter {name}: {exc} (expected {type(default).__name__}; "
                                   f"{pd.description})") from None
            values[name] = _plain(param.value)
        try:
            return P.make_group(cls, values)
        except ConfigError as exc:
            raise StartupError(f"parameter {exc}") from None

    def check_unknown_parameters(self):
        """Refuse parameter overrides (params file, -p) for names this node never declared and that are no
        core parameter either (core parameters of groups it does not use were taken into its parameter set)."""
        declared = set(self._parameters)
        overrides = getattr(self, "_parameter_overrides", {}) or {}
        core = set(P.describe())
        unknown = sorted(k for k in overrides if k not in declared and not k.startswith("qos_overrides.")
                         and not (self.VEHICLE_AS == "model" and k.startswith("vehicle."))
                         and self._core_name(k) not in core)
        if not unknown:
            return
        parts = []
        names = declared | {self._ros_name(k) for k in core}
        for k in unknown:
            close = difflib.get_close_matches(k, names, n=1, cutoff=0.6)
            parts.append(f"{k} (did you mean {close[0]}?)" if close else k)
        groups = sorted({k.partition(".")[0] for k in unknown if "." in k} & set(P.GROUP_CLASSES))
        if groups:
            known = ", ".join(n for n in sorted(declared) if n.partition(".")[0] in groups)
        else:
            known = ", ".join(sorted(n for n in declared if "." not in n))
        files = [a for i, a in enumerate(sys.argv[1:], 1) if sys.argv[i - 1] == "--params-file"]
        src = f"--params-file {', '.join(files)} or -p" if files else "--params-file or -p"
        raise StartupError(f"unknown parameter(s) {', '.join(parts)} given to {self.get_name()} ({src}); a typo? "
                           f"known: {known}")

    def check_stamp_not_ahead(self, s_ns: int) -> None:
        """Time sanity of an input stamp (:func:`guard.check_not_ahead`) against this node's sim clock
        (the last /clock), with the controllers' tolerance for the mode; raises guard.Rejected. The clock
        is only read when the stamp looks ahead of the last reading (it only moves forward)."""
        tol = G.FUTURE_TOL_CONTROLLER_S[self.mode]
        if s_ns - getattr(self, "_clock_seen_ns", 0) <= tol * 1e9:
            return
        self._clock_seen_ns = self.get_clock().now().nanoseconds
        G.check_not_ahead(s_ns, self._clock_seen_ns, tol, "this node's sim clock (/clock)")

    def watch_plant_end(self):
        """realtime: listen to the plant's latched run status, so that once it reports the run's end
        (``ended``) the missing odometry that follows is the shutdown, not a fault to warn about."""
        if self.mode != "realtime":
            return
        from diagnostic_msgs.msg import DiagnosticStatus

        from ..topics import PLANT_STATUS
        self.create_subscription(DiagnosticStatus, PLANT_STATUS.name, self.on_plant_status, LATCHED_QOS)

    def on_plant_status(self, msg):
        from ..topics import ENDED
        state = next((kv.value for kv in msg.values if kv.key == "state"), None)
        if state == ENDED and not self.plant_ended:
            self.plant_ended = True
            self.get_logger().info(f"the plant ended the run ({msg.message}): not commanding any more")

    def wall_sim_s(self) -> float:
        """Monotonic wall time in sim seconds (x time_scale): the clock of the realtime staleness checks."""
        return time.monotonic() * self.time_scale

    def _ros_name(self, key: str) -> str:
        """Core name (vehicle.mass) -> this node's parameter name (model.mass on a controller)."""
        return self.VEHICLE_AS + key[7:] if self.VEHICLE_AS != "vehicle" and key.startswith("vehicle.") else key

    def _core_name(self, name: str) -> str:
        if self.VEHICLE_AS != "vehicle" and name.startswith(self.VEHICLE_AS + "."):
            return "vehicle" + name[len(self.VEHICLE_AS):]
        return name

    def _model_base(self, base: P.Params) -> P.Params:
        """A controller's starting model: the vehicle (scenario, or a params file's vehicle.*) x model_error."""
        overrides = getattr(self, "_parameter_overrides", {}) or {}
        veh = {k[8:]: _plain(v.value) for k, v in overrides.items() if k.startswith("vehicle.")}
        try:
            if veh:
                base = P.replace(base, vehicle=veh)
            return apply_model_error(base, self.scenario.model_error)
        except ConfigError as exc:
            raise StartupError(f"vehicle parameters given to {self.get_name()}: {exc}") from None

    def _declare_core(self, base: P.Params) -> P.Params:
        """Declare the core parameters this node uses (:func:`P.node_groups`); the params file's values of the
        others are taken into the returned parameter set without being declared."""
        meta = P.describe()
        if self.VEHICLE_AS == "model":
            base = self._model_base(base)
        flat = P.flatten(base)
        values = {}
        used = set(P.node_keys(self.kind, self.controller_name))
        overrides = getattr(self, "_parameter_overrides", {}) or {}
        for core_key, default in flat.items():
            if core_key not in used:
                given = overrides.get(self._ros_name(core_key))
                values[core_key] = _plain(given.value) if given is not None else default
                continue
            m = meta[core_key]
            key = self._ros_name(core_key)
            desc = f"{m['description']} [{m['unit'] or 'unitless'}]"
            if key != core_key:
                desc = (f"this controller's nominal model of the vehicle (the truth is the plant's {core_key}): "
                        + desc)
            if m["min"] is not None or m["max"] is not None:
                lo = "(" if m["lo_open"] else "["
                desc += f"; range {lo}{m['min']}, {m['max']}]"
            pd = ParameterDescriptor(description=desc, dynamic_typing=True)
            if isinstance(default, float) and m["min"] is not None and m["max"] is not None:
                pd.floating_point_range = [FloatingPointRange(from_value=float(m["min"]), to_value=float(m["max"]),
                                                              step=0.0)]
                pd.dynamic_typing = False
            try:
                param = self.declare_parameter(key, default, pd)
            except Exception as exc:  # rclpy raises several types for bad overrides
                raise StartupError(f"parameter {key}: {exc} (expected {type(default).__name__}, {desc})") from None
            values[core_key] = _plain(param.value)
        try:
            return P.params_from_dict(P.unflatten(values), where=f"node {self.get_name()} parameters")
        except ConfigError as exc:
            raise StartupError(str(exc)) from None

    def _check(self, params: P.Params):
        rep = P.check_conditions(params, self.scenario.a0_bar(), self.controller_name)
        if not rep.ok:
            msg = "; ".join(rep.violations)
            if self.get_parameter("allow_violations").value:
                self.get_logger().warning(f"parameters violate the paper's conditions: {msg}")
            else:
                raise StartupError(f"parameters violate the paper's conditions: {msg} "
                                   "(fix them, or set allow_violations:=true to fly anyway)")

    def set_parameters_atomically(self, parameter_list):
        """As rclpy's (the set_parameters services call it), refusing vehicle.* on a controller with the reason."""
        if self.VEHICLE_AS != "vehicle":
            wrong = [p.name for p in parameter_list if p.name.startswith("vehicle.")]
            if wrong:
                model = ", ".join(self._ros_name(n) for n in wrong)
                return SetParametersResult(successful=False, reason=(
                    f"{', '.join(wrong)}: the vehicle (the truth) is a parameter of plant_simulator, not of "
                    f"{self.get_name()}; this controller's nominal model of it is {model} (setting that changes "
                    "only this controller's model)"))
        return super().set_parameters_atomically(parameter_list)

    def _on_set_parameters(self, changes):
        flat = P.flatten(self.params)
        touched = False
        for p in changes:
            core = self._core_name(p.name)
            if core in flat and self._ros_name(core) == p.name:
                flat[core] = _plain(p.value)
                touched = True
            elif p.name in ("scenario", "controller", "mode", "allow_violations"):
                return SetParametersResult(successful=False, reason=f"{p.name} is read-only; restart the node")
        if not touched:   # e.g. a node-level parameter being declared: nothing to rebuild
            return SetParametersResult(successful=True)
        try:
            new = P.params_from_dict(P.unflatten(flat), where="set_parameters")
            rep = P.check_conditions(new, self.scenario.a0_bar(), self.controller_name)
            if not rep.ok and not self.get_parameter("allow_violations").value:
                return SetParametersResult(successful=False, reason="; ".join(rep.violations))
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_params = new
        changed = [p.name for p in changes if p.name.startswith("model.")]
        if changed:
            self.get_logger().info(f"{', '.join(changed)} changed: only this controller's nominal model "
                                   "changes (the vehicle, the plant's vehicle.*, does not)")
        return SetParametersResult(successful=True)

    def when_outputs_matched(self, outputs, start):
        """Call ``start()`` once every publisher in ``outputs`` [(pub, n_loop_consumers)] is matched.

        A node must not take inputs before its outputs reach their consumers (and the recorder,
        if ``recorder_present``), or the first messages would be lost: in lockstep the loop would
        deadlock, and the bag would miss them in both modes.
        """
        def matched():
            self.get_logger().info("outputs matched; taking inputs")
            start()
        when_matched(self, outputs, matched, 1 if self.get_parameter("recorder_present").value else 0)

    def create_loop_timer(self, rate_hz: float, callback):
        """realtime mode: a wall-clock (steady) timer at ``rate_hz`` sim-time Hz, scaled by time_scale.

        Sim-time timers fire irregularly when /clock is published at plant rate (measured: a
        120 Hz sim-time timer fired at ~20 Hz), so the loops pace on the steady clock and stamp
        their outputs with the current sim time.
        """
        return steady_timer(self, 1.0 / (rate_hz * self.time_scale), callback)

    def take_pending_params(self):
        """New validated params accepted by set_parameters since the last call (or None)."""
        p, self._pending_params = self._pending_params, None
        if p is not None:
            self.params = p
        return p


class ControllerNode(VtolftNode):
    """What the two controller nodes share: the loop at ``rate`` Hz (step statistics, realtime timer), the
    odometry checks, the realtime odometry staleness, the diagnostics and the shutdown line.

    A subclass sets :attr:`DIAG_NAME` and :attr:`STALE_CONSEQUENCE`, calls :meth:`init_loop`, and
    defines ``on_odometry``, ``on_timer`` and :meth:`start_message`.
    """

    #: the node's status name on /diagnostics
    DIAG_NAME = ""
    #: what happens while this controller does not command (odometry stale), for the warning
    STALE_CONSEQUENCE = ""

    def init_loop(self, rate: float):
        self.rate = rate
        self.state = None          # (stamp_ns, p, v, q, w) of the latest accepted odometry
        self.state_rx = None       # wall_sim_s() when it arrived (realtime)
        self.odom_stale = False
        self.stats = StepTimer(1.0 / (rate * self.time_scale))
        self.rt = RealtimeLoop(rate, self.time_scale, self.stats)
        self.next_diag_ns = 0
        self.next_stale_diag = 0.0
        self.final_diag_sent = False   # realtime: the diagnostics of the whole run, once the plant ended it
        self.pub_diag = safe_publisher(self, DiagnosticArray, "/diagnostics", LOOP_QOS)

    def start_message(self) -> str:
        raise NotImplementedError

    def _start(self):
        subscribe_odometry(self, self.on_odometry, self.rate)
        if self.mode == "realtime":
            self.started_at = self.wall_sim_s()
            self.watch_plant_end()
            # before the loop timer exists: first-call costs paid (the diagnostics path), start-up heap
            # collected and frozen; collections only in a tick's slack from then on
            self.rt.start(warm_up=self._warm_up_diagnostics)
            self.create_loop_timer(self.rate, self.rt.wrap(self.on_timer))
        self.get_logger().info(self.start_message())

    def accept_odometry(self, msg, lockstep_note: str):
        """The odometry checked (stamp valid, not ahead, newer than the last; content): the new
        :attr:`state`, or None if rejected (counted and warned about; ``lockstep_note`` says what
        lockstep does then)."""
        try:
            t_ns = G.check_stamp(msg.header.stamp)
            self.check_stamp_not_ahead(t_ns)
            st = self.state
            if st is not None and t_ns <= st[0]:
                raise G.Rejected(f"stamp {t_ns * 1e-9:.6f} s is not newer than the last accepted odometry "
                                 f"({st[0] * 1e-9:.6f} s): stamps went backwards or repeated")
            p, v, q, w, renorm = G.check_odometry(msg)
        except G.Rejected as exc:
            self.guard.reject("odometry", str(exc), lockstep_note if self.mode == "lockstep" else "")
            return None
        if renorm:
            self.guard.renormalised += 1
        self.state = (t_ns, p, v, q, w)
        if self.mode != "lockstep":
            self.state_rx = self.wall_sim_s()
        return self.state

    def odometry_fresh(self, now: float, t_ns: int) -> bool:
        """realtime: whether to command at ``now`` (wall_sim_s). Without valid odometry for
        ``odometry_timeout`` s (not before the plant starts, nor after it ended the run): warn once and
        report it on /diagnostics once a second until it returns. The first tick after the plant reported
        the run's end publishes the diagnostics once more (their run_* figures then cover the whole run)."""
        if self.plant_ended and not self.final_diag_sent:
            self.final_diag_sent = True
            self.publish_diagnostics(t_ns, G.OK, "the plant ended the run: the figures of the whole run")
        if self.state is None or now - self.state_rx > self.odometry_timeout:
            if self.state_rx is None:
                return False   # the plant has not started yet (it waits for every node and the recorder)
            since = now - self.state_rx
            if since <= self.odometry_timeout:
                return False   # starting: the first odometry is on its way
            if self.plant_ended:
                return False   # the run is over (the plant reported its end): no odometry is expected
            if not self.odom_stale:
                self.odom_stale = True
                self.get_logger().warning(
                    f"no valid odometry for {since:.2f} s (odometry_timeout {self.odometry_timeout:g} s): not "
                    f"commanding until it returns ({self.STALE_CONSEQUENCE})")
            if now >= self.next_stale_diag:
                self.next_stale_diag = now + 1.0
                self.publish_diagnostics(t_ns, G.WARN, f"odometry stale for {since:.1f} s: not commanding")
            return False
        if self.odom_stale:
            self.odom_stale = False
            self.get_logger().info("odometry is back: commanding again")
        return True

    def diagnostic_values(self) -> dict:
        """The subclass's own /diagnostics values (after ``controller``)."""
        return {}

    def _warm_up_diagnostics(self, values: dict):
        """realtime start-up: build (not publish) a diagnostics message of ``values`` and this node's own
        values, so that the first one of the run costs what the others do."""
        C.diagnostics(0, self.DIAG_NAME, G.OK, "warm-up", values | self.diagnostic_values())

    def publish_diagnostics(self, t_ns, level=G.OK, message="running"):
        vals = self.stats.values()
        if self.mode == "realtime":
            vals.update(self.rt.values())
        vals["controller"] = self.controller_name
        vals.update(self.diagnostic_values())
        vals["odometry_stale"] = self.odom_stale
        level, message = self.guard.diag(vals, level, message)
        self.pub_diag.publish(C.diagnostics(t_ns, self.DIAG_NAME, level, message, vals))

    def on_shutdown(self):
        vals = self.stats.values()
        print(f"[{self.kind}] steps={vals['steps']} compute_mean_us={vals['compute_time_mean_us']}",
              file=sys.stderr, flush=True)

def steady_timer(node, period_s: float, callback):
    """A timer of ``node`` on the steady (wall) clock: it fires whether or not /clock advances."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def when_matched(node, outputs, start, extra: int = 0):
    """Call ``start()`` once every publisher in ``outputs`` [(pub, n)] has ``n + extra`` subscribers (polled)."""
    def poll():
        if all(pub.get_subscription_count() >= n + extra for pub, n in outputs):
            timer.cancel()
            start()
    timer = steady_timer(node, 0.02, poll)


def _plain(value):
    """ROS parameter value -> plain Python (arrays come back as array.array or numpy arrays)."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    try:
        return [x.item() if hasattr(x, "item") else x for x in value]
    except TypeError:
        return value


def make_executor(context=None):
    """The nodes' executor (EventsExecutor where rclpy has it) on ``context`` (default: the global one)."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    except Exception:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)


class Stopper:
    """SIGINT/SIGTERM set ``stop``; the spin loop polls it (EventsExecutor.spin ignores SIGINT here)."""

    def __init__(self):
        self.stop = False
        self.terms = 0        # SIGTERMs: one during the drain (ros2 launch escalating SIGINT -> SIGTERM) cuts it short
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._handler)

    def _handler(self, signum, frame):
        self.stop = True
        if signum == signal.SIGTERM:
            self.terms += 1


#: longest wall time a stopping node waits for its subscribers (the recorder) to acknowledge what it
#: published; a recorder that lags under load would otherwise lose the tail of the run (the ``drain_timeout``
#: parameter of the loop nodes; this is its default and the bound of the plant's other flushes)
DRAIN_TIMEOUT_S = 10.0


def process_alive(pid: int) -> bool:
    """False if process ``pid`` is gone or a zombie (True when ``pid`` <= 0: unknown)."""
    if pid <= 0:
        return True
    try:
        stat = open(f"/proc/{pid}/stat").read()
    except OSError:
        return False
    fields = stat.rpartition(")")[2].split()
    return not fields or fields[0] not in ("Z", "X")


def recorder_pid(node) -> int:
    """The recorder's process id from ``node``'s ``recorder_pid`` parameter (0: unknown, or no such parameter)."""
    return int(node.get_parameter("recorder_pid").value) if node.has_parameter("recorder_pid") else 0


def drain_publishers(node, timeout_s: float, alive=None, abort=None) -> bool:
    """Wait (bounded) until every reliable reader has acknowledged every sample of ``node``'s publishers.

    ``alive()`` (optional) says whether the readers worth waiting for (the recorder) still exist: a
    recorder that was killed stays "matched" until its DDS lease expires, and waiting for its
    acknowledgements would only delay the exit by the whole timeout. ``abort()`` (optional): when it
    turns true (a SIGTERM arrived) the wait ends at once.
    """
    end = time.monotonic() + timeout_s
    ok = True
    for pub in list(node.publishers):
        while True:
            if (alive is not None and not alive()) or (abort is not None and abort()):
                return False
            left = end - time.monotonic()
            if left <= 0:
                return False
            try:
                if pub.wait_for_all_acked(Duration(nanoseconds=int(min(left, 0.2) * 1e9))):
                    break
            except Exception:  # best effort: a publisher that cannot tell does not block the exit
                ok = False
                break
    return ok


class PublishBlocked(VtolftError):
    """Publishing failed for longer than the node's timeout: a reliable subscriber stopped taking messages."""


#: longest wall time a controller retries a publication that a stalled subscriber blocks
PUBLISH_BLOCK_TIMEOUT_S = 10.0


class SafePublisher:
    """A publisher whose ``publish`` survives a reliable subscriber that stops acknowledging.

    With keep-all reliable QoS, a subscriber that stops taking messages fills the writer's history and
    rclpy raises ``RCLError: Failed to publish``. This retries (the loop just waits) and, after
    ``timeout_s`` of failures, raises :class:`PublishBlocked` naming the topic and its subscribers. On
    the normal path it costs one Python call.
    """

    def __init__(self, node, pub, timeout_s: float):
        self._pub = pub
        self._node = node
        self.timeout_s = timeout_s
        self.msg_type = pub.msg_type
        raw = pub.publish
        try:
            from rclpy._rclpy_pybind11 import RCLError
        except ImportError:  # pragma: no cover
            RCLError = RuntimeError

        def publish(msg):
            try:
                raw(msg)
            except RCLError as exc:
                self._blocked(raw, msg, exc, RCLError)
        self.publish = publish

    def __getattr__(self, name):
        return getattr(self._pub, name)

    def subscribers(self) -> str:
        names = []
        with suppress(Exception):
            infos = self._node.get_subscriptions_info_by_topic(self._pub.topic_name)
            names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos})
        return ", ".join(names) or "none known"

    def _blocked(self, raw, msg, exc, err_type):
        topic = getattr(self._pub, "topic_name", "?")
        state = self._node.__dict__.setdefault("_publish_blocked", {"gave_up": False})
        what = (f"publishing on {topic} failed ({str(exc).splitlines()[0]}): a reliable subscriber is not taking "
                f"messages (subscribers: {self.subscribers()}; a stopped or overloaded process, e.g. the recorder?)")
        if state["gave_up"]:
            raise PublishBlocked(what) from None
        self._node.get_logger().warning(f"{what}; retrying for up to {self.timeout_s:g} s")
        end = time.monotonic() + self.timeout_s
        while time.monotonic() < end:
            time.sleep(0.05)
            try:
                raw(msg)
            except err_type:
                continue
            self._node.get_logger().info(f"publishing on {topic} works again")
            return
        state["gave_up"] = True
        raise PublishBlocked(f"{what}; gave up after {self.timeout_s:g} s") from None


def safe_publisher(node, msg_type, topic, qos, timeout_s: float = PUBLISH_BLOCK_TIMEOUT_S) -> SafePublisher:
    return SafePublisher(node, node.create_publisher(msg_type, topic, qos), timeout_s)


class LatchedPublisher(SafePublisher):
    """A latched publisher (:data:`LATCHED_QOS`: a late subscriber gets the value in force at once)
    that loses no change to a reader that lags (keep-last-1 would overwrite an unacknowledged change).

    A change goes out only once the previous one is acknowledged; later ones wait in order, with their
    own stamps, and :meth:`pump` (every plant tick) sends them when the readers catch up. More than
    ``max_pending`` waiting (a reader that stopped) blocks up to ``timeout_s``, then raises
    :class:`PublishBlocked` naming the subscribers, as the loop topics do. :meth:`flush` at the end of a
    run sends what waits. With every reader caught up a change costs one acknowledgement check (~5 us).
    """

    def __init__(self, node, pub, timeout_s: float, max_pending: int = 64):
        super().__init__(node, pub, timeout_s)
        self._send = self.publish
        self._pending: deque = deque()
        self._no_wait = Duration(nanoseconds=0)
        self.max_pending = max_pending
        self.held = 0            #: changes that had to wait for an acknowledgement (a lagging reader)
        self.publish = self._publish

    def _acked(self, wait_s: float = 0.0) -> bool:
        try:
            return bool(self._pub.wait_for_all_acked(
                self._no_wait if wait_s <= 0 else Duration(nanoseconds=int(wait_s * 1e9))))
        except Exception:   # a publisher that cannot tell: publish (the keep-last-1 behaviour)
            return True

    def _publish(self, msg) -> None:
        self._pending.append(msg)
        self.pump()
        if self._pending:
            self.held += 1

    def pump(self) -> None:
        """Send the waiting changes whose predecessor every reader has acknowledged (never blocks,
        unless more than ``max_pending`` wait)."""
        pending = self._pending
        while pending:
            if not self._acked():
                if len(pending) <= self.max_pending:
                    return
                end = time.monotonic() + self.timeout_s
                while not self._acked(0.05):
                    if time.monotonic() > end:
                        raise PublishBlocked(
                            f"{len(pending)} changes on {getattr(self._pub, 'topic_name', '?')} wait for a reader "
                            f"that has not acknowledged for {self.timeout_s:g} s (subscribers: {self.subscribers()}; "
                            "a stopped or overloaded process, e.g. the recorder?)")
            self._send(pending.popleft())

    def flush(self, timeout_s: float, alive=None) -> bool:
        """Send every waiting change, waiting (bounded; not while ``alive()`` is false) for the readers'
        acknowledgements between them. True when nothing is left waiting."""
        end = time.monotonic() + timeout_s
        while self._pending:
            if (alive is not None and not alive()) or time.monotonic() > end:
                return False
            if self._acked(min(0.05, max(0.0, end - time.monotonic()))):
                self._send(self._pending.popleft())
        return True


def latched_publisher(node, msg_type, topic, timeout_s: float = PUBLISH_BLOCK_TIMEOUT_S) -> LatchedPublisher:
    return LatchedPublisher(node, node.create_publisher(msg_type, topic, LATCHED_QOS), timeout_s)


#: a node with ``drain_idle_s`` (the fault_estimator: a consumer the loop never waits for, so it may lag
#: behind under load) keeps taking in its queued inputs after the stop until none came for that long
def drain_inputs(ex, nodes, timeout_s: float = DRAIN_TIMEOUT_S) -> None:
    lagging = [n for n in nodes if getattr(n, "drain_idle_s", None)]
    if not lagging:
        return
    end = time.monotonic() + timeout_s
    idle = max(n.drain_idle_s for n in lagging)
    while time.monotonic() < end and any(time.monotonic() - n.last_input < idle for n in lagging):
        ex.spin_until_future_complete(rclpy.task.Future(), timeout_sec=0.02)


#: longest single wait of the executor in :func:`spin_until_done` (s)
SPIN_WAIT_S = 1.0


def spin_until_done(ex, node, future, should_stop, poll: float = 0.05) -> None:
    """Spin ``ex`` until ``future`` is done or ``should_stop()`` (a signal arrived) turns true.

    rclpy's EventsExecutor keeps ~1 Python object per ``spin_until_future_complete`` call, so the
    executor waits for up to :data:`SPIN_WAIT_S` per call, and a steady ``poll`` timer on ``node``
    lets Python run the signal handler and completes ``future`` once ``should_stop()`` is true (a
    SIGINT / SIGTERM is seen within ``poll`` s).
    """
    def check():
        if should_stop() and not future.done():
            future.set_result("stopped by a signal")
    timer = steady_timer(node, poll, check)
    try:
        while not should_stop() and not future.done():
            ex.spin_until_future_complete(future, timeout_sec=SPIN_WAIT_S)
    finally:
        node.destroy_timer(timer)


def run_node(factory, args=None, *, poll=0.05) -> int:
    """Init rclpy, build the node with ``factory()``, spin until signalled or ``node.finished``.

    Returns the process exit status: 0 on a clean stop, ``node.exit_code`` if the node set one,
    2 if it could not start (the reason is printed on stderr, nothing half-started stays): bad or
    unknown parameters, a bad scenario.
    """
    return run_nodes([factory], args, poll=poll)


def run_nodes(factories, args=None, *, poll=0.05) -> int:
    """Several nodes in one process on one executor (a composed loop); as :func:`run_node`.

    The run ends when any node completes the shared ``finish_future`` (the plant does at the end of
    its run) or on SIGINT/SIGTERM; the exit status is the first non-zero ``exit_code``.
    """
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stopper = Stopper()
    nodes = []
    try:
        try:
            for factory in factories:
                node = factory()
                nodes.append(node)
                if hasattr(node, "check_unknown_parameters"):
                    node.check_unknown_parameters()
        except (StartupError, VtolftError) as exc:
            print(f"[vtolft] cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        ex = make_executor()
        future = rclpy.task.Future()
        for node in nodes:
            ex.add_node(node)
            node.finish_future = future
        blocked = None
        try:
            spin_until_done(ex, nodes[0], future, lambda: stopper.stop, poll)
        except PublishBlocked as exc:   # a stalled subscriber: say so in one line instead of a traceback
            blocked = exc
            print(f"[vtolft] {nodes[0].get_name() if len(nodes) == 1 else 'loop'}: {exc}", file=sys.stderr,
                  flush=True)
        if blocked is None:
            try:
                drain_inputs(ex, nodes)
            except PublishBlocked as exc:
                blocked = exc
        code = next((int(getattr(n, "exit_code", 0)) for n in nodes if getattr(n, "exit_code", 0)), 0)
        if blocked is not None and not code:
            code = 4
        for node in nodes:
            if hasattr(node, "on_shutdown"):
                node.on_shutdown()
        budget = float(nodes[0].get_parameter("drain_timeout").value) \
            if nodes and nodes[0].has_parameter("drain_timeout") else DRAIN_TIMEOUT_S
        end = time.monotonic() + budget
        rec_pid = recorder_pid(nodes[0]) if nodes else 0
        # ros2 launch sends SIGINT, then SIGTERM (after sigterm_timeout) and SIGKILL: a SIGTERM that
        # arrives while draining ends the drain, so the node still exits cleanly (vtolft run only
        # ever sends SIGINT to its nodes and lets them drain)
        terms = stopper.terms
        for node in nodes:
            if not process_alive(rec_pid):
                print(f"[vtolft] {node.get_name()}: the recorder (pid {rec_pid}) is gone: not waiting for its "
                      "acknowledgements", file=sys.stderr, flush=True)
                break
            if not drain_publishers(node, max(0.1, end - time.monotonic()), lambda: process_alive(rec_pid),
                                    abort=lambda: stopper.terms > terms) and process_alive(rec_pid):
                print(f"[vtolft] {node.get_name()}: stopped before the recorder acknowledged everything it published "
                      f"(drain_timeout {budget:g} s): the bag lacks its last messages", file=sys.stderr, flush=True)
                code = code or NODE_EXIT_NOT_ACKNOWLEDGED
        return code
    finally:
        for node in nodes:
            with suppress(Exception):
                node.destroy_node()
        with suppress(Exception):
            rclpy.shutdown()



# ------------------------------------------------------------------------------------------------
# odometry without the deserialisation cost

class _NS:
    """A plain attribute holder (cheaper than a message object)."""
    __slots__ = ("__dict__",)

    def __init__(self, **kw):
        self.__dict__.update(kw)


def fast_odometry(data):
    """An object with Odometry's attribute layout for the fields the controllers read, straight from
    the CDR bytes (~3 us instead of ~36 us for rclpy's deserialisation); None if the bytes are not
    the expected layout (the caller then deserialises normally)."""
    try:
        t_ns, (p, q, vb, w) = parse_odometry(data)
    except (CdrError, Exception):
        return None
    if t_ns < 0:
        return None
    return _NS(header=_stamp_ns_obj(t_ns),
               pose=_NS(pose=_NS(position=_NS(x=p[0], y=p[1], z=p[2]),
                                 orientation=_NS(w=q[0], x=q[1], y=q[2], z=q[3]))),
               twist=_NS(twist=_NS(linear=_NS(x=vb[0], y=vb[1], z=vb[2]), angular=_NS(x=w[0], y=w[1], z=w[2]))))


def _decode_slow(node, data, msg_type, topic):
    """rclpy's deserialisation of bytes the fast readers do not take (big-endian, corrupt); None if
    undecodable (counted as a rejected input of ``topic``)."""
    from rclpy.serialization import deserialize_message
    try:
        return deserialize_message(data, msg_type)
    except Exception as exc:
        guard = getattr(node, "guard", None)
        if guard is not None:
            guard.reject(topic, f"undecodable message ({exc})", "")
        return None


def subscribe_odometry(node, callback, rate_hz: float, qos=None):
    """Subscribe to ``odometry`` serialized; in lockstep skip, undecoded, the stamps that are not one
    of this node's ticks (the plant publishes odometry at 280 Hz for a 120 Hz and a 200 Hz loop),
    and decode the rest with the fast CDR reader. ``callback`` gets an Odometry-like object."""
    from nav_msgs.msg import Odometry
    stamp_struct = STAMP
    lockstep = node.mode == "lockstep"

    def on_raw(data):
        if lockstep and len(data) >= 12:
            sec, nsec = stamp_struct.unpack_from(data, 4)
            if not is_tick(sec * 1_000_000_000 + nsec, rate_hz):
                return
        msg = fast_odometry(data)
        if msg is None:
            msg = _decode_slow(node, data, Odometry, "odometry")
            if msg is None:   # undecodable bytes: counted, the last good state stays
                return
        callback(msg)

    return node.create_subscription(Odometry, "odometry", on_raw, qos or LOOP_QOS, raw=True)


# ------------------------------------------------------------------------------------------------
# the other loop inputs without the deserialisation cost

def _stamp_ns_obj(t_ns):
    return _NS(stamp=_NS(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000))


def _fast_quaternion_stamped(data):
    t_ns, (w, x, y, z) = parse_quaternion_stamped(data)
    return _NS(header=_stamp_ns_obj(t_ns), quaternion=_NS(w=w, x=x, y=y, z=z))


def _fast_vector3_stamped(data):
    t_ns, (x, y, z) = parse_vector3_stamped(data)
    return _NS(header=_stamp_ns_obj(t_ns), vector=_NS(x=x, y=y, z=z))


def _fast_joint_state_effort(data):
    t_ns, effort = parse_joint_state_effort(data)
    return _NS(header=_stamp_ns_obj(t_ns), effort=effort)


#: fast readers of the loop's critical-path inputs (the fields their handlers read)
FAST_READERS = {"geometry_msgs/msg/QuaternionStamped": _fast_quaternion_stamped,
                "geometry_msgs/msg/Vector3Stamped": _fast_vector3_stamped,
                "sensor_msgs/msg/JointState": _fast_joint_state_effort}


def subscribe_fast(node, msg_type, topic: str, callback, qos=None):
    """Subscribe serialized and hand ``callback`` an object with the message's attribute layout for
    the fields the loop's handlers read (stamp, quaternion / vector / effort), parsed straight from
    the CDR bytes (1-2 us instead of 10-15 us for rclpy's conversion). Bytes of another layout
    (big-endian, corrupt) are deserialized normally; undecodable ones are counted as rejected input."""
    name = f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"
    fast = FAST_READERS[name]

    def on_raw(data):
        try:
            msg = fast(data)
        except (CdrError, ValueError, TypeError):
            msg = _decode_slow(node, data, msg_type, topic)
            if msg is None:
                return
        callback(msg)

    return node.create_subscription(msg_type, topic, on_raw, qos or LOOP_QOS, raw=True)
