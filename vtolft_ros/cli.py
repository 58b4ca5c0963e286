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
import sys
from pathlib import Path

from .errors import EXIT_CANNOT_KEEP_UP, EXIT_CRASHED, VtolftError  # noqa: F401  (documented here)
from .orchestrate import check_duration, sensors_argument
from .summary import crash_exit, print_summary, realism_summary

# The commands import the core, the bag writer and the other subcommands' modules inside their functions:
# building the parser (`vtolft --help`, every start) loads no numpy, mcap or rclpy.


def cmd_sim(args) -> int:
    from .core.scenario import load_scenario
    from .core.simulation import simulate
    sc = load_scenario(args.scenario)
    check_duration(args.duration)
    if args.sensors is not None:
        from .core.sensors import sensors_from_spec
        sc = sc.with_sensors(sensors_from_spec(args.sensors, "--sensors"))
    controller = args.controller or sc.controller
    _check_conditions(sc, controller, args.allow_violations)
    res = simulate(sc, controller=controller, duration=args.duration)
    summary = res.summary()
    summary.update(realism_summary(sc))
    if args.out:
        from .bag.sim_bag import write_sim_bag
        summary["bag"] = str(write_sim_bag(res, sc, Path(args.out)))
    print_summary(summary, args.json)
    return crash_exit(summary)


def _check_conditions(sc, controller, allow: bool):
    from .core.params import check_conditions
    # the controllers' design (gains against their nominal model) is what the paper's conditions are about
    rep = check_conditions(sc.model_params(), sc.a0_bar(), controller)
    if not rep.ok:
        if allow:
            for v in rep.violations:
                print(f"vtolft: warning: {v}", file=sys.stderr)
        else:
            rep.raise_if_violated(f"scenario {sc.name} (preset {sc.preset}, controller {controller})")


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


def build_parser() -> argparse.ArgumentParser:
    from .core.params import CONTROLLERS
    ap = argparse.ArgumentParser(prog="vtolft", description="Fault-tolerant VTOL control (ROS 2): simulate, run, analyse.")
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sim", help="run a scenario in-process (no ROS) and print its metrics")
    s.add_argument("scenario", help="bundled scenario name (see 'vtolft list') or a scenario YAML path")
    s.add_argument("--controller", choices=CONTROLLERS, help="controller (default: the scenario's)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--out", help="also write a rosbag2-compatible MCAP bag directory here")
    s.add_argument("--duration", type=float, help="override the scenario duration (s)")
    sensors_argument(s)
    s.add_argument("--allow-violations", action="store_true",
                   help="run even if the parameters violate the paper's conditions (warn instead)")
    s.set_defaults(func=cmd_sim)

    c = sub.add_parser("check", help="check a preset or scenario against the paper's conditions")
    c.add_argument("target", help="preset name/path or scenario name/path")
    c.add_argument("--controller", choices=CONTROLLERS, default="proposed")
    c.add_argument("--a0-bar", type=float, help="sup|p0''| (m/s^2) to check a bare preset against (default 0)")
    c.set_defaults(func=cmd_check)

    ls = sub.add_parser("list", help="list bundled scenarios and presets")
    ls.set_defaults(func=cmd_list)

    from .orchestrate import add_run_parser
    add_run_parser(sub)
    # subcommands contributed by other modules: each exposes add_parsers(subparsers)
    import importlib
    for mod in ("vtolft_ros.analysis.cli", "vtolft_ros.studies.cli", "vtolft_ros.bench.cli"):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if not mod.startswith(exc.name or "\0"):
                raise
            continue
        m.add_parsers(sub)
    return ap


def main(argv=None) -> int:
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
