# SPDX-License-Identifier: Apache-2.0
"""The README stays true: topic table, the CI command, bundled names."""

import re
from pathlib import Path

from vtolft_ros.core.scenario import list_presets, list_scenarios
from vtolft_ros.topics import markdown_table

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def test_topic_table_matches_the_topic_contract():
    assert markdown_table() in README


def test_ci_runs_exactly_the_readme_test_command():
    blocks = re.findall(r"```bash\n(.*?)\n```", README, re.S)
    test_cmd = next(b for b in blocks if "pytest" in b)
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln and not ln.startswith(("#", "set ", "cd "))]
    assert ci[-1].strip() == test_cmd.strip()


def test_readme_names_only_bundled_scenarios_and_presets():
    for name in re.findall(r"`(paper-sim|case\d(?:-ex\d)?|hover|figure-eight)`", README):
        assert name in list_scenarios() or name in list_presets(), name
    for name in ("paper-experiment", "paper-experiment-printed", "paper-sim"):
        assert name in list_presets()


def test_no_unfilled_placeholders():
    assert not re.search(r"\b[A-Z_]+_SECTION\b", README)
