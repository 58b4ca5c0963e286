#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Line counts of the package (issue 12's measure): all lines, and code lines.

``python scripts/count_lines.py [DIR]`` prints, per sub-package and in total, every line of the ``.py``
files (``cat | wc -l``, the measure the issue's before/after figures use) and the code lines: not
blank, not a comment, not part of a docstring (a string statement). ``--files`` lists each file.
"""

from __future__ import annotations

import ast
import io
import sys
import tokenize
from pathlib import Path


def code_lines(source: str) -> int:
    """Lines holding a token other than a comment, newline or docstring."""
    doc_lines: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for stmt in body:
                if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) \
                        and isinstance(stmt.value.value, str):
                    doc_lines.update(range(stmt.lineno, stmt.end_lineno + 1))
    lines: set[int] = set()
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
            tokenize.ENDMARKER, tokenize.ENCODING}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in skip:
            lines.update(r for r in range(tok.start[0], tok.end[0] + 1) if r not in doc_lines)
    return len(lines)


def main(argv: list[str]) -> int:
    files_flag = "--files" in argv
    args = [a for a in argv if a != "--files"]
    root = Path(args[0] if args else Path(__file__).resolve().parent.parent / "vtolft_ros")
    groups: dict[str, list[int]] = {}
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        total, code = text.count("\n") + (0 if text.endswith("\n") or not text else 1), code_lines(text)
        rel = path.relative_to(root)
        key = rel.parts[0] if len(rel.parts) > 1 else "(top)"
        g = groups.setdefault(key, [0, 0])
        g[0] += total
        g[1] += code
        if files_flag:
            print(f"{total:6d} {code:6d}  {rel}")
    print(f"{'lines':>6} {'code':>6}")
    for key, (total, code) in sorted(groups.items()):
        print(f"{total:6d} {code:6d}  {key}")
    print(f"{sum(g[0] for g in groups.values()):6d} {sum(g[1] for g in groups.values()):6d}  total")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
