# SPDX-License-Identifier: Apache-2.0
"""Where the package's installed resources (config/*.yaml, config/scenarios/*.yaml) are.

No ROS imports at module level; ament_index_python is only tried as one of the fallbacks.
"""

import os
import sys
from contextlib import suppress
from pathlib import Path

from vtolft_ros.errors import ConfigError

PACKAGE_NAME = "vtolft_ros"
_PACKAGE_DIR = Path(__file__).resolve().parent


def _candidate_config_dirs():
    # <checkout>/config when this module runs from a source tree (checkout, editable install, colcon
    # --symlink-install), recognised by the package.xml next to the package directory
    root = _PACKAGE_DIR.parent
    if (root / "package.xml").is_file():
        yield root / "config"
    # ament index: ROS installs and colcon workspaces (needs AMENT_PREFIX_PATH).
    with suppress(Exception):  # not installed, not on AMENT_PREFIX_PATH, or a broken index entry
        from ament_index_python.packages import get_package_share_directory
        yield Path(get_package_share_directory(PACKAGE_NAME)) / "config"
    # <prefix>/share/vtolft_ros/config for the prefix this module is installed in
    # (<prefix>/lib/pythonX.Y/site-packages/vtolft_ros), e.g. `pip install --prefix`, colcon.
    for ancestor in list(_PACKAGE_DIR.parents)[:5]:
        yield ancestor / "share" / PACKAGE_NAME / "config"
    yield Path(sys.prefix) / "share" / PACKAGE_NAME / "config"


def config_dir() -> Path:
    """Directory holding the parameter files and ``scenarios/``.

    Looked up, first match wins: the source tree's ``config/`` (repo checkout or editable install),
    the ament index's share directory of ``vtolft_ros``, ``<prefix>/share/vtolft_ros/config`` of
    the prefix the package is installed in, and ``<sys.prefix>/share/vtolft_ros/config``.
    """
    tried = []
    for candidate in _candidate_config_dirs():
        if candidate.is_dir():
            return candidate
        tried.append(str(candidate))
    raise ConfigError(
        "cannot find the vtolft_ros config directory; looked in: " + os.pathsep.join(tried)
        + ". Install the package (./scripts/setup_venv.sh, pip install, or colcon build) or run from"
        " a source checkout."
    )
