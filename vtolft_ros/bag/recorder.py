# SPDX-License-Identifier: Apache-2.0
"""``recorder``: record topics to a rosbag2 MCAP bag, as ``ros2 bag record -s mcap`` would.

Run as ``ros2 run vtolft_ros recorder --ros-args -p output:=runs/x/bag`` or
``python -m vtolft_ros.bag.recorder --ros-args -p output:=... -p topics:="[/vtol/odometry, /clock]"``.

Parameters: :class:`vtolft_ros.core.params.RecorderOptions` (``output`` required; ``topics``, ``types``,
``namespace``, ``qos_depth``, ``flush_interval``, ``foxglove_port``: units, defaults and ranges there).
Subscriptions are always reliable; volatile except the latched contract topics such as ``fault_active``,
which are transient local. Keep-all (``qos_depth`` 0) means a recorder that falls behind (CPU contention)
makes DDS hold and resend samples instead of overwriting them, so nothing is lost as long as the
publishers' own history holds them; with keep_last N a backlog of more than N samples per topic is
silently dropped. ``foxglove_port`` serves every topic live over the Foxglove WebSocket protocol on
127.0.0.1 (the raw CDR it records, with the bag's ros2msg schemas; ``vtolft run --foxglove``).

Messages are taken as serialized bytes (``raw=True``, never deserialized). Log (receive) time is the
node clock: with ``use_sim_time:=true`` that is ``/clock`` time (0 until the first ``/clock``). When
``/clock`` is recorded, the recorder's time is the later of that clock and the last ``/clock`` it took
itself (its reliable keep-all subscription, handled in receive order with the data; rclpy's time source
is best effort with depth 1 and, taking a backlog, lagged the data by 1-3 s under load). With sim time,
a message starting with a ``std_msgs/Header`` stamped within 10 s of that time is logged at its stamp:
the lockstep plant sends ``/clock`` at 40 Hz (as ``ros2 bag play`` does) and a recorder that lags the
loop receives messages after its clock passed their stamps, so this keeps 200 Hz messages apart on the
bag's timeline, whatever the lag. Stamps further away, and unstamped messages, keep the receive time.
Publish time is the middleware's send (source) timestamp, wall clock, as rosbag2 writes it since Jazzy
(ros2/rosbag2#1531); the receive time where the middleware gives none. It orders the publications of
one stamp even where a second publisher's copy was received first (the analysis keeps the first
*published* message of a stamp).

The recorder spins with :class:`TakeAllSpinner`. A topic's channel is created when its first message
arrives, with the QoS profiles its publishers offer then (as rosbag2 does); topics that never received a
message are added at the end with no offered profiles (``[]``).

Once every subscription exists it publishes state ``ready`` on the latched ``recorder/status``
(``diagnostic_msgs/msg/DiagnosticStatus``, :data:`vtolft_ros.topics.RECORDER_STATUS`, under the node's
namespace; what an orchestrator waits for) and logs ``recorder ready ...`` on stdout. SIGINT/SIGTERM take
what the middleware already received, finish the bag (``.part`` renamed, ``metadata.yaml`` written), print
per-topic counts and exit 0 (2 for a bad parameter, 1 for an unexpected failure). SIGKILL leaves
``<name>_0.mcap.part`` readable by :mod:`vtolft_ros.bag.reader` (all but the last ``flush_interval``);
:func:`vtolft_ros.bag.writer.write_metadata_from_mcap` turns it into a normal bag.
"""

from __future__ import annotations

import importlib
import signal
import sys
import traceback
from contextlib import ExitStack, suppress
from typing import Any

from vtolft_ros import topics as contract
from vtolft_ros.bag.writer import BagWriter, INFINITE_NS, qos_profile, qos_profiles_yaml
from vtolft_ros.errors import BagError, VtolftError
from vtolft_ros.wire import STAMP

__all__ = ["main", "RecorderNode", "TakeAllSpinner", "qos_profiles_yaml_from_endpoints"]

