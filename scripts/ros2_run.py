#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Stand-in for `ros2 run PACKAGE EXECUTABLE [ARGS...]` (ros2cli is not on PyPI).

    .venv/bin/python scripts/ros2_run.py vtolft_ros plant_simulator --ros-args -p use_sim_time:=true

Does what `ros2 run` does: finds PACKAGE's prefix in the ament index (AMENT_PREFIX_PATH, to
which this script adds the running interpreter's sys.prefix, as the PyPI ROS wheels do not set
it) and execs <prefix>/lib/PACKAGE/EXECUTABLE with the remaining arguments.
"""

import os
import sys


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2 or argv[0] in ("-h", "--help"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    package, executable, args = argv[0], argv[1], argv[2:]
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(paths + [sys.prefix])
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        print(f"Package '{package}' not found (AMENT_PREFIX_PATH={os.environ['AMENT_PREFIX_PATH']})",
              file=sys.stderr)
        return 1
    path = os.path.join(prefix, "lib", package, executable)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        print(f"No executable found: {path}", file=sys.stderr)
        return 1
    os.execv(path, [path] + args)
    return 1  # not reached


if __name__ == "__main__":
    sys.exit(main())
