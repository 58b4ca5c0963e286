# SPDX-License-Identifier: Apache-2.0
"""``vtolft bench``: how fast each layer runs, each figure beside a baseline measured in the same run.

Parts (``--only``; docs/performance.md has each figure, baseline and target):

``controller``  step time of every controller's position and attitude law (and the fault estimator), median
                and p99, on the inputs of a short closed-loop run, beside the paper's MT (216 us);
``inprocess``   real-time factor of the in-process loop beside the bare 600 Hz tick loop (no physics, control);
``messages``    CPU cost of building, serializing and deserializing each loop message (no DDS), per sim s;
``lockstep``    real-time factor of ``vtolft run`` (as users run it, ``--no-composed``, without the recorder)
                beside a bare three-process ping loop of the same message pattern (alone and with the
                recorder); CPU per simulated second of every process;
``realtime``    period error and missed periods of the 120 Hz and 200 Hz loops in ``--mode realtime`` (5 s;
                full: also 60 s, and A/B runs with Python's own collections and with SCHED_FIFO);
``recorder``    highest aggregate message rate the recorder takes with zero loss;
``sweep``       simulated vehicle-seconds per wall second: simulate(), N processes, a real ``vtolft sweep``;
``profile``     (only when asked for) a lockstep run with every process under cProfile, top costs;
``rtcauses``    (only when asked for) a realtime run with every late tick of the controllers named with its cause.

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
