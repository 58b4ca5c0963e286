# SPDX-License-Identifier: Apache-2.0
"""Bag analysis: the paper's metrics, fault-phase metrics, figures and reports (no rclpy needed).

- :func:`load_run` (``rundata``): a bag -> position-tick / attitude-tick numpy series (streaming).
- :func:`analyze_bag` (``analyze``): the `vtolft sim --json` summary + fault phases, saturation,
  estimator quality, ``partial`` and ``warnings``.
- :func:`write_report` (``report``): report.md + PNGs + analysis.json for one bag.
- :func:`compare_bags` (``compare``): several bags in the paper's table layout.

Imports are lazy so that ``vtolft`` starts fast.
"""

__all__ = ["load_run", "RunData", "analyze_bag", "Options", "write_report", "compare_bags", "default_report_dir"]


def __getattr__(name):
    if name in ("load_run", "RunData"):
        from . import rundata
        return getattr(rundata, name)
    if name in ("analyze_bag", "Options", "default_report_dir"):
        from . import analyze
        return getattr(analyze, name)
    if name == "write_report":
        from .report import write_report
        return write_report
    if name == "compare_bags":
        from .compare import compare_bags
        return compare_bags
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
