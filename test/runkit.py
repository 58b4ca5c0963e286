# SPDX-License-Identifier: Apache-2.0
"""Scenario files the run tests share (in-process and real-process tests of the same defects)."""

from pathlib import Path

import yaml


def crash_scenario(tmp_path: Path) -> Path:
    """``hover`` shortened to 8 s with rotors 1 and 2 at 90 % loss from t = 3 s: the vehicle crashes."""
    doc = yaml.safe_load((Path(__file__).parent.parent / "config" / "scenarios" / "hover.yaml").read_text())
    doc.update(name="hover-crash", duration=8.0, steady_state_start=2.0,
               faults=[{"t": 3.0, "value": [0.9, 0.9, 0.0, 0.0]}])
    p = tmp_path / "hover-crash.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p