_SPIN_TIMEOUT_S = 0.1
#: most messages one wake-up of the spinner takes from one subscription (then the main loop flushes and
#: checks for a signal)
_DRAIN_MAX = 5000


#: with sim time, a stamped message whose header stamp is within this of the recorder's clock, ahead or behind,
#: is logged at its stamp (the module docstring says why; wide enough for the 1-3 s clock stalls measured under load)
REFINE_WINDOW_NS = 10_000_000_000
CLOCK_TOPIC = "/clock"


def _has_header(cls: Any) -> bool:
    """True if the message type starts with a ``std_msgs/Header`` (its stamp is the first CDR field)."""
    try:
        fields = cls.get_fields_and_field_types()
    except AttributeError:
        return False
    first = next(iter(fields.items()), (None, None))
    return first == ("header", "std_msgs/Header")


def _msg_class(type_name: str) -> Any:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise BagError(f"message type {type_name!r} is not of the form pkg/msg/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError) as e:
        raise BagError(f"cannot import the Python class of {type_name!r} ({e}); install its message package "
                       f"(ros-jazzy-{parts[0].replace('_', '-')}) in this environment") from e


def _policy_name(value: Any) -> str:
    name = getattr(value, "name", str(value))
    return name.lower()


def _ns(duration: Any) -> int:
    ns = int(getattr(duration, "nanoseconds", 0))
    return min(max(ns, 0), INFINITE_NS)


def qos_profiles_yaml_from_endpoints(infos: list[Any]) -> str:
    """``offered_qos_profiles`` string for the rclpy ``TopicEndpointInfo`` list of a topic's publishers."""
    profiles = []
    for info in infos:
        q = info.qos_profile
        try:
            profiles.append(qos_profile(
                depth=int(q.depth), history=_policy_name(q.history), reliability=_policy_name(q.reliability),
                durability=_policy_name(q.durability), deadline_ns=_ns(q.deadline), lifespan_ns=_ns(q.lifespan),
                liveliness=_policy_name(q.liveliness), liveliness_lease_duration_ns=_ns(q.liveliness_lease_duration),
                avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions)))
        except (BagError, AttributeError, TypeError, ValueError):
            continue
    return qos_profiles_yaml(*profiles) if profiles else "[]"


