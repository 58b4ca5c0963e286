# SPDX-License-Identifier: Apache-2.0
"""scenario_player node: plays a scenario's fault/wind schedule on the real topics at sim time.

``ros2 run vtolft_ros scenario_player --ros-args -p scenario:=case2 -p readers:=2 -r __ns:=/vtol``
(``launch/sim.launch.py`` starts it). It subscribes to ``/clock`` and publishes each scheduled
event of the scenario (steps, and ramps as steps of 0.05 s) on ``fault`` (Float64MultiArray, v_i)
and ``wind`` (Vector3Stamped, mean wind, m/s, world) once the sim time reaches it; the t = 0 events
as soon as ``readers`` subscribers (the plant, plus the recorder if one runs) hear both topics.
The events are :class:`vtolft_ros.orchestrate.SchedulePlayer`'s, the same code `vtolft run` plays
in-process. In lockstep the plant holds at each scheduled time until the inputs for it have
arrived (its input barriers, given by the launch file), so they act at exactly the scheduled step,
as in `vtolft sim`. It keeps running (idle) after the last event, until SIGINT.

Parameters: ``scenario`` (bundled name or YAML path), ``readers`` (int, default 1).
"""

from __future__ import annotations

import sys

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from ..core.scenario import load_scenario
from ..errors import VtolftError
from .common import LOOP_QOS, StartupError, run_node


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
        from ..orchestrate import SchedulePlayer, schedule_plan
        events, _barriers = schedule_plan(sc)
        self.player = SchedulePlayer(self, events)
        self.t = -1.0
        self.ready = False
        self.create_subscription(ClockMsg, "/clock", self.on_clock, LOOP_QOS)
        self._poll = self.create_timer(0.02, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"scenario {sc.name}: {len(events)} fault/wind events to play")

    def poll(self):
        if not self.ready and self.player.matched(self.readers):
            self.ready = True
        if self.ready:
            self._play()
            if self.player.next >= len(self.player.events):
                self._poll.cancel()

    def on_clock(self, msg):
        # play what is due at once: in lockstep the plant holds at each scheduled time until it arrives
        self.t = msg.clock.sec + msg.clock.nanosec * 1e-9
        if not self.ready and self.player.matched(self.readers):
            self.ready = True
        if self.ready:
            self._play()

    def _play(self):
        n = self.player.play(self.t)
        if n:
            self.get_logger().debug(f"t = {max(self.t, 0.0):.3f} s: played {n} scheduled input(s)")
            if self.player.next >= len(self.player.events):
                self.get_logger().info(f"all {len(self.player.events)} scheduled inputs played")


def main(args=None) -> int:
    return run_node(ScenarioPlayerNode, args)


if __name__ == "__main__":
    sys.exit(main())
