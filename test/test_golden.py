# SPDX-License-Identifier: Apache-2.0
"""Golden metrics: every bundled scenario x controller against test/golden_metrics.json.

A failure means a change moved a metric. If the change is intended, regenerate the file (and commit it with
the change, so the diff shows in review):

    .venv/bin/python -m vtolft_ros.studies.golden test/golden_metrics.json
"""

import json
from pathlib import Path

import pytest

from vtolft_ros.core import params as P
from vtolft_ros.core.scenario import load_scenario
from vtolft_ros.studies import golden as G

GOLDEN = json.loads((Path(__file__).parent / "golden_metrics.json").read_text())["runs"]


@pytest.fixture(scope="module")
def computed():
    """Every pair simulated once for the module (in-process)."""
    return {f"{s}/{c}": G.summary(s, c) for s, c in G.pairs()}


def test_the_golden_file_covers_every_bundled_pair():
    assert sorted(GOLDEN) == sorted(f"{s}/{c}" for s, c in G.pairs())


@pytest.mark.parametrize("key", sorted(f"{s}/{c}" for s, c in G.pairs()))
def test_metrics_match_the_golden_file(computed, key):
    diff = G.differences(computed[key], GOLDEN[key])
    assert not diff, (f"{key}: " + "; ".join(diff) + "\nIf intended: .venv/bin/python -m vtolft_ros.studies.golden "
                      "test/golden_metrics.json")


@pytest.mark.parametrize("group,field,scenario,controller", [
    ("position", "k1", "hover", "proposed"),          # paper-experiment, the proposed controller's gains
    ("attitude", "k3", "case1", "nonsingular"),
    ("pid", "vel_p", "hover", "pid"),                 # paper-experiment, the PID baseline's gains
])
def test_a_20_percent_gain_change_fails_the_golden_comparison(group, field, scenario, controller):
    sc = load_scenario(scenario)
    old = getattr(getattr(sc.params, group), field)
    new = tuple(1.2 * x for x in old) if isinstance(old, tuple) else 1.2 * old
    prm = P.replace(sc.params, **{group: {field: new}})
    assert G.differences(G.summary(sc, controller, params=prm), GOLDEN[f"{scenario}/{controller}"])
