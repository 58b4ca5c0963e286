# SPDX-License-Identifier: Apache-2.0
"""Run a module under cProfile with the main thread's CPU clock: ``python -m vtolft_ros.bench.cpuprofile
OUT.prof MODULE [args...]``; the profile is written when the module returns or calls ``sys.exit``.

``time.thread_time``, not the wall clock ``python -m cProfile`` uses, which charges the time a process
spends descheduled (a publish wakes the reader, which preempts the writer) to ``publish`` and ``spin``.
"""

from __future__ import annotations

import cProfile
import runpy
import sys
import time


def run_as_main(module: str, args: list) -> int:
    """Run ``module`` as ``python -m module args`` does, in this process; returns its exit status."""
    sys.argv = [module, *args]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return 0


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    out, module = sys.argv[1], sys.argv[2]
    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    try:
        return run_as_main(module, sys.argv[3:])
    finally:
        prof.disable()
        prof.dump_stats(out)


if __name__ == "__main__":
    sys.exit(main())
