#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Add ``# SPDX-License-Identifier: Apache-2.0`` to every Python file of the repository that lacks it.

    python3 scripts/spdx_headers.py           # add where missing (idempotent), list the files changed
    python3 scripts/spdx_headers.py --check   # change nothing; exit 1 naming the files without it

The line goes first, or right after a shebang and/or a PEP 263 encoding line. Files under .venv,
build, install, log, runs and dot-directories are skipped. Deterministic: files in sorted order,
nothing else in a file changes (test/test_conventions.py checks the result).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

HEADER = "# SPDX-License-Identifier: Apache-2.0"
ROOT = Path(__file__).resolve().parent.parent
SKIP_DIRS = {".venv", "venv", "build", "install", "log", "runs", "node_modules", "__pycache__"}
_ENCODING = re.compile(r"^[ \t\f]*#.*?coding[:=][ \t]*[-\w.]+")


def python_files(root: Path = ROOT) -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS and not d.startswith("."))
        out.extend(Path(dirpath) / f for f in sorted(filenames) if f.endswith(".py"))
    return out


def has_header(text: str) -> bool:
    return any(line.strip() == HEADER for line in text.splitlines()[:3])


def with_header(text: str) -> str:
    """``text`` with the SPDX line inserted after any shebang / encoding line (unchanged if present)."""
    if has_header(text):
        return text
    lines = text.splitlines(keepends=True)
    i = 0
    if lines and lines[0].startswith("#!"):
        i = 1
    if len(lines) > i and _ENCODING.match(lines[i]):
        i += 1
    newline = "\r\n" if lines and lines[0].endswith("\r\n") else "\n"
    return "".join(lines[:i]) + HEADER + newline + "".join(lines[i:])


def main(argv: list[str]) -> int:
    check = "--check" in argv
    missing = []
    for path in python_files():
        text = path.read_text(encoding="utf-8")
        new = with_header(text)
        if new != text:
            missing.append(path.relative_to(ROOT))
            if not check:
                path.write_text(new, encoding="utf-8")
    for p in missing:
        print(f"{'missing' if check else 'added'}: {p}")
    if check and missing:
        print(f"{len(missing)} file(s) without '{HEADER}': run python3 scripts/spdx_headers.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
