# SPDX-License-Identifier: Apache-2.0
"""``vtolft analyze BAG`` and ``vtolft compare BAG BAG...`` (picked up by vtolft_ros.cli through ``add_parsers``).

BAG: a bag directory, or a bare .mcap / .mcap.part file. Errors: one line ``vtolft: error: ...``,
exit status 2; a truncated bag is analysed as far as it goes (``partial``, a "truncated" warning).
"""

from __future__ import annotations

import sys

from ..summary import print_summary, vec


def _metric_options(p):
    g = p.add_argument_group("metric settings (default: the bag's vtolft_run.json, else the documented defaults)")
    g.add_argument("--namespace", help="vehicle namespace of the topics (default: from the run, else /vtol)")
    g.add_argument("--steady-state-start", type=float, metavar="S",
                   help="start of the steady-state window for MD/SD/RMSE/max (s; default 10)")
    g.add_argument("--ct-threshold", type=float, metavar="M", help="CT threshold on |e| (m; default 0.1)")
    g.add_argument("--ct-hold", type=float, metavar="S",
                   help="how long |e| must stay below the threshold for CT and recovery (s; default 1)")
    g.add_argument("--recovery-factor", type=float, default=1.5, metavar="F",
                   help="recovery threshold = min(max(F x pre-fault steady RMSE, floor), cap) (default 1.5)")
    g.add_argument("--recovery-floor", type=float, default=0.1, metavar="M",
                   help="lower bound of the recovery threshold (m; default 0.1)")
    g.add_argument("--recovery-cap", type=float, default=1.0, metavar="M",
                   help="upper bound of the recovery threshold (m; default 1)")
    g.add_argument("--f-max", type=float, metavar="N",
                   help="rotor thrust limit for the saturation fractions (N; default: from the run's parameters)")
    g.add_argument("--max-lag", type=float, default=2.0, metavar="S",
                   help="largest estimator lag searched by cross-correlation (s; default 2)")


def _options(args):
    from .analyze import Options
    return Options(namespace=args.namespace, steady_state_start=args.steady_state_start,
                   ct_threshold=args.ct_threshold, ct_hold=args.ct_hold, recovery_factor=args.recovery_factor,
                   recovery_floor_m=args.recovery_floor,
                   recovery_cap_m=args.recovery_cap, f_max=args.f_max, max_lag_s=args.max_lag)


def _text(result) -> str:
    import io

    buf = io.StringIO()
    print_summary(result, False, buf)
    L = [buf.getvalue().rstrip("\n")]
    for ph in result.get("fault_phases", []):
        rec = "no samples" if ph["recovered"] is None else \
            f"recovered {ph['recovery_time_s']:.2f} s after onset" if ph["recovered"] else "not recovered"
        peak = "n/a" if ph["peak_error_m"] is None else f"{ph['peak_error_m']:.4f} m at {ph['peak_time_s']:.2f} s"
        L.append(f"phase {ph['index']}     t = {ph['onset_s']:.3f} s  v = {vec(ph['fault'])}  peak |e| {peak}  "
                 f"(threshold {ph['recovery_threshold_m']:.3f} m): {rec}")
    for key, sec in result.get("estimator", {}).items():
        if "axes" in sec:
            parts = []
            for ax, a in sec["axes"].items():
                lag = "n/a" if a["lag_s"] is None else f"{1e3 * a['lag_s']:.0f} ms"
                parts.append(f"{ax} RMSE {a['rmse']:.3g} lag {lag}")
            L.append(f"estimator    {key} ({sec['unit']}): " + ", ".join(parts))
        else:
            L.append(f"estimator    {key}: {sec.get('note')}")
    dg = result.get("diagnosis")
    if dg:
        det = ", ".join(f"rotor {o['rotor']} {'after %.2f s' % o['delay_s'] if o['detected'] else 'MISSED'}"
                        for o in dg["onsets"]) or "no onset"
        err = "n/a" if dg["max_settled_error"] is None else f"{dg['max_settled_error']:.3f}"
        L.append(f"diagnosis    onsets: {det}; isolated {dg['isolated']}; settled error {err}; false alarms "
                 f"{len(dg['false_alarms'])} ({dg['false_alarms_before_first_fault']} before the first fault): "
                 f"targets {'met' if dg['met'] else 'NOT met'}")
    if result.get("partial"):
        L.append("PARTIAL analysis (see warnings)")
    L += [f"warning: {w}" for w in result.get("warnings", [])]
    return "\n".join(L) + "\n"


def cmd_analyze(args) -> int:
    from .analyze import analyze_bag
    from .report import write_report
    result, rd = analyze_bag(args.bag, _options(args))
    if not args.no_report:
        md = write_report(args.bag, args.out, result=result, rundata=rd)
        result["report"] = str(md)
    if args.json:
        print_summary(result, True)
    else:
        sys.stdout.write(_text(result))
        if result.get("report"):
            sys.stdout.write(f"report       {result['report']}\n")
    return 0


def cmd_compare(args) -> int:
    from .compare import compare_bags
    res = compare_bags(args.bags, args.out, _options(args))
    if args.json:
        print_summary(res, True)
    else:
        sys.stdout.write(res["markdown"])
        if res["out"]:
            sys.stdout.write(f"\ncompare.md and compare_error.png written to {res['out']}\n")
    return 0


def add_parsers(sub):
    a = sub.add_parser("analyze", help="metrics, fault phases, estimator quality, figures and a report of one bag",
                       description="Analyse one bag: the run's metrics (as vtolft sim/run print them), fault phases,"
                                   " rotor saturation, estimator quality; writes report.md + PNGs.")
    a.add_argument("bag", help="bag directory, or a bare .mcap / .mcap.part file")
    a.add_argument("--json", action="store_true", help="print one JSON object")
    a.add_argument("--out", help="report directory (default: <run dir>/report for a vtolft run bag, else <bag>_report)")
    a.add_argument("--no-report", action="store_true", help="only compute and print, write no report/figures")
    _metric_options(a)
    a.set_defaults(func=cmd_analyze)

    c = sub.add_parser("compare", help="compare bags in the paper's table layout (MD, SD, CT, EC, RMSE, max)",
                       description="Compare runs: table (Strategy | MD | SD | CT | EC | RMSE | max | MT), "
                                   "which is better per metric, overlaid |e| plot (with --out).")
    c.add_argument("bags", nargs="+", metavar="BAG", help="two or more bag directories / .mcap files")
    c.add_argument("--out", help="directory for compare.md, compare.json and compare_error.png")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    _metric_options(c)
    c.set_defaults(func=cmd_compare)
