# SPDX-License-Identifier: Apache-2.0
"""ament_python package vtolft_ros (setuptools; builds with pip and with colcon).

Executables must end up in <prefix>/lib/vtolft_ros/ for `ros2 run vtolft_ros X`:

* colcon (`setup.py install` / `setup.py develop`): setup.cfg points install_scripts /
  script_dir at $base/lib/vtolft_ros, so the setuptools console scripts land there, with the
  shebang of the Python colcon runs. Nothing else is installed into lib/vtolft_ros.
* pip (always builds a wheel: bdist_wheel or, for `pip install -e`, editable_wheel): console
  scripts go to <prefix>/bin and setup.cfg is ignored for them, so the wheel additionally ships
  the tracked wrappers scripts/lib/<name> as data files for lib/vtolft_ros. They are sh/Python
  polyglots that pick <prefix>/bin/python3 at run time (pip does not rewrite data-file
  shebangs). They are added only for wheel builds, so they never collide with the colcon
  console scripts. (If they were always added, the colcon result would depend on command order
  and mtimes: a plain build happens to end with the console scripts, but a --symlink-install
  rebuild after a plain one, which runs symlink_data --force, replaces them with symlinks to the
  wrappers; test/test_packaging.py builds exactly that sequence.)
"""

import glob
import os
import sys

from setuptools import find_packages, setup

try:
    from setuptools.command.editable_wheel import editable_wheel as _editable_wheel
except ImportError:  # setuptools < 64: no PEP 660 editable installs at all
    _editable_wheel = None

package_name = "vtolft_ros"
HERE = os.path.dirname(os.path.abspath(__file__))

#: executable name -> module whose main() it runs; each has a wrapper in scripts/lib/<name>
EXECUTABLES = {
    "vtolft": "vtolft_ros.cli",
    "position_controller": "vtolft_ros.nodes.position_controller",
    "attitude_controller": "vtolft_ros.nodes.attitude_controller",
    "plant_simulator": "vtolft_ros.nodes.plant_simulator",
    "recorder": "vtolft_ros.bag.recorder",
    "loop": "vtolft_ros.nodes.loop",
    "scenario_player": "vtolft_ros.nodes.scenario_player",
    "fault_estimator": "vtolft_ros.nodes.fault_estimator",
}

WHEEL_COMMANDS = {"bdist_wheel", "editable_wheel"}


def _sorted_glob(pattern):
    # relative paths: colcon and setuptools want data_files relative to setup.py
    return sorted(os.path.relpath(p, HERE) for p in glob.glob(os.path.join(HERE, pattern)))


def _wrappers():
    paths = []
    for name, module in EXECUTABLES.items():
        path = os.path.join("scripts", "lib", name)
        full = os.path.join(HERE, path)
        with open(full, encoding="utf-8") as f:
            text = f.read()
        if f'MODULE = "{module}"' not in text or not os.access(full, os.X_OK):
            sys.exit(f"setup.py: {path} must be an executable wrapper for {module}")
        paths.append(path)
    return paths


data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
    ("share/" + package_name, ["package.xml"]),
    ("share/" + package_name + "/config", _sorted_glob("config/*.yaml") + _sorted_glob("config/*.xml")),
    ("share/" + package_name + "/config/scenarios", _sorted_glob("config/scenarios/*.yaml")),
    ("share/" + package_name + "/launch", _sorted_glob("launch/*.launch.py")),
    ("share/" + package_name + "/foxglove", _sorted_glob("foxglove/*.json")),
]
if WHEEL_COMMANDS.intersection(sys.argv[1:]):
    data_files.append(("lib/" + package_name, _wrappers()))

cmdclass = {}
if _editable_wheel is not None:

    class editable_wheel(_editable_wheel):
        """Also put data_files into the editable wheel (as copies, like a normal install).

        setuptools' editable_wheel means to install data files "as non editable", but its
        _run_install("data") asks the distribution for has_data(), which does not exist
        (distutils calls it has_data_files()), so `pip install -e` silently drops data_files:
        no ament marker, no share/vtolft_ros, no lib/vtolft_ros wrappers.
        test/test_packaging.py checks the editable install in .venv for exactly these files.
        """

        def _run_install(self, category):
            if category == "data":
                if self.distribution.has_data_files():
                    self.run_command("install_data")  # runs at most once per build
            else:
                super()._run_install(category)

    cmdclass["editable_wheel"] = editable_wheel

setup(
    name=package_name,
    cmdclass=cmdclass,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=data_files,
    python_requires=">=3.10",
    # No ROS wheels here (ament_python convention: ROS dependencies are package.xml's, from apt or a
    # workspace), so `pip install .` next to an apt-installed ROS 2 never pulls in a second rclpy.
    # Without an installed ROS 2, the extra "pypi-ros" brings the ROS 2 Jazzy PyPI wheels
    # (scripts/setup_venv.sh installs ".[pypi-ros,test]").
    install_requires=[
        "setuptools",
        "numpy",
        "pyyaml",
        "mcap",
        "mcap-ros2-support",
        "tqdm",
        "matplotlib",
        "foxglove-sdk>=0.30",
    ],
    extras_require={
        "pypi-ros": [
            "ros-jazzy-rclpy[fastrtps]==7.1.6",
            "ros-jazzy-common-interfaces",
        ],
        "test": [
            "pytest",
            # the suite runs on every core (-n auto, one test file per worker: the README's test command)
            "pytest-xdist",
            "hypothesis",
            "rosbags",
            # for the no-build-isolation pip install in test/test_packaging.py
            "setuptools>=64",
            "wheel",
            # vtolft sweep --dask is tested with a LocalCluster
            "dask[distributed]",
            # the WebSocket client of the Foxglove live-view test; ruff and mypy (with the PyYAML stubs)
            # for the lint and type-check tests (ruff.toml, mypy.ini)
            "websockets",
            "ruff",
            "mypy",
            "types-PyYAML",
        ],
        "dask": ["dask[distributed]"],
    },
    zip_safe=False,
    maintainer="vtolft_ros maintainers",
    maintainer_email="maintainer@vtolft-ros.invalid",
    description="Dynamics-estimator based robust fault-tolerant control for VTOL UAVs (ROS 2 Jazzy)",
    license="Apache-2.0",
    url="https://vtolft-ros.invalid/vtolft_ros",
    entry_points={
        "console_scripts": [f"{name} = {module}:main" for name, module in EXECUTABLES.items()],
    },
)
