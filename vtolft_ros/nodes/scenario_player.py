# SPDX-License-Identifier: Apache-2.0
"""scenario_player node: plays a scenario's fault/wind schedule on the real topics at sim time.

``ros2 run vtolft_ros scenario_player --ros-args -p scenario:=case2 -p readers:=2 -r __ns:=/vtol``
(``launch/sim.launch.py`` starts it). It subscribes to ``/clock`` and publishes each scheduled
event of the scenario (steps, and ramps as steps of 0.05 s) on ``fault`` (Float64MultiArray, v_i)
and ``wind`` (Vector3Stamped, mean wind, m/s, world) once the sim time reaches it; the t = 0 events
as soon as ``readers`` subscribers (the plant, plus the recorder if one runs) hear both topics.
The events are :class:`SchedulePlayer`'s (below), the same code `vtolft run` plays
in-process. In lockstep the plant holds at each scheduled time until the inputs for it have
arrived (its input barriers, given by the launch file), so they act at exactly the scheduled step,
as in `vtolft sim`. It keeps running (idle) after the last event, until SIGINT.

Parameters: ``scenario`` (bundled name or YAML path), ``readers`` (int, default 1).
"""

from __future__ import annotations

import sys

from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from .. import wire
from ..core.scenario import load_scenario
from ..core.schedule import schedule_plan
from ..errors import VtolftError
from .common import LOOP_QOS, StartupError, run_node, steady_timer
from .guard import SCHEDULE_MARK, SCHEDULE_WIND_FRAME


class SchedulePlayer:
    """Plays a scenario's fault/wind events (``schedule_plan``) on the real ``fault`` and ``wind``
    topics of ``node``: each event once the sim time reaches it, the t = 0 ones as soon as called
    (the plant holds at each event's time until they arrive: its input barriers)."""

    def __init__(self, node, events, qos=None):
        # the schedule marker: only marked messages count towards the plant's lockstep input barriers
        self._fault_msg = lambda data: Float64MultiArray(  # noqa: E731
            layout=MultiArrayLayout(dim=[MultiArrayDimension(label=SCHEDULE_MARK, size=len(data), stride=len(data))]),
            data=data)
        self.pub_fault = node.create_publisher(Float64MultiArray, "fault", qos or LOOP_QOS)
        self.pub_wind = node.create_publisher(Vector3Stamped, "wind", qos or LOOP_QOS)
        self.events = list(events)
        self.next = 0

    def matched(self, readers: int = 1) -> bool:
        """Both topics have at least ``readers`` subscribers (the plant, and the recorder if any)."""
        return (self.pub_fault.get_subscription_count() >= readers
                and self.pub_wind.get_subscription_count() >= readers)

    def play(self, t: float) -> int:
        """Publish every event due at sim time ``t`` (s; < 0 before the first /clock); returns how many."""
        n = 0
        ev = self.events
        while self.next < len(ev) and (ev[self.next][0] <= t + 1e-9 or ev[self.next][0] == 0.0):
            _te, kind, val = ev[self.next]
            if kind == "fault":
                self.pub_fault.publish(self._fault_msg([float(v) for v in val]))
            else:
                self.pub_wind.publish(wire.vector3_stamped(int(round(max(t, 0.0) * 1e9)), val, SCHEDULE_WIND_FRAME))
            self.next += 1
            n += 1
        return n


class ScenarioPlayerNode(Node):
    def __init__(self, **kw):
        super().__init__("scenario_player", **kw)
        name = self.declare_parameter("scenario", "hover", ParameterDescriptor(
            description="bundled scenario name or scenario YAML path whose fault/wind schedule is played",
            read_only=True)).value
        self.readers = int(self.declare_parameter("readers", 1, ParameterDescriptor(
            description="play once fault and wind have this many subscribers (plant + recorder)",
            read_only=True)).value)
        try:
            sc = load_scenario(name)
        except VtolftError as exc:
            raise StartupError(f"parameter scenario: {exc}") from None
        events, _barriers = schedule_plan(sc)
        self.player = SchedulePlayer(self, events)
        self.t = -1.0
        self.ready = False
        self.create_subscription(ClockMsg, "/clock", self.on_clock, LOOP_QOS)
        self._poll = steady_timer(self, 0.02, self.poll)
        self.get_logger().info(f"scenario {sc.name}: {len(events)} fault/wind events to play")

    def poll(self):
        if self._play() and self.player.next >= len(self.player.events):
            self._poll.cancel()

    def on_clock(self, msg):
        # play what is due at once: in lockstep the plant holds at each scheduled time until it arrives
        self.t = msg.clock.sec + msg.clock.nanosec * 1e-9
        self._play()

    def _play(self) -> bool:
        """Play what is due, once both topics have their readers; False while they have not."""
        if not self.ready and self.player.matched(self.readers):
            self.ready = True
        if not self.ready:
            return False
        n = self.player.play(self.t)
        if n:
            self.get_logger().debug(f"t = {max(self.t, 0.0):.3f} s: played {n} scheduled input(s)")
            if self.player.next >= len(self.player.events):
                self.get_logger().info(f"all {len(self.player.events)} scheduled inputs played")
        return True


def main(args=None) -> int:
    return run_node(ScenarioPlayerNode, args)


if __name__ == "__main__":
    sys.exit(main())