class RecorderNode:
    """Wraps an rclpy node subscribing (raw) to each topic and writing to a :class:`BagWriter`."""

    def __init__(self) -> None:
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from vtolft_ros.core import params as P
        # publishes only its latched status: no /rosout, no parameter services (parameters come from --ros-args)
        self.node = n = Node("vtolft_recorder", enable_rosout=False, start_parameter_services=False)
        # its options from the parameter schema (core.params.RecorderOptions: units, descriptions, ranges)
        for name, m in P.describe_options(P.RecorderOptions).items():
            pd = ParameterDescriptor(description=m["description"] + (f" [{m['unit']}]" if m["unit"] else ""),
                                     read_only=True)
            default = m["default"]
            n.declare_parameter(name, Parameter.Type.STRING_ARRAY if isinstance(default, tuple) else default, pd)
        try:
            P.make_group(P.RecorderOptions, {k: n.get_parameter(k).value for k in
                                               ("namespace", "qos_depth", "flush_interval", "foxglove_port")})
        except VtolftError as exc:
            raise BagError(f"parameter {exc}") from None

        output = str(n.get_parameter("output").value or "")
        if not output:
            raise BagError("parameter 'output' is required: pass --ros-args -p output:=<bag directory>")
        namespace = str(n.get_parameter("namespace").value or contract.DEFAULT_NAMESPACE)
        topics = self._string_array("topics")
        types = self._string_array("types")
        by_abs = {contract.resolve(t, namespace): t.type for t in contract.ALL_TOPICS}
        if topics is None:
            topics = list(by_abs)
        if not topics:
            raise BagError("parameter 'topics' is empty; give at least one absolute topic name")
        if types is not None and len(types) != len(topics):
            raise BagError(f"parameter 'types' has {len(types)} entries but 'topics' has {len(topics)}; give one "
                           "type per topic (or omit 'types')")
        rel_types = {t.name: t.type for t in contract.ALL_TOPICS}
        self.topic_types: dict[str, str] = {}
        for i, topic in enumerate(topics):
            if not topic.startswith("/"):
                raise BagError(f"topic {topic!r} in parameter 'topics' is not absolute; write it with its namespace, "
                               f"e.g. {contract.resolve(contract.ODOMETRY, namespace)!r}")
            if types is not None:
                type_name = types[i]
            elif topic in by_abs:
                type_name = by_abs[topic]
            else:  # a contract topic under another namespace, e.g. /uav2/odometry
                matches = sorted((name for name in rel_types if not name.startswith("/")
                                  and topic.endswith("/" + name)), key=len, reverse=True)
                if not matches:
                    raise BagError(f"no type known for topic {topic!r}: it is not in vtolft_ros.topics; pass its "
                                   "type in parameter 'types' (one per topic)")
                type_name = rel_types[matches[0]]
            self.topic_types[topic] = type_name

        depth = int(n.get_parameter("qos_depth").value)         # (ranges checked above: >= 0, > 0 s)
        flush = float(n.get_parameter("flush_interval").value)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_ALL if depth == 0 else HistoryPolicy.KEEP_LAST,
            depth=max(depth, 1), reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

        # latched state (fault_active): transient local, so a recorder started late still gets the value in force
        latched_qos = QoSProfile(history=qos.history, depth=qos.depth, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        classes = {topic: _msg_class(ty) for topic, ty in self.topic_types.items()}
        self.writer = BagWriter(output, flush_interval_s=flush)
        self._clock = n.get_clock()
        self._sim_time = bool(n.get_parameter("use_sim_time").value)
        #: with sim time and /clock recorded: the last /clock this recorder took (ns; None: none yet); the
        #: recorder's time is the later of it and the node's clock (see the module docstring)
        self._clock_ns: int | None = None
        self._own_clock = self._sim_time and CLOCK_TOPIC in self.topic_types
        self._subs = []
        self._fox_server, self._fox = None, {}
        port = int(n.get_parameter("foxglove_port").value)
        if port:
            self._start_foxglove(port)
        for topic, cls in classes.items():
            q = latched_qos if contract.is_latched(topic, namespace) else qos
            self._subs.append(n.create_subscription(cls, topic, self._callback_for(topic, cls), q, raw=True))

    def publish_ready(self) -> None:
        """State ``ready`` on the latched ``recorder/status`` (reliable, transient local, keep last 1)."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from vtolft_ros.nodes.convert import status
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST, depth=1)
        self._status_pub = self.node.create_publisher(DiagnosticStatus, contract.RECORDER_STATUS.name, qos)
        values = contract.status_values({"state": contract.READY, "topics": len(self.topic_types),
                                         "output": str(self.writer.path)})
        self._status_pub.publish(status("vtolft/recorder", 0, f"recording {len(self.topic_types)} topics to "
                                        f"{self.writer.path}", values))

    def _start_foxglove(self, port: int) -> None:
        """Serve every recorded topic live over the Foxglove WebSocket protocol on 127.0.0.1:``port``.

        The same raw CDR bytes that go into the bag are logged to a channel per topic, with the same
        ``ros2msg`` schema (definition with dependencies) as the bag's: nothing is re-encoded.
        """
        import foxglove

        from vtolft_ros.bag.msgdefs import message_definition, normalize_type_name
        try:
            self._fox_server = foxglove.start_server(name="vtolft_ros", host="127.0.0.1", port=port)
        except Exception as exc:   # port taken, ...
            raise BagError(f"cannot serve the Foxglove live view on 127.0.0.1:{port} ({exc}); choose another "
                           "port") from None
        for topic, type_name in self.topic_types.items():
            schema = foxglove.Schema(name=normalize_type_name(type_name), encoding="ros2msg",
                                     data=message_definition(type_name).encode())
            self._fox[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr")
        print(f"foxglove live view: ws://127.0.0.1:{self._fox_server.port}", flush=True)

    def _string_array(self, name: str) -> list[str] | None:
        from rclpy.exceptions import ParameterUninitializedException

        try:
            value = self.node.get_parameter(name).value
        except ParameterUninitializedException:
            return None
        return None if value is None else [str(v) for v in value]

    def _callback_for(self, topic: str, cls: Any):
        """The subscription's callback(data, info): writes the CDR bytes with their log and send times."""
        writer, type_name = self.writer, self.topic_types[topic]
        handle = self._clock.handle           # Clock.now() without building a Time object per message
        refine = self._sim_time and _has_header(cls)
        unpack_stamp = STAMP.unpack_from
        fox = self._fox.get(topic)

        is_clock = topic == CLOCK_TOPIC and self._own_clock

        def callback(data: bytes, info: Any) -> None:
            if is_clock and len(data) >= 12:     # rosgraph_msgs/Clock: builtin_interfaces/Time at byte 4
                sec, nsec = unpack_stamp(data, 4)
                self._clock_ns = sec * 1_000_000_000 + nsec
            with handle:
                now = handle.get_now().nanoseconds
            if self._own_clock and self._clock_ns is not None and self._clock_ns > now:
                now = self._clock_ns
            if refine and len(data) >= 12 and data[1] == 1:   # little-endian CDR: the header stamp at byte 4
                sec, nsec = unpack_stamp(data, 4)
                ahead = sec * 1_000_000_000 + nsec - now
                if -REFINE_WINDOW_NS < ahead < REFINE_WINDOW_NS:
                    now += ahead
            if not writer.has_topic(topic):
                qos = "[]"     # if the graph query fails: record without offered QoS rather than drop data
                with suppress(Exception):
                    qos = qos_profiles_yaml_from_endpoints(self.node.get_publishers_info_by_topic(topic))
                writer.add_topic(topic, type_name, qos)
                print(f"first message on {topic}", flush=True)     # once per topic: the log shows what arrived
            log_ns = max(now, 0)
            sent = info.get("source_timestamp") if info else None
            writer.write(topic, data, log_ns, sent if sent and sent > 0 else log_ns)
            if fox is not None:
                fox.log(data, log_time=log_ns)

        return callback

    def finish(self) -> dict[str, int]:
        """Stop receiving, add never-published topics, close the bag; returns per-topic counts."""
        for sub in self._subs:
            with suppress(Exception):
                self.node.destroy_subscription(sub)
        self._subs = []
        if self._fox_server is not None:
            with suppress(Exception):
                self._fox_server.stop()
            self._fox_server = None
        for topic, type_name in self.topic_types.items():
            if not self.writer.has_topic(topic):
                self.writer.add_topic(topic, type_name, "[]")
        self.writer.close()
        counts = self.writer.message_counts
        return {t: counts.get(t, 0) for t in self.topic_types}


class TakeAllSpinner:
    """The recorder's executor: wait on the node's subscriptions, take *everything* queued on all of them
    (up to ``_DRAIN_MAX`` per subscription and wake-up) with the message info, and hand it to the
    callbacks in the order the middleware received it. Non-raw subscriptions (the node's ``/clock``
    time source) get the deserialized message.

    rclpy's EventsExecutor cannot pass the message info (the send timestamps) to raw subscriptions, and
    its SingleThreadedExecutor runs one callback per wake-up through its task machinery (~0.1-0.4 ms
    each: the recorder fell behind under load); rclpy's wait set and ``take_message`` cost a few us.
    """

    def __init__(self, node: Any, context: Any) -> None:
        from rclpy.exceptions import InvalidHandle
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self._rclpy = rclpy_implementation
        self._invalid = InvalidHandle
        self.node = node
        self.context = context

    def spin_once(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for messages; take what is queued; returns how many were taken."""
        InvalidHandle = self._invalid
        subs = []
        with ExitStack() as stack:
            for sub in self.node.subscriptions:
                try:
                    stack.enter_context(sub.handle)
                except InvalidHandle:
                    continue
                subs.append(sub)
            if not subs:
                return 0
            stack.enter_context(self.context.handle)
            ws = self._rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, self.context.handle)
            ws.clear_entities()
            for sub in subs:
                ws.add_subscription(sub.handle)
            ws.wait(max(int(timeout_s * 1e9), 0))
            ready = set(ws.get_ready_entities("subscription"))
        if not ready:
            return 0
        # everything queued, then handled in the order the middleware received it (its receive timestamp):
        # the node's /clock (the time source, one of these subscriptions) advances with the data it stamps,
        # whatever the backlog of each topic
        batch: list[tuple[int, int, Any, Any, Any]] = []
        for sub in subs:
            self._take(sub, batch)
        batch.sort(key=lambda e: (e[0], e[1]))
        for _recv, _n, sub, msg, info in batch:
            if sub.raw:      # the recorder's own subscriptions take (data, info); the time source takes msg
                sub.callback(msg, info)
            else:
                sub.callback(msg)
        return len(batch)

    @staticmethod
    def _take(sub: Any, batch: list) -> None:
        handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
        for _ in range(_DRAIN_MAX):
            try:
                with handle:
                    got = handle.take_message(msg_type, raw)
            except Exception:   # destroyed meanwhile (finish)
                return
            if got is None:
                return
            info = got[1]
            batch.append(((info.get("received_timestamp") or 0) if info else 0, len(batch), sub, got[0], info))


def _close_quietly(rec: RecorderNode | None) -> None:
    if rec is not None:
        with suppress(Exception):
            rec.writer.close()


def main(args: list[str] | None = None) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    from vtolft_ros.memtrace import fixed_mmap_threshold

    # chunk-sized buffers (0.1-1 MB, a different size every flush) straight from the OS and back: with
    # glibc's dynamic threshold the heap kept the largest chunk's copies ever made (RSS steps of ~0.4 MB)
    fixed_mmap_threshold()
    argv = sys.argv if args is None else args
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = Future()

    def on_signal(signum: int, _frame: Any) -> None:
        if not stop.done():
            stop.set_result(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rec = None
    code = 0
    try:
        rec = RecorderNode()
        spinner = TakeAllSpinner(rec.node, rclpy.get_default_context())
        # VTOLFT_RT_PRIORITY / VTOLFT_RT_CPU: the same optional scheduling as the loop's nodes (a SCHED_FIFO
        # loop beside a normal-priority recorder starves it: unacknowledged samples pile up in the writers)
        from vtolft_ros.nodes.realtime import scheduling_from_env
        sched = scheduling_from_env()
        if sched:
            print(f"recorder scheduling: {sched}", flush=True)
        rec.publish_ready()
        print(f"recorder ready: {len(rec.topic_types)} topics -> {rec.writer.path}", flush=True)
        while not stop.done() and rclpy.ok():
            spinner.spin_once(_SPIN_TIMEOUT_S)
            rec.writer.maybe_flush()
        # stopped: first take what the middleware already received (nothing that arrived is lost)
        while rclpy.ok() and spinner.spin_once(0.0):
            pass
        counts = rec.finish()
        total = sum(counts.values())
        for topic, c in counts.items():
            print(f"recorded {c:8d}  {topic}", flush=True)
        print(f"recorder finished: {total} messages in {rec.writer.path}", flush=True)
    except VtolftError as e:
        print(f"recorder error: {e}", file=sys.stderr, flush=True)
        code = 2
        _close_quietly(rec)
    except Exception:
        traceback.print_exc()
        print("recorder error: unexpected failure (traceback above); the bag was closed with what was received",
              file=sys.stderr, flush=True)
        code = 1
        _close_quietly(rec)
    finally:
        if rec is not None:
            with suppress(Exception):
                rec.node.destroy_node()
        rclpy.try_shutdown()
        # the handlers stay until the process exits: a signal during the DDS teardown (ros2 launch
        # escalating to SIGTERM on a loaded machine) must not kill it after the bag is complete
        if args is not None:     # called in-process (tests): give the caller its handlers back
            for s, h in old.items():
                signal.signal(s, h)
    return code


if __name__ == "__main__":
    sys.exit(main())
