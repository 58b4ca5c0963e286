# SPDX-License-Identifier: Apache-2.0
"""The ``vtolft`` command-line tool.

    vtolft sim SCENARIO [--controller NAME] [--json] [--out BAGDIR]   in-process closed loop
    vtolft run SCENARIO [--controller NAME] [--mode lockstep|realtime] [--out DIR] [--json]
    vtolft check PRESET|SCENARIO                                      the paper's conditions
    vtolft list                                                       bundled scenarios and presets
    vtolft analyze / compare        (vtolft_ros.analysis.cli)   bag metrics, figures, reports
    vtolft reproduce / sweep        (vtolft_ros.studies.cli)    the paper's tables, fault envelope
    vtolft bench                    (vtolft_ros.bench.cli)      speed against the limits

Errors are reported as one line ``vtolft: error: ...`` and exit status 2; no tracebacks.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time
from pathlib import Path

from .errors import EXIT_CANNOT_KEEP_UP, EXIT_CRASHED, ConfigError, VtolftError  # noqa: F401  (documented here)
from .summary import crash_exit, print_summary, realism_summary

# The commands import the core, the bag writer and the other subcommands' modules inside their functions:
# building the parser (`vtolft --help`, every start) loads no numpy, mcap or rclpy.


def cmd_sim(args) -> int:
    from .core.simulation import simulate
    sc, controller = load_loop_scenario(args)
    _check_conditions(sc, controller, args.allow_violations,
                      f"scenario {sc.name} (preset {sc.preset}, controller {controller})")
    res = simulate(sc, controller=controller, duration=args.duration)
    summary = res.summary()
    summary.update(realism_summary(sc))
    if args.out:
        from .bag.sim_bag import write_sim_bag
        summary["bag"] = str(write_sim_bag(res, sc, Path(args.out)))
    print_summary(summary, args.json)
    return crash_exit(summary)


def _check_conditions(sc, controller, allow: bool, where: str):
    from .core.params import check_conditions
    # the controllers' design (gains against their nominal model) is what the paper's conditions are about
    rep = check_conditions(sc.model_params(), sc.a0_bar(), controller)
    if not rep.ok:
        if allow:
            for v in rep.violations:
                print(f"vtolft: warning: {where}: {v}", file=sys.stderr)
        else:
            rep.raise_if_violated(where)


def cmd_check(args) -> int:
    from .core.params import check_conditions
    from .core.scenario import list_presets, load_preset, load_scenario
    target = args.target
    is_preset = target in list_presets() or (target.endswith((".yaml", ".yml")) and "ros__parameters" in
                                             Path(target).read_text(errors="replace") if Path(target).exists() else False)
    if is_preset:
        params = load_preset(target)
        a0 = args.a0_bar if args.a0_bar is not None else 0.0
        name = f"preset {target} (a0_bar = {a0} m/s^2)"
    else:
        sc = load_scenario(target)
        params, a0, name = sc.params, sc.a0_bar(), f"scenario {sc.name} (a0_bar = {sc.a0_bar():.3f} m/s^2)"
    rep = check_conditions(params, a0, args.controller)
    print(f"{name}: Proposition 1 bound on kappa_2z = {rep.prop1_bound:.3f}")
    print(f"  loop analysed: {rep.details.get('loop', args.controller)}")
    for k, v in rep.details.items():
        if k.startswith("rho"):
            print(f"  {k}: {v:.4f}")
    if rep.ok:
        print("all conditions hold")
        return 0
    for v in rep.violations:
        print(f"  VIOLATED: {v}")
    return 1


def cmd_list(args) -> int:
    from .core.scenario import list_presets, list_scenarios, load_scenario
    print("scenarios:")
    for s in list_scenarios():
        sc = load_scenario(s)
        print(f"  {s:20s} {sc.duration:6.0f} s  preset {sc.preset}")
    print("presets:", ", ".join(list_presets()))
    return 0


# ------------------------------------------------------------------------------------------------
# vtolft run: the options, their checks, the progress bar and the summary (the run itself: orchestrate.Run)

def loop_options(p, out_help: str):
    """The options `vtolft sim` and `vtolft run` share: the scenario, its controller, duration and measured state."""
    from .core.params import CONTROLLERS
    p.add_argument("scenario", help="bundled scenario name (see 'vtolft list') or a scenario YAML path")
    p.add_argument("--controller", choices=CONTROLLERS, help="controller (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help=out_help)
    p.add_argument("--duration", type=float, help="override the scenario duration (s)")
    p.add_argument("--sensors", metavar="PROFILE", help="measured state for the controllers: off, mocap or "
                   "onboard (vtolft_ros/core/sensors.py; default: the scenario's sensors section, usually off)")
    p.add_argument("--allow-violations", action="store_true",
                   help="run even if the parameters violate the paper's conditions (warn instead)")


def add_run_parser(sub):
    from .topics import DEFAULT_NAMESPACE
    r = sub.add_parser("run", help="run a scenario as the ROS 2 three-process loop, recorded to an MCAP bag")
    loop_options(r, "run directory (bag in OUT/bag; default runs/<scenario>-<controller>-<time>)")
    r.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    r.add_argument("--time-scale", type=float, default=1.0, help="realtime mode: sim seconds per wall second")
    r.add_argument("--domain-id", type=int, help="ROS domain id (default: a free one reserved for this run)")
    r.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="vehicle namespace (default /vtol)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--composed", action=argparse.BooleanOptionalAction, default=None,
                   help="the three nodes composed in one process (the `loop` executable; the recorder stays a "
                        "process of its own): the default in lockstep (same bag and results, about twice as fast); "
                        "--no-composed: one process per node (the default in realtime, where each loop keeps its "
                        "own interpreter and GIL)")
    r.add_argument("--foxglove", nargs="?", type=int, const=8765, default=0, metavar="PORT",
                   help="serve the loop's topics live over the Foxglove WebSocket protocol on 127.0.0.1:PORT "
                        "(default 8765): open it in Foxglove with 'Open connection'")
    r.add_argument("--no-report", action="store_true", help="do not write OUT/report (report.md and figures)")
    r.add_argument("--stall-timeout", type=float, default=10.0, help="wall seconds without progress that end the run")
    r.add_argument("--drain-timeout", type=float, default=10.0,
                   help="wall seconds each node may wait at its end for the recorder to take in what it published "
                        "(a recorder that lagged or was stopped); the run reports the bag incomplete if that was "
                        "not enough")
    r.add_argument("-p", "--param", action="append", default=[], metavar="GROUP.NAME=VALUE",
                   help="override one parameter of the scenario's set (value as YAML), e.g. -p position.alpha_p=0.3; "
                   "repeatable; validated with the scenario before anything starts")
    r.add_argument("--no-diagnosis", action="store_true",
                   help="do not start the fault_estimator (the fault diagnosis; it never changes the loop's results)")
    r.set_defaults(func=cmd_run)


def apply_param_overrides(params, items, where: str = "--param"):
    """Params with ``group.name=value`` overrides (values parsed as YAML) applied and validated."""
    import yaml

    from .core import params as P
    groups: dict = {}
    for item in items or ():
        key, eq, text = str(item).partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"{where} {item!r}: expected group.name=value, e.g. position.alpha_p=0.3")
        group, dot, name = key.partition(".")
        if not dot or group not in P.GROUP_CLASSES:
            raise ConfigError(f"{where} {item!r}: unknown parameter group {group!r}; parameters are group.name "
                              f"with group one of {', '.join(P.GROUP_CLASSES)}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{where} {item!r}: the value is not valid YAML ({exc})") from None
        groups.setdefault(group, {})[name] = value
    if not groups:
        return params
    try:
        return P.replace(params, **groups)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


#: --time-scale range: beyond 100x the loop cannot keep up on any machine (it manages ~10x on 2 cores),
#: below 0.01x a second of flight takes minutes
TIME_SCALE_RANGE = (0.01, 100.0)


def load_loop_scenario(args):
    """(scenario, controller) of `vtolft sim` / `vtolft run`: with --param (run), --sensors and --duration checked."""
    from .core.params import MAX_DURATION_S
    from .core.scenario import load_scenario
    from .core.sensors import sample_divisor, sensors_from_spec
    sc = load_scenario(args.scenario)
    if getattr(args, "param", None):
        sc = sc.with_params(apply_param_overrides(sc.params, args.param))
    if args.sensors is not None:
        sens = sensors_from_spec(args.sensors, "--sensors")
        if sens is not None:
            sample_divisor(sens, sc.params.plant.rate_hz)
        sc = sc.with_sensors(sens)
    d = args.duration         # None, or in (0, MAX_DURATION_S] as the scenario's own field
    if d is not None and not (math.isfinite(d) and 0 < d <= MAX_DURATION_S):
        raise ConfigError(f"--duration {d:g}: must be a number > 0 and <= {MAX_DURATION_S:g} s (the scenario's "
                          "duration limit)")
    return sc, args.controller or sc.controller


def validate_run_args(args):
    """Everything `vtolft run` needs, validated before any process starts: (scenario, controller, out)."""
    from .orchestrate import check_namespace
    sc, controller = load_loop_scenario(args)
    lo, hi = TIME_SCALE_RANGE
    if not (math.isfinite(args.time_scale) and lo <= args.time_scale <= hi):
        raise ConfigError(f"--time-scale {args.time_scale:g}: must be a number in [{lo:g}, {hi:g}] (sim seconds per "
                          "wall second; the realtime loop reports when it cannot keep up)")
    if not (math.isfinite(args.stall_timeout) and args.stall_timeout > 0):
        raise ConfigError(f"--stall-timeout {args.stall_timeout}: must be a finite number > 0")
    if not (math.isfinite(args.drain_timeout) and 0 <= args.drain_timeout <= 3600):
        raise ConfigError(f"--drain-timeout {args.drain_timeout}: must be a number of seconds in [0, 3600]")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise ConfigError(f"--domain-id {args.domain_id}: must be in 0..232")
    check_namespace(args.namespace)
    if args.foxglove and not 0 < args.foxglove < 65536:
        raise ConfigError(f"--foxglove {args.foxglove}: must be a TCP port in 1..65535")
    where = f"scenario {sc.name} ({sc.source or 'built-in'}; preset {sc.preset}, controller {controller}" + \
        (f", --param {' '.join(args.param)}" if args.param else "") + ")"
    _check_conditions(sc, controller, args.allow_violations, where)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-{controller}-{time.strftime('%Y%m%d-%H%M%S')}"
    return sc, controller, out


class RunProgress:
    """`vtolft run`'s progress bar (tqdm) of the sim time, shown from the first tick, with the real-time factor
    (sim s per wall s since that tick)."""

    def __init__(self, desc: str, total: float):
        self.desc, self.total, self.bar, self.t0, self.wall0 = desc, round(total, 3), None, 0.0, 0.0

    def __call__(self, t: float):
        from tqdm import tqdm
        if self.bar is None:
            self.bar = tqdm(total=self.total, unit="s", desc=self.desc, file=sys.stderr, mininterval=0.5,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s [{elapsed}<{remaining}{postfix}]")
            self.t0, self.wall0 = t, time.monotonic()
        if t > self.bar.n:
            self.bar.n = min(round(t, 3), self.total)    # set, not summed: never past the total
            wall = time.monotonic() - self.wall0
            if wall > 0.2:
                self.bar.set_postfix_str(f"{(t - self.t0) / wall:.1f}x real time", refresh=False)
            self.bar.update(0)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _StderrLog(logging.Handler):
    """The package's warnings (a run's relayed node warnings, ...) on stderr, above a progress bar if one is shown."""

    def emit(self, record):
        from tqdm import tqdm
        tqdm.write(self.format(record), file=sys.stderr)


def cmd_run(args) -> int:
    from .orchestrate import Run, RunInterrupted
    sc, controller, out = validate_run_args(args)
    duration = sc.duration if args.duration is None else args.duration
    progress = RunProgress(f"{sc.name}/{controller} sim time", duration) \
        if not args.no_progress and sys.stderr.isatty() else None
    run = Run(sc, controller, args.mode, out, namespace=args.namespace, domain_id=args.domain_id,
              duration=args.duration, time_scale=args.time_scale, progress=progress, stall_timeout=args.stall_timeout,
              drain_timeout=args.drain_timeout, allow_violations=args.allow_violations,
              composed=args.composed if args.composed is not None else args.mode == "lockstep",
              foxglove_port=args.foxglove, diagnosis=False if args.no_diagnosis else None)
    try:
        summary = run.execute()
    except RunInterrupted as exc:
        print(f"vtolft: {exc}", file=sys.stderr, flush=True)
        return 128 + int(exc.signum or signal.SIGINT)
    finally:
        if progress is not None:
            progress.close()
    if not args.no_report:
        from .analysis import write_report
        try:
            result, rundata = run.analysis      # the analysis the summary came from: one pass per run
            summary["report"] = str(write_report(summary["bag"], out / "report", result=result, rundata=rundata))
        except VtolftError as exc:   # the run and its bag stand; say why there is no report
            print(f"vtolft: warning: no report: {exc}", file=sys.stderr)
    print_summary(summary, args.json)
    if not args.json:
        print(f"bag written to {summary['bag']}")
        if summary.get("report"):
            print(f"report written to {summary['report']}")
    return crash_exit(summary)


def build_parser() -> argparse.ArgumentParser:
    from .core.params import CONTROLLERS
    ap = argparse.ArgumentParser(prog="vtolft", description="Fault-tolerant VTOL control (ROS 2): simulate, run, analyse.")
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sim", help="run a scenario in-process (no ROS) and print its metrics")
    loop_options(s, "also write a rosbag2-compatible MCAP bag directory here")
    s.set_defaults(func=cmd_sim)

    c = sub.add_parser("check", help="check a preset or scenario against the paper's conditions")
    c.add_argument("target", help="preset name/path or scenario name/path")
    c.add_argument("--controller", choices=CONTROLLERS, default="proposed")
    c.add_argument("--a0-bar", type=float, help="sup|p0''| (m/s^2) to check a bare preset against (default 0)")
    c.set_defaults(func=cmd_check)

    ls = sub.add_parser("list", help="list bundled scenarios and presets")
    ls.set_defaults(func=cmd_list)

    add_run_parser(sub)
    # subcommands contributed by other modules: each exposes add_parsers(subparsers)
    import importlib
    for mod in ("vtolft_ros.analysis.cli", "vtolft_ros.studies.cli", "vtolft_ros.bench.cli"):
        importlib.import_module(mod).add_parsers(sub)
    return ap


def main(argv=None) -> int:
    logger = logging.getLogger("vtolft_ros")
    if not any(isinstance(h, _StderrLog) for h in logger.handlers):
        logger.addHandler(_StderrLog())
        logger.setLevel(logging.INFO)
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except VtolftError as exc:
        print(f"vtolft: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2) or 2)
    except KeyboardInterrupt:
        print("vtolft: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
