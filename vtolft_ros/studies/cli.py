# SPDX-License-Identifier: Apache-2.0
"""``vtolft reproduce``, ``vtolft sweep`` and ``vtolft robustness`` (picked up by vtolft_ros.cli through ``add_parsers``)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError


def _floats(text: str, what: str) -> tuple:
    try:
        vals = tuple(float(x) for x in str(text).split(",") if x.strip() != "")
    except ValueError:
        raise ConfigError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ConfigError(f"{what}: give at least one value")
    return vals


def _progress(args, command: str, unit: str = "done"):
    """Progress lines ``vtolft COMMAND: [part ]done/total UNIT`` on stderr; None with --quiet."""
    def show(done, total, part=""):
        print(f"vtolft {command}: {part + ' ' if part else ''}{done}/{total} {unit}", file=sys.stderr, flush=True)
    return None if args.quiet else show


def cmd_reproduce(args) -> int:
    from .reproduce import reproduce
    seeds = None
    if args.seeds:
        try:
            seeds = tuple(int(x) for x in args.seeds.split(",") if x.strip())
        except ValueError:
            raise ConfigError(f"--seeds: expected comma-separated integers, got {args.seeds!r}") from None
        if not seeds or any(not 0 <= x < 2 ** 32 for x in seeds):
            raise ConfigError(f"--seeds: give at least one seed in [0, 2^32), got {args.seeds!r}")
    res = reproduce(Path(args.out), jobs=args.jobs, quick=args.quick, bags=not args.no_bags,
                    progress=_progress(args, "reproduce"), seeds=seeds, preset_study=not args.no_preset_study)
    print(f"wrote {res['report']}  ({len(res['runs'])} runs, {res['wall_s']:.1f} s wall)")
    for v in res["verdicts"]:
        print(f"  [{v['verdict']}] {v['claim']}")
    return 0


def cmd_sweep(args) -> int:
    from .sweep import DEFAULT_CONTROLLERS, FAULT_SETS, LossCriterion, sweep
    crit = LossCriterion(lost_error=args.lost_error, lost_time=args.lost_time, recover_error=args.recover_error,
                         recover_span=args.recover_span, window=args.window)
    controllers = tuple(args.controller) if args.controller else DEFAULT_CONTROLLERS
    faults = tuple(x.strip() for x in args.faults.split(",")) if args.faults else FAULT_SETS
    res = sweep(Path(args.out), controllers=controllers, fault_sets=faults, winds=_floats(args.wind, "--wind"),
                onsets=_floats(args.onset, "--onset"), seeds=args.seeds, jobs=args.jobs, dask_address=args.dask,
                crit=crit, tol=args.tol, scenario=args.scenario, probes=args.probes,
                lookahead=args.lookahead if args.lookahead is not None else (2 if args.probes == 1 else 1),
                progress=_progress(args, "sweep"))
    info = res["info"]
    if args.diagnosis:   # the fault estimator's envelope (studies/diagnosis_sweep.py), appended to SUMMARY.md
        from .diagnosis_sweep import diagnosis_envelope
        d = diagnosis_envelope(Path(args.out), _floats(args.wind, "--wind"), seeds=args.seeds, scenario=args.scenario,
                               jobs=args.jobs)
        with open(Path(args.out) / "SUMMARY.md", "a") as fh:
            fh.write("\n" + d["markdown"])
        print(f"diagnosis envelope: {len(d['rows'])} cells in {d['wall_s']:.1f} s -> diagnosis.csv, SUMMARY.md")
    print(f"wrote {Path(args.out) / 'SUMMARY.md'}, envelope.csv, {len(info['figures'])} heat map(s): "
          f"{len(res['rows'])} jobs, {info['vehicle_seconds']:.0f} vehicle-s in {info['wall_s']:.1f} s "
          f"({info['vehicle_seconds_per_wall_s']:.0f} vehicle-s per wall-s)")
    return 0


def cmd_robustness(args) -> int:
    from .robustness import robustness
    res = robustness(Path(args.out), seeds=args.seeds, duration=args.duration, jobs=args.jobs, quick=args.quick,
                     bench=not args.no_bench, axes=[a.strip() for a in args.axes.split(",")] if args.axes else None,
                     progress=_progress(args, "robustness", "runs"))
    m = res["meta"]
    print(f"wrote {res['report']} ({m['runs']} runs, {m['wall_s']:.1f} s wall)")
    if "rtf" in m:
        print(f"  sensors on/off in-process real-time factor: {m['rtf']['ratio']:.2f}")
    return 0


def add_parsers(sub):
    from ..core.params import CONTROLLERS
    r = sub.add_parser("reproduce", help="re-run every scenario of the paper's Sections 5 and 6 and write REPRODUCTION.md")
    r.add_argument("--out", default="reproduction", help="output directory (default: ./reproduction)")
    r.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    r.add_argument("--quick", action="store_true", help="short durations (a smoke test; verdicts mostly 'cannot be checked')")
    r.add_argument("--no-bags", action="store_true", help="do not write a bag per run (faster)")
    r.add_argument("--seeds", help="turbulence seeds of the verdicts, comma-separated (default 1,2,...,16; plus "
                                   "turbulence off). Another set shows whether a verdict depends on the seeds")
    r.add_argument("--no-preset-study", action="store_true", help="skip the preset study section")
    r.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    r.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("sweep", help="fault-tolerance envelope: largest tolerated loss of effectiveness by bisection")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--controller", nargs="+", choices=CONTROLLERS,
                   help="controllers (default: proposed pid observer nonsingular)")
    s.add_argument("--faults", help="fault sets, comma-separated rotor sets (default: 1,1+2,2,3,4)")
    s.add_argument("--wind", default="0,2,4,6,8", help="mean wind speeds along +x, m/s (default 0,2,4,6,8)")
    s.add_argument("--onset", default="10,13,16,19,22",
                   help="fault onset times, s, multiples of 0.025 s (default 10,13,16,19,22: one circle period)")
    s.add_argument("--seeds", type=int, default=1, help="turbulence seeds per cell (default 1)")
    s.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    s.add_argument("--dask", metavar="ADDRESS", help="run the chunks on this Dask scheduler (tcp://host:8786)")
    s.add_argument("--scenario", default="case2", help="base scenario: trajectory, preset, turbulence (default case2)")
    s.add_argument("--tol", type=float, default=0.01, help="bisection tolerance on v (default 0.01)")
    s.add_argument("--diagnosis", action="store_true",
                   help="also the fault estimator's envelope: the smallest fault on rotor 1 / rotors 1+2 it isolates "
                        "per wind level (diagnosis.csv, a section of SUMMARY.md)")
    s.add_argument("--probes", type=int, default=1,
                   help="values tried per job and round: 1 = bisection (default); 3 = quartering (fewer, larger batches)")
    s.add_argument("--lookahead", type=int, default=None,
                   help="bisection steps per round (default 2 with --probes 1, else 1): every point the next L steps "
                        "could need runs in one batch; the same results in L times fewer rounds, plus runs off the path")
    s.add_argument("--window", type=float, default=10.0, help="s after the onset that are judged (default 10)")
    s.add_argument("--lost-error", type=float, default=0.5, help="m; lost if above this ... (default 0.5)")
    s.add_argument("--lost-time", type=float, default=2.0, help="... for more than this many s (default 2)")
    s.add_argument("--recover-error", type=float, default=0.3,
                   help="m; lost if the mean error over the window's last --recover-span s exceeds this (default 0.3)")
    s.add_argument("--recover-span", type=float, default=2.0, help="s (default 2)")
    s.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    s.set_defaults(func=cmd_sweep)

    from .robustness import GRID
    r = sub.add_parser("robustness", help="tracking error vs measurement noise, latency and model error (Case II), "
                       "all four controllers; writes ROBUSTNESS.md")
    r.add_argument("--out", default="robustness", help="output directory (default ./robustness)")
    r.add_argument("--seeds", type=int, default=2, help="seeds per point (turbulence + noise; default 2)")
    r.add_argument("--duration", type=float, help="s per run (default 40, the full Case II; --quick 15)")
    r.add_argument("--jobs", type=int, help="parallel processes (default: the CPUs, at most 4)")
    r.add_argument("--quick", action="store_true", help="two levels per axis, 15 s runs (a smoke test)")
    r.add_argument("--axes", help=f"comma-separated subset of the axes: {', '.join(GRID)} (default: all)")
    r.add_argument("--no-bench", action="store_true", help="skip the sensors on/off real-time factor measurement")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.set_defaults(func=cmd_robustness)
