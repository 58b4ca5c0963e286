# SPDX-License-Identifier: Apache-2.0
"""Bag analysis: the paper's metrics, fault-phase metrics, figures and reports (no rclpy needed).

- :func:`load_run` (``rundata``): a bag -> position-tick / attitude-tick numpy series (streaming).
- :func:`analyze_bag` (``analyze``): the `vtolft sim --json` summary + fault phases, saturation,
  estimator quality, ``partial`` and ``warnings``.
- :func:`write_report` (``report``): report.md + PNGs + analysis.json for one bag.
- :func:`compare_bags` (``compare``): several bags in the paper's table layout.

Imports are lazy so that ``vtolft`` starts fast.
"""

#: name -> the module that defines it
_MODULE = {"load_run": "rundata", "RunData": "rundata", "analyze_bag": "analyze", "Options": "analyze",
           "default_report_dir": "analyze", "write_report": "report", "compare_bags": "compare"}
__all__ = list(_MODULE)


def __getattr__(name):
    if name not in _MODULE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    return getattr(importlib.import_module(f"{__name__}.{_MODULE[name]}"), name)
