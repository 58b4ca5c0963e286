# SPDX-License-Identifier: Apache-2.0
"""Shared test setup: isolate ROS 2 traffic of this test process, make the ament index find us.

Runs at import time, i.e. before any test module (and so before rclpy) is imported:

* ROS_DOMAIN_ID: a domain id in 1..101 reserved for this test process with the same lock files
  `vtolft run` uses (vtolft_ros.orchestrate.DomainLease; never 0, the default domain), so
  concurrent test runs, the runs they start and other ROS graphs never see each other.
* ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: no discovery traffic leaves the machine.
* AMENT_PREFIX_PATH gets sys.prefix (where the editable install puts the ament marker), which
  the PyPI ROS wheels do not set, so ament_index_python.get_package_prefix('vtolft_ros') works.

Child processes inherit these through os.environ.
"""

import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent

from vtolft_ros.orchestrate import DomainLease  # noqa: E402  (no rclpy import)

_LEASE = DomainLease()          # held for the life of the test process
ROS_DOMAIN_ID = _LEASE.id
os.environ["ROS_DOMAIN_ID"] = str(ROS_DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; would conflict with the range above
os.environ.pop("ROS_STATIC_PEERS", None)
_ament = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
if sys.prefix not in _ament:
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix] + _ament)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The checkout this test suite belongs to."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    """ROS_DOMAIN_ID of this test process (also in os.environ)."""
    return ROS_DOMAIN_ID


def pytest_configure(config):
    # also declared in setup.cfg [tool:pytest]; repeated here in case another ini file wins
    config.addinivalue_line("markers", "slow: takes more than a few seconds (colcon build, closed-loop runs)")
