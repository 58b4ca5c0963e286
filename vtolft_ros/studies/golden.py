# SPDX-License-Identifier: Apache-2.0
"""Golden metrics: the summary of every bundled scenario x controller, pinned in ``test/golden_metrics.json``.

``test/test_golden.py`` re-runs every pair in-process (vtolft_ros.core.simulation.simulate, the scalar
core) and compares MD, SD, RMSE, max |e|, EC, CT and crashed with :data:`TOLERANCE`. A change that moves
any of them (a control law, a gain in config/*.yaml, the plant, a metric) fails the test. When the change
is intended, regenerate the file and commit it with the change, so the diff shows in review::

    .venv/bin/python -m vtolft_ros.studies.golden test/golden_metrics.json

(``--check`` compares instead of writing, and prints every difference.)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..core.params import CONTROLLERS
from ..core.scenario import list_scenarios, load_scenario
from ..core.simulation import simulate

KEYS = ("md_m", "sd_m", "rmse_m", "max_error_m", "ec_n", "ct_s", "crashed")
#: relative tolerance on the floating metrics (and an absolute floor for values near 0); CT to 1e-6 s
TOLERANCE = {"rel": 1e-6, "abs": 1e-9, "ct_abs": 1e-6}


def pairs():
    """Every bundled scenario x every controller, in a fixed order."""
    return [(s, c) for s in sorted(list_scenarios()) for c in CONTROLLERS]


def summary(scenario, controller, params=None) -> dict:
    """The pinned part of the summary of one in-process run (``params`` overrides the scenario's preset)."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    s = simulate(sc, controller=controller, params=params).summary()
    return {k: s[k] for k in KEYS}


def compute(progress=None) -> dict:
    out = {}
    for i, (s, c) in enumerate(pairs()):
        out[f"{s}/{c}"] = summary(s, c)
        if progress:
            progress(i + 1, len(pairs()))
    return out


def differences(got: dict, want: dict, tol=TOLERANCE) -> list:
    """Human-readable differences of one summary against its golden values (empty = equal within tolerance)."""
    out = []
    for k in KEYS:
        a, b = got.get(k), want.get(k)
        if k == "crashed" or a is None or b is None:
            if a != b:
                out.append(f"{k}: {a!r} != golden {b!r}")
            continue
        lim = tol["ct_abs"] if k == "ct_s" else max(tol["abs"], tol["rel"] * abs(b))
        if not (math.isfinite(a) and abs(a - b) <= lim):
            out.append(f"{k}: {a!r} != golden {b!r} (|diff| {abs(a - b):.3g} > {lim:.3g})")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vtolft_ros.studies.golden", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="the golden file (test/golden_metrics.json)")
    ap.add_argument("--check", action="store_true", help="compare with the file instead of writing it")
    args = ap.parse_args(argv)
    got = compute(lambda i, n: print(f"golden: {i}/{n}", file=sys.stderr, flush=True))
    path = Path(args.file)
    if args.check:
        want = json.loads(path.read_text())["runs"]
        bad = {k: differences(got[k], want.get(k, {})) for k in got}
        bad = {k: v for k, v in bad.items() if v}
        for k, v in bad.items():
            print(f"{k}: " + "; ".join(v))
        extra = sorted(set(want) - set(got))
        if extra:
            print(f"in the file but no longer bundled: {extra}")
        return 1 if bad or extra else 0
    path.write_text(json.dumps({"about": "golden metrics of every bundled scenario x controller; regenerate with "
                                         "`.venv/bin/python -m vtolft_ros.studies.golden test/golden_metrics.json` "
                                         "(see vtolft_ros/studies/golden.py)", "tolerance": TOLERANCE, "runs": got},
                               indent=1, sort_keys=True) + "\n")
    print(f"wrote {path} ({len(got)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
