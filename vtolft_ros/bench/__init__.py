# SPDX-License-Identifier: Apache-2.0
"""``vtolft bench``: how fast each layer runs, each figure beside a baseline measured in the same run.

Parts (``--only``):

``controller``  step time of every controller's position and attitude law (median, p99) on the
                inputs of a short closed-loop run, beside the paper's MT (216 us);
``inprocess``   real-time factor of the in-process loop (``paper-sim``, ``case2``) beside the bare
                600 Hz tick loop with the same event check and schedule look-up, no physics or control;
``messages``    CPU cost of building, serializing and deserializing each loop message (no DDS), and
                what it adds up to per simulated second at the loop's rates;
``lockstep``    real-time factor of ``vtolft run`` as users run it (lockstep default: the ``loop``
                executable, the recorder a process) and with ``--no-composed`` (one process per node),
                of the three node processes and of the ``loop`` executable without the recorder, beside
                a bare three-process ping loop with the same message pattern and executor, and that
                ping loop with the recorder beside it; CPU per simulated second of every process;
``realtime``    period error and missed periods of the 120 Hz and 200 Hz loops in ``--mode realtime``
                over 5 s (and 60 s, plus A/B runs without collection in the slack and with SCHED_FIFO,
                in the full bench);
``recorder``    highest aggregate message rate the recorder takes with zero loss;
``sweep``       simulated vehicle-seconds per wall second: one simulate() run, N processes, and a
                real ``vtolft sweep`` (the command as users run it) of >= 200 runs, its grid reported;
``profile``     (only when asked for) a lockstep run with every process under cProfile, top costs;
``rtcauses``    (only when asked for) a realtime run with the controllers' callbacks and garbage
                collections timed: every late tick named with its cause.

Targets are printed beside the figures; nothing is asserted (timings depend on the machine).
"""

#: the default parts, in run order
PARTS = ("controller", "inprocess", "messages", "lockstep", "realtime", "recorder", "sweep")
#: parts run only when named in --only
EXTRA_PARTS = ("profile", "rtcauses")

TARGETS = {
    "controller_step_us": 50.0,      # position + attitude, median
    "diagnosis_step_us": 10.0,       # the fault estimator per attitude tick, median (issue 17)
    "inprocess_rtf": 100.0,
    "lockstep_rtf": 6.0,             # vtolft run (recorder included)
    "lockstep_vs_bare": 0.75,        # ... against the bare three-process ping loop of the same bench
    "composed_rtf": 15.0,            # the loop executable without the recorder
    "realtime_p99_err_ms": 0.3,      # the controllers' own period error, whole run
    "realtime_max_err_ms": 2.0,
    "realtime_subscriber_p99_ms": 1.0,
    "recorder_msgs": 2000.0,
    "sweep_vs": 1000.0,              # vehicle-s per wall s of a real vtolft sweep of >= 200 runs
    "sweep_runs": 200,
}
