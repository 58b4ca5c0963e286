# SPDX-License-Identifier: Apache-2.0
"""ROS packaging conventions: license, package.xml, dependencies, lint (ruff for ament_flake8/pep257), SPDX.

ruff's rule set and why it differs from ament_flake8 / ament_pep257 is written down in ruff.toml; mypy's
settings (which files, which checks) in mypy.ini.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))
import spdx_headers  # noqa: E402

#: rosdep key -> the Python module it provides
KEY_MODULES = {"python3-numpy": "numpy", "python3-yaml": "yaml", "python3-matplotlib": "matplotlib",
               "python3-tqdm": "tqdm", "python3-pytest": "pytest", "python3-hypothesis": "hypothesis",
               "python3-rosbags-pip": "rosbags", "python3-websockets": "websockets"}
#: imported modules without a rosdep key: from PyPI through setup.py (install_requires or an extra)
NO_ROSDEP_KEY = {"mcap": "install_requires mcap", "mcap_ros2": "install_requires mcap-ros2-support",
                 "foxglove": "install_requires foxglove-sdk", "mpl_toolkits": "part of matplotlib",
                 "distributed": "extra dask (vtolft sweep --dask)", "dask": "extra dask"}


def _deps():
    root = ET.parse(REPO / "package.xml").getroot()
    out = {}
    for tag in ("exec_depend", "test_depend", "depend", "build_depend"):
        out[tag] = {e.text.strip() for e in root.findall(tag)}
    return root, out


def _imports(path: Path) -> set:
    tops = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            tops.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
    return tops


def _third_party(paths) -> dict:
    used = {}
    local = {"vtolft_ros", "conftest", "nodekit", "spdx_headers"} | {p.stem for p in (REPO / "test").glob("*.py")}
    for path in paths:
        for top in _imports(path):
            if top in sys.stdlib_module_names or top in local:
                continue
            used.setdefault(top, str(path.relative_to(REPO)))
    return used


def test_license_is_apache_2():
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    root, _ = _deps()
    assert root.findtext("license") == "Apache-2.0"


def test_package_xml_has_urls_and_is_schema_shaped():
    root, _ = _deps()
    urls = {u.get("type", "website"): u.text for u in root.findall("url")}
    assert "repository" in urls and all(u.startswith("https://") for u in urls.values())
    order = [c.tag for c in root]
    assert order.index("license") < order.index("url") < order.index("exec_depend")   # REP 149 order


def test_every_import_is_declared_in_package_xml():
    """Every third-party module the package, its launch file or its tests import has a package.xml key
    (exec_depend for the package and launch file, test_depend for the tests), or is named in
    NO_ROSDEP_KEY with where it comes from."""
    _, deps = _deps()
    run = deps["exec_depend"] | deps["depend"]
    test = run | deps["test_depend"]
    provides = {KEY_MODULES.get(k, k): k for k in test}

    def undeclared(paths, keys):
        out = {}
        for top, where in _third_party(paths).items():
            if top in NO_ROSDEP_KEY:
                continue
            key = provides.get(top)
            if key is None or key not in keys:
                out[top] = where
        return out

    pkg = sorted((REPO / "vtolft_ros").rglob("*.py")) + sorted((REPO / "launch").glob("*.py"))
    assert not undeclared(pkg, run), "imported but not an exec_depend in package.xml: " + str(undeclared(pkg, run))
    tests = sorted((REPO / "test").glob("*.py"))
    assert not undeclared(tests, test), "imported by the tests but not declared: " + str(undeclared(tests, test))


def test_install_requires_has_no_ros_wheels():
    import importlib.metadata
    reqs = importlib.metadata.requires("vtolft_ros") or []
    plain = [r for r in reqs if "extra ==" not in r]
    assert plain and not [r for r in plain if r.lower().startswith("ros-")], plain
    assert any(r.startswith("ros-jazzy-rclpy") and 'extra == "pypi-ros"' in r for r in reqs), reqs


def test_plain_pip_install_resolves_no_ros_jazzy_wheel(tmp_path):
    """`pip install .` (dry run, resolving every dependency as on a fresh machine) picks no ros-jazzy-* wheel."""
    report = tmp_path / "report.json"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet",
                           "--disable-pip-version-check", "--no-build-isolation", "--report", str(report), str(REPO)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 and os.environ.get("CI") != "true" and "connection" in proc.stderr.lower():
        pytest.skip(f"no package index reachable: {proc.stderr[-300:]}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    names = sorted(i["metadata"]["name"].lower() for i in json.loads(report.read_text())["install"])
    assert "vtolft-ros" in names or "vtolft_ros" in names
    assert not [n for n in names if n.startswith("ros-jazzy")], names


def test_ruff_passes_with_the_configured_rules():
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.fail("ruff is not installed: it is in the test extra (pip install -e '.[test]')")
    proc = subprocess.run([ruff, "check", "--no-cache", "."], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_mypy_passes_on_core_and_wire(tmp_path):
    """The type checker on the files mypy.ini names (the pure core and the wire codecs); fails on any error."""
    if importlib.util.find_spec("mypy") is None:
        pytest.fail("mypy is not installed: it is in the test extra (pip install -e '.[test]')")
    proc = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(REPO / "mypy.ini"),
                           "--cache-dir", str(tmp_path / "mypy-cache")],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "Success: no issues found" in proc.stdout, proc.stdout


def test_every_python_file_has_the_spdx_header():
    missing = [str(p.relative_to(REPO)) for p in spdx_headers.python_files() if
               not spdx_headers.has_header(p.read_text(encoding="utf-8"))]
    assert not missing, f"run python3 scripts/spdx_headers.py; missing in: {missing}"


def test_spdx_script_is_idempotent_and_keeps_shebang_and_encoding():
    a = "#!/usr/bin/env python3\n# -*- coding: utf-8 -*-\n\"\"\"Doc.\"\"\"\nx = 1\n"
    b = spdx_headers.with_header(a)
    assert b.splitlines()[:3] == ["#!/usr/bin/env python3", "# -*- coding: utf-8 -*-", spdx_headers.HEADER]
    assert spdx_headers.with_header(b) == b
    assert b.replace(spdx_headers.HEADER + "\n", "") == a
    assert spdx_headers.with_header("") == spdx_headers.HEADER + "\n"
