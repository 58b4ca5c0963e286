"""Composed lockstep loop: the three real nodes in one process on one executor (optionally the recorder too).

``python -m vtolft_ros.bench.composed --params PARAMS.yaml --events EVENTS.json [--ns /vtol] [--record]``

The nodes are the unchanged :class:`PositionControllerNode`, :class:`AttitudeControllerNode` and
:class:`PlantSimulatorNode`; they read their parameters from the one params file given as a
global ``--ros-args --params-file`` (its ``/**`` section applies to every node, and a node ignores
the overrides it does not declare). With ``--record`` the recorder node runs in the same
process and executor and writes the bag (per-topic counts in the end line). A small in-process
orchestrator node plays the scenario's
fault and wind schedule on ``fault`` / ``wind`` as ``vtolft run`` does (on each ``/clock``). The
messages still go through the RMW (same QoS, same executor type) but never leave the process.

Prints ``COMPOSED_END {json}``: the plant's end reason and sim time, and the real-time factor of
the loop proper (sim time between the first and the last ``/clock`` over the wall time between them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vtolft_ros.bench.composed")
    ap.add_argument("--params", required=True, help="params file of the plant (recorder_present false)")
    ap.add_argument("--events", required=True, help="JSON list of [t, 'fault'|'wind', values]")
    ap.add_argument("--ns", default="/vtol")
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--record", action="store_true",
                    help="also run the recorder (vtolft_ros.bag.recorder.RecorderNode) in this process; its "
                         "parameters come from the /<ns>/vtolft_recorder section of the params file")
    a = ap.parse_args(argv)

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from ..nodes.attitude_controller import AttitudeControllerNode
    from ..nodes.common import LOOP_QOS, make_executor
    from ..nodes.plant_simulator import PlantSimulatorNode
    from ..nodes.position_controller import PositionControllerNode
    from ..orchestrate import SchedulePlayer

    with open(a.events) as fh:
        events = [tuple(e) for e in json.load(fh)]
    rclpy.init(args=[sys.argv[0], "--ros-args", "--params-file", a.params, "-r", f"__ns:={a.ns}"],
               signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    code = 0
    try:
        orch = rclpy.create_node("bench_orchestrator", namespace=a.ns, enable_rosout=False,
                                 start_parameter_services=False)
        nodes.append(orch)
        player = SchedulePlayer(orch, events)
        st = {"t": -1.0, "first": None, "last": None}

        def pump():
            # the t = 0 inputs go out as soon as the plant hears us, /clock or not (as vtolft run)
            if player.matched():
                player.play(st["t"])

        def on_clock(m):
            t = m.clock.sec + m.clock.nanosec * 1e-9
            now = time.perf_counter()
            if st["first"] is None:
                st["first"] = (t, now)
            st["last"] = (t, now)
            st["t"] = t
            pump()

        orch.create_subscription(Clock, "/clock", on_clock, LOOP_QOS)
        from rclpy.clock import Clock as RClock, ClockType
        orch.create_timer(0.02, pump, clock=RClock(clock_type=ClockType.STEADY_TIME))
        rec = None
        if a.record:
            from ..bag.recorder import RecorderNode
            rec = RecorderNode()
            nodes.append(rec.node)
            orch.create_timer(0.1, rec.writer.maybe_flush, clock=RClock(clock_type=ClockType.STEADY_TIME))
        pos = PositionControllerNode()
        nodes.append(pos)
        att = AttitudeControllerNode()
        nodes.append(att)
        plant = PlantSimulatorNode()
        nodes.append(plant)
        ex = make_executor()
        for n in nodes:
            ex.add_node(n)
        future = rclpy.task.Future()
        plant.finish_future = future
        deadline = time.monotonic() + a.timeout
        while not future.done():
            ex.spin_until_future_complete(future, timeout_sec=0.05)
            if time.monotonic() > deadline:
                print("composed: timed out", file=sys.stderr, flush=True)
                code = 3
                break
        # before the process (and with it the publishers' unacknowledged history) goes away, wait until
        # every reliable sample reached its readers: an external recorder may lag behind the loop, and
        # what it has not acknowledged dies with the writer (measured: 2241 of 10400 messages lost
        # without this wait). ack_wait_s is not the recorder's lag: acknowledgements follow the
        # writer's heartbeats, so the wait lasts up to a heartbeat period even with nothing missing.
        from rclpy.duration import Duration
        acked = True
        t_ack = time.perf_counter()
        for n in nodes:
            for pub in list(n.publishers):
                acked = pub.wait_for_all_acked(Duration(seconds=5.0)) and acked
        t_ack = time.perf_counter() - t_ack
        counts = None
        if rec is not None:
            # as vtolft run: let the recorder take in the last messages, then close the bag
            end = time.monotonic() + 1.0
            idle = rclpy.task.Future()
            while time.monotonic() < end:
                ex.spin_until_future_complete(idle, timeout_sec=0.05)
            counts = rec.finish()
        first, last = st["first"], st["last"]
        rtf = window = None
        if first and last and last[1] > first[1]:
            rtf = (last[0] - first[0]) / (last[1] - first[1])
            window = [first[1], last[1], last[0] - first[0]]
        print("COMPOSED_END " + json.dumps({"end_reason": future.result() if future.done() else "timeout",
                                            "t": plant.k * plant.dt, "real_time_factor": rtf, "window": window,
                                            "mt_position_us": pos.timer_stats.values()["compute_time_mean_us"],
                                            "mt_attitude_us": att.stats.values()["compute_time_mean_us"],
                                            "recorded": counts, "all_acked": acked, "ack_wait_s": t_ack}),
              flush=True)
    finally:
        for n in nodes:
            try:
                n.destroy_node()
            except Exception:
                pass
        try:
            rclpy.shutdown()
        except Exception:
            pass
    return code


if __name__ == "__main__":
    sys.exit(main())
