# SPDX-License-Identifier: Apache-2.0
"""A realtime controller loop: start-up work before the loop timer exists, every period counted (issue 16).

The one start-up overrun of each loop (12-17 ms of CPU in one tick, measured with ``vtolft bench
--only rtcauses``) was the first diagnostics summary importing ``numpy.ma`` for ``np.percentile``
inside a tick. Now :meth:`RealtimeLoop.start` pays the first-call costs, collects and freezes the
start-up heap, and only then does the node create its loop timer; the run's statistics are
untouched by the warm-up and count every tick.
"""

from __future__ import annotations

import gc
import sys

import pytest

from nodekit import ctx, nodes  # noqa: F401  (fixtures)
from vtolft_ros.nodes.attitude_controller import AttitudeControllerNode
from vtolft_ros.nodes.position_controller import PositionControllerNode
from vtolft_ros.nodes.realtime import RealtimeLoop, StepTimer


@pytest.fixture
def gc_restored():
    """The test process's collector as it was (RealtimeLoop.start freezes the heap and disables gc)."""
    was = gc.isenabled()
    yield
    gc.unfreeze()
    if was:
        gc.enable()


def test_warm_up_leaves_nothing_to_import_for_the_first_summary_and_keeps_the_run_statistics(gc_restored):
    stats = StepTimer(1 / 200)
    loop = RealtimeLoop(200.0, 1.0, stats, gc_in_slack=True)
    built = []
    loop.start(warm_up=built.append)
    try:
        assert stats.n == 0 and stats.periods.count == 0 and stats.last_period is None   # the run's own, untouched
        assert built and "run_error_p99_ms" in built[0] and "gc_slack_collections" in built[0]
        assert "numpy.ma" in sys.modules
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        for i in range(5):
            stats.mark_period(i * 0.005)
        before = set(sys.modules)
        vals = stats.values()
        assert set(sys.modules) == before              # the first real summary imports nothing
        assert vals["run_periods"] == 4
    finally:
        loop.stop()


@pytest.mark.parametrize("cls", [PositionControllerNode, AttitudeControllerNode])
def test_start_up_collection_and_freeze_happen_before_the_loop_timer_exists(nodes, cls, gc_restored):
    n = nodes(cls, mode="realtime")
    seen = {}
    real_create = n.create_loop_timer

    def create_loop_timer(rate, callback):
        # what the process looks like when the loop timer is created (its first tick comes one period later)
        seen.update(gc_enabled=gc.isenabled(), frozen=gc.get_freeze_count(), ma="numpy.ma" in sys.modules,
                    collector_active=n.rt.collector.active, ticks=n.stats.periods.count)
        timer = real_create(rate, callback)
        timer.cancel()
        return timer
    n.create_loop_timer = create_loop_timer
    try:
        n._start()
    finally:
        n.rt.stop()
    assert seen == {"gc_enabled": False, "frozen": seen["frozen"], "ma": True, "collector_active": True, "ticks": 0}
    assert seen["frozen"] > 0


def test_rtcauses_names_the_overrun_and_what_the_longest_tick_spent():
    """rttrace.attribute: a tick that overran its period is charged to itself; the longest ticks are
    listed with their CPU time and the publishes inside them (what told the diagnostics import apart
    from a slow publish)."""
    from vtolft_ros.bench.rttrace import attribute
    nom = 0.005
    calls = [("timer:on_timer", k * nom, k * nom + 0.0002, 0.0002) for k in range(10)]
    calls[3] = ("timer:on_timer", 3 * nom, 3 * nom + 0.013, 0.0125)          # 13 ms of CPU in one tick
    calls += [("pub:/diagnostics", 3 * nom + 0.0125, 3 * nom + 0.0128, 0.0003)]
    for k in range(4, 10):                                                    # the ticks after it start late
        calls[k] = ("timer:on_timer", 3 * nom + 0.013 + (k - 4) * nom, 3 * nom + 0.0132 + (k - 4) * nom, 0.0002)
    out = attribute({"calls": calls, "gc": []}, nom)
    assert out["ticks"] == 10 and out["by_cause"]["own tick overran"]["ticks"] == 1
    assert out["by_cause"]["own tick overran"]["delay_ms_max"] == pytest.approx(8.0)
    top = out["longest_ticks"][0]
    assert top["wall_ms"] == pytest.approx(13.0) and top["cpu_ms"] == pytest.approx(12.5)
    assert top["publishes"] == [("/diagnostics", pytest.approx(0.3))]
    assert "pub:/diagnostics" in out["callbacks"]


def test_the_diagnostics_after_the_plant_ended_count_every_period_of_the_run(nodes):
    """The whole-run figures (run_*) the bench reads come from the last /diagnostics: once the plant
    reports the run's end, the next tick publishes them again, so the periods after the last 1 Hz
    report are counted too."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from nav_msgs.msg import Odometry

    from nodekit import stamp
    from vtolft_ros.topics import ENDED
    n = nodes(PositionControllerNode, mode="realtime")
    clock = {"t": 100.0}
    n.wall_sim_s = lambda: clock["t"]
    n.started_at = 100.0
    m = Odometry()
    m.header.stamp = stamp(1_000_000)
    m.pose.pose.orientation.w = 1.0
    m.pose.pose.position.z = 1.0
    n.on_odometry(m)
    for _ in range(30):
        n.on_timer()
    assert len(n.pub_diag.msgs) == 1           # the first tick's report; then once a (sim) second
    n.on_plant_status(DiagnosticStatus(values=[KeyValue(key="state", value=ENDED)]))
    n.on_timer()
    assert len(n.pub_diag.msgs) == 2
    st = n.pub_diag.msgs[-1].status[0]
    vals = {kv.key: kv.value for kv in st.values}
    # the 30 ticks of the run: their 29 periods (the first tick after the end reports them)
    assert "ended" in st.message and int(vals["run_periods"]) == 29
    n.on_timer()
    assert len(n.pub_diag.msgs) == 2           # once


def test_bare_timers_stopped_by_sigint_write_their_marks(tmp_path):
    """The bench's bare timers beside a realtime run are stopped when the run ends (SIGINT), long before
    their --duration: they must still write the marks they made."""
    import json
    import signal
    import subprocess
    import time

    from vtolft_ros.orchestrate import DomainLease, run_env
    lease = DomainLease()
    out = tmp_path / "timers.json"
    try:
        p = subprocess.Popen([sys.executable, "-m", "vtolft_ros.bench.pingloop", "timers", "--duration", "60", "--rate",
                              "200", "--result", str(out)], env=run_env(lease.id))
        end = time.monotonic() + 30.0
        time.sleep(2.0)
        p.send_signal(signal.SIGINT)
        while p.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
        if p.poll() is None:
            p.kill()
    finally:
        lease.release()
    marks = json.loads(out.read_text())["200"]
    assert p.returncode == 0 and len(marks) >= 20 and marks == sorted(marks)
