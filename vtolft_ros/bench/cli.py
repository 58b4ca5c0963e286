# SPDX-License-Identifier: Apache-2.0
"""``vtolft bench [--json] [--quick] [--only PARTS] [--out FILE] [--keep DIR]``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import ConfigError
from ..summary import json_safe
from . import EXTRA_PARTS, PARTS


def add_parsers(sub):
    b = sub.add_parser("bench", help="speed of every layer against its limits (each figure beside a baseline)",
                       description="Benchmark the controllers, the in-process loop, the ROS 2 lockstep and "
                                   "realtime loops, the recorder and the sweep; print a table (or JSON).")
    b.add_argument("--quick", action="store_true", help="short durations (under 2 minutes in all)")
    b.add_argument("--json", action="store_true",
                   help="print the results as one JSON object on stdout (the table then goes to stderr)")
    b.add_argument("--only", help=f"comma-separated parts: {', '.join(PARTS + EXTRA_PARTS)} (default: "
                                  f"{','.join(PARTS)}; profile only when named)")
    b.add_argument("--out", help="also write the JSON results to this file")
    b.add_argument("--keep", metavar="DIR", help="keep the runs, bags, logs and profiles in DIR "
                                                 "(default: a temporary directory, removed)")
    b.set_defaults(func=cmd_bench)


def parse_parts(spec: str | None) -> list:
    if not spec:
        return list(PARTS)
    parts = [p.strip() for p in spec.split(",") if p.strip()]
    known = PARTS + EXTRA_PARTS
    bad = [p for p in parts if p not in known]
    if bad:
        raise ConfigError(f"--only: unknown part(s) {', '.join(bad)}; choose from {', '.join(known)}")
    if not parts:
        raise ConfigError("--only: no part given")
    return [p for p in known if p in parts]


def command_line(args) -> str:
    """The vtolft command that reproduces these results."""
    words = ["vtolft", "bench"] + ["--quick"] * args.quick + ["--json"] * args.json
    for flag, value in (("--only", args.only), ("--out", args.out)):
        if value:
            words += [flag, value]
    return " ".join(words)


def cmd_bench(args) -> int:
    from . import runner
    parts = parse_parts(args.only)
    keep = Path(args.keep) if args.keep else None
    if keep is not None and keep.exists() and any(keep.iterdir()):
        raise ConfigError(f"--keep {keep}: directory exists and is not empty; choose another")
    doc = runner.run(parts, args.quick, workdir=keep)
    doc["meta"]["command"] = command_line(args)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(json_safe(doc), indent=2) + "\n")
    if args.json:
        # the JSON on stdout, the table on stderr (so both are seen, and stdout stays parseable)
        sys.stdout.write(json.dumps(json_safe(doc)) + "\n")
        print(runner.render(doc), file=sys.stderr)
    else:
        print(runner.render(doc))
    errors = [p for p, r in doc["results"].items() if isinstance(r, dict) and "error" in r]
    if errors:
        print(f"vtolft bench: part(s) failed: {', '.join(errors)} (see the results)", file=sys.stderr)
        return 1
    return 0
