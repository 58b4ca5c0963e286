# SPDX-License-Identifier: Apache-2.0
"""``vtolft compare``: several bags side by side in the paper's table layout (Tables 2, 4, 6).

Strategy label = controller, or scenario/controller when the scenarios differ (then a warning),
with the bag's name appended where labels would repeat. "Which is better" per metric: lower is
better for |MD|, SD, RMSE, max, CT (never converged = worst), EC and MT; runs that crashed are
ranked after those that did not (their metrics cover a shorter, different window).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import BagError, ConfigError
from ..summary import json_safe
from .analyze import analyze_bag

#: (key, column header, unit, how to rank: value -> sort key (None: the value), format)
METRICS = (("md_m", "MD", "m", abs, "{:.4f}"), ("sd_m", "SD", "m", None, "{:.4f}"), ("ct_s", "CT", "s", None, "{:.2f}"),
           ("ec_n", "EC", "N", None, "{:.3f}"), ("rmse_m", "RMSE", "m", None, "{:.4f}"),
           ("max_error_m", "max", "m", None, "{:.4f}"), ("mt_position_us", "MT position", "us", None, "{:.1f}"),
           ("mt_attitude_us", "MT attitude", "us", None, "{:.1f}"))
_FMT = {key: fmt for key, *_, fmt in METRICS}


def _label_runs(results, bags):
    scen = {r.get("scenario") for r in results}
    warnings = []
    if len(scen) > 1:
        warnings.append("the bags are of different scenarios (" + ", ".join(sorted(str(s) for s in scen))
                        + "): the metrics are not directly comparable")
        labels = [f"{r.get('scenario')}/{r.get('controller')}" for r in results]
    else:
        labels = [str(r.get("controller")) for r in results]
    def bag_name(b):
        return f"{b.parent.name}/{b.name}" if b.suffix in (".mcap", ".part") or b.name == "bag" else b.name
    # labels that repeat get the bag's name; any still equal (same names), a number
    for suffix in (lambda i: f" ({bag_name(Path(bags[i]))})", lambda i: f" #{i + 1}"):
        labels = [lab + suffix(i) if labels.count(lab) > 1 else lab for i, lab in enumerate(labels)]
    return labels, warnings


def _fmt(key, v):
    return "n/a" if v is None else _FMT[key].format(v)


def better_lines(rows):
    """One "which is better" entry per metric: {key: {"ranking": [labels], "line": text}}."""
    out = {}
    for key, name, unit, fn, spec in METRICS:
        have = [r for r in rows if r[key] is not None or key == "ct_s"]
        if len(have) < 2 or all(r[key] is None for r in have):
            out[key] = {"ranking": [], "line": f"**{name}**: not comparable (known for fewer than two runs)"}
            continue

        shown = fn or (lambda v: v)    # what is ranked: |MD|, else the value

        def sort_key(r, key=key, shown=shown):
            v = r[key]
            return (bool(r["crashed"]), v is None, shown(v) if v is not None else 0.0)
        ranked = sorted(have, key=sort_key)
        best = ranked[0]
        bv = best[key]

        vals = [r[key] for r in ranked if r[key] is not None]
        fmt = spec if len({spec.format(v) for v in vals}) == len(set(vals)) else "{:.6g}"

        def val(r):
            v = r[key]
            if v is None:
                return "never" if key == "ct_s" else "n/a"
            return fmt.format(v) + f" {unit}" + (", crashed" if r["crashed"] else "")
        what = "|MD|" if fn is abs else name
        if all(sort_key(r) == sort_key(best) for r in ranked[1:]):
            line = f"**{what}**: equal ({val(best)})"
        elif len(ranked) == 2:
            w = ranked[1]
            line = f"**{what}**: {best['label']} is better ({val(best)} vs {val(w)} for {w['label']}"
            if bv is not None and w[key] is not None and shown(w[key]) > 0:
                pct = 100 * (shown(w[key]) - shown(bv)) / shown(w[key])
                line += f", {pct:.2f} % lower" if pct < 1 else f", {pct:.1f} % lower"
            line += ")"
        else:
            line = f"**{what}**: best {best['label']} ({val(best)}), then " + \
                ", ".join(f"{r['label']} ({val(r)})" for r in ranked[1:])
        line += "; lower is better" + ("; crashed runs ranked last" if any(r["crashed"] for r in ranked) else "")
        out[key] = {"ranking": [r["label"] for r in ranked], "line": line}
    return out


def markdown_table(rows) -> str:
    head = "| Strategy | MD, m | SD, m | CT, s | EC, N | RMSE, m | max, m | MT pos/att, us | crashed |"
    L = [head, "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [_fmt(k, r[k]) for k in ("md_m", "sd_m", "ct_s", "ec_n", "rmse_m", "max_error_m")]
        L.append(f"| {r['label']} | {' | '.join(cells)} | {_fmt('mt_position_us', r['mt_position_us'])} / "
                 f"{_fmt('mt_attitude_us', r['mt_attitude_us'])} | {'yes' if r['crashed'] else 'no'} |")
    return "\n".join(L)


def compare_bags(bags, out_dir=None, options=None) -> dict:
    """Analyse ``bags`` and compare them; writes compare.md + compare_error.png to ``out_dir`` if given."""
    bags = [str(b) for b in bags]
    if len(bags) < 2:
        raise ConfigError("compare needs at least two bags")
    results, rds = [], []
    for b in bags:
        try:
            r, rd = analyze_bag(b, options)
        except BagError as e:
            raise BagError(f"{b}: {e}" if str(b) not in str(e) else str(e)) from e
        results.append(r)
        rds.append(rd)
    labels, warnings = _label_runs(results, bags)
    settings = {json.dumps({k: r["settings"][k] for k in ("steady_state_start_s", "ct_threshold_m", "ct_hold_s")})
                for r in results}
    if len(settings) > 1:
        warnings.append("the runs use different steady-state start / CT settings (from their run descriptions); "
                        "pass --steady-state-start/--ct-threshold/--ct-hold to compare on the same definitions")
    rows = []
    for lab, b, r in zip(labels, bags, results):
        rows.append({"label": lab, "bag": b, "scenario": r.get("scenario"), "controller": r.get("controller"),
                     **{k: r.get(k) for k, *_ in METRICS}, "crashed": bool(r.get("crashed")),
                     "end_reason": r.get("end_reason"), "duration_s": r.get("duration_s"),
                     "partial": r.get("partial"), "warnings": r.get("warnings")})
        if r.get("partial"):
            warnings.append(f"{lab}: partial analysis ({'; '.join(r.get('warnings') or [])})")
        if r.get("crashed"):
            warnings.append(f"{lab}: crashed ({r.get('end_reason')}); its metrics cover only the "
                            f"{r.get('duration_s')} s it flew")
    better = better_lines(rows)
    table = markdown_table(rows)
    md = [table, "", "Which is better:", ""] + [f"- {v['line']}" for v in better.values()]
    if warnings:
        md += ["", "Warnings:", ""] + [f"- {w}" for w in warnings]
    text = "\n".join(md) + "\n"
    res = {"runs": rows, "better": better, "warnings": warnings, "markdown": text, "out": None}
    if out_dir is not None:
        from .figures import error_overlay
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
            title = " vs ".join(labels)
            if len(title) > 90:
                title = f"{len(labels)} runs"
            error_overlay(list(zip(labels, rds, results)), out / "compare_error.png", f"|e| vs time: {title}")
            st = results[0]["settings"]
            doc = ["# Comparison", "", "Bags:", ""] + [f"- {lab}: `{b}`" for lab, b in zip(labels, bags)] + \
                  ["", text, "![|e| vs time](compare_error.png)", "",
                   f"Definitions (docs/analysis.md): MD/SD = mean/std of the pooled signed error components over "
                   f"t >= steady-state start ({st['steady_state_start_s']:g} s for the first run); RMSE/max of |e| "
                   f"over the same window; CT = first time |e| < {st['ct_threshold_m']:g} m held {st['ct_hold_s']:g} s;"
                   " EC = mean total actual rotor thrust (N); MT = mean control step compute time (us).", ""]
            (out / "compare.md").write_text("\n".join(doc))
            (out / "compare.json").write_text(json.dumps(json_safe(res | {"out": str(out)}), indent=2) + "\n")
        except OSError as e:
            raise BagError(f"cannot write the comparison to {out}: {e.strerror or e}; give a writable --out DIR") from e
        res["out"] = str(out)
    return res

