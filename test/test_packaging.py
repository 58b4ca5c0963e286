# SPDX-License-Identifier: Apache-2.0
"""Packaging: the three ways the package gets installed all give a working ROS 2 layout.

a. the editable install made by scripts/setup_venv.sh in this venv (what `ros2 run` would use),
b. a fresh non-editable `pip install --prefix`,
c. `colcon build` (plain and --symlink-install) in a throwaway workspace,
plus package.xml consistency and the pure-core rule (vtolft_ros/core imports no ROS).

Tests that execute a node module skip while that module does not exist yet (others write them).
"""

import ast
import re
import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PKG = "vtolft_ros"
WRAPPER_MARKER = "# vtolft_ros executable wrapper:"


def _executables():
    """EXECUTABLES from setup.py (name -> module), read without running setup.py."""
    tree = ast.parse((REPO / "setup.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "EXECUTABLES" for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py defines no EXECUTABLES dict")


EXECUTABLES = _executables()
NODES = ("position_controller", "attitude_controller", "plant_simulator", "recorder", "loop")


def _module_exists(module):
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # a parent package is missing
        return False


def _source_configs():
    files = (sorted((REPO / "config").glob("*.yaml")) + sorted((REPO / "config").glob("*.xml"))
             + sorted((REPO / "config" / "scenarios").glob("*.yaml")))
    return [p.relative_to(REPO / "config") for p in files]


def _fresh_env(**extra):
    """Environment of a new shell: no venv activated, no PYTHONPATH, ROS bootstrap not done yet."""
    env = dict(os.environ)
    for key in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "_ROS_WHEELS_BOOTSTRAP_COMPLETE", "VTOLFT_PYTHON"):
        env.pop(key, None)
    venv_bin = os.path.normpath(os.path.join(sys.prefix, "bin"))
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and os.path.normpath(p) != venv_bin) or "/usr/bin:/bin"
    env.update(extra)
    return env


def _run(cmd, timeout=120, **kw):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)
    assert proc.returncode == 0, (f"{cmd} exited {proc.returncode}\n--- stdout\n{proc.stdout[-6000:]}"
                                  f"\n--- stderr\n{proc.stderr[-6000:]}")
    return proc


def _wrapper_check(wrapper, env, cwd):
    """Run an installed wrapper in VTOLFT_WRAPPER_CHECK mode; returns (interpreter, module file)."""
    env = dict(env, VTOLFT_WRAPPER_CHECK="1")
    out = _run([str(wrapper)], timeout=60, env=env, cwd=cwd).stdout
    fields = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
    return Path(os.path.normpath(fields["executable"])), Path(fields["module"]).resolve()


def _is_within(path, directory):
    try:
        Path(path).resolve().relative_to(Path(directory).resolve())
        return True
    except ValueError:
        return False


def _check_share(prefix):
    """Ament marker, package.xml and every config file of the checkout, identical, under prefix."""
    prefix = Path(prefix)
    marker = prefix / "share/ament_index/resource_index/packages" / PKG
    assert marker.is_file(), f"no ament marker {marker}"
    share = prefix / "share" / PKG
    assert (share / "package.xml").read_bytes() == (REPO / "package.xml").read_bytes(), \
        f"{share / 'package.xml'} differs from package.xml"
    assert (share / "config").is_dir()
    configs = _source_configs()
    assert configs, "config/ has no *.yaml"
    for rel in configs:
        installed = share / "config" / rel
        assert installed.is_file(), f"{installed} missing"
        assert installed.read_bytes() == (REPO / "config" / rel).read_bytes(), f"{installed} is stale"


def _copy_package(dst):
    """Copy what the package build needs (not .venv, build/, test data, ...) to dst."""
    dst = Path(dst)
    dst.mkdir(parents=True)
    for name in ("setup.py", "setup.cfg", "package.xml", "MANIFEST.in", "pyproject.toml"):
        if (REPO / name).is_file():
            shutil.copy2(REPO / name, dst / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("resource", "config", PKG, "scripts/lib"):
        shutil.copytree(REPO / name, dst / name, ignore=ignore, symlinks=True)
    return dst


def _tests_the_venv_install():
    """True if the tests run in this checkout's .venv (the setup_venv.sh layout, where the editable
    install is the package under test); not under `colcon test` in a workspace."""
    return Path(sys.prefix).resolve() == (REPO / ".venv").resolve()


venv_only = pytest.mark.skipif(not _tests_the_venv_install(),
                               reason="venv-layout check: the vtolft_ros under test is not this checkout installed "
                                      "editable into sys.prefix (e.g. under colcon test)")


# --------------------------------------------------------------------------------------------
# the tracked wrappers and the entry points


@venv_only
def test_wrappers_match_entry_points():
    wrappers = sorted(p.name for p in (REPO / "scripts/lib").iterdir())
    assert wrappers == sorted(EXECUTABLES), "scripts/lib/ must hold exactly one wrapper per EXECUTABLES entry"
    assert set(NODES) <= set(EXECUTABLES)
    assert EXECUTABLES["vtolft"] == "vtolft_ros.cli"
    template = (REPO / "scripts/lib/position_controller").read_text(encoding="utf-8")
    for name, module in EXECUTABLES.items():
        path = REPO / "scripts/lib" / name
        assert os.stat(path).st_mode & 0o777 == 0o755, f"{path} must be mode 755"
        expected = (template.replace("vtolft_ros.nodes.position_controller", module)
                    .replace("position_controller", name))
        assert path.read_text(encoding="utf-8") == expected, f"{path} differs from the common template"
    console = {ep.name: ep.value for ep in importlib.metadata.distribution(PKG).entry_points
               if ep.group == "console_scripts"}
    assert console == {name: f"{module}:main" for name, module in EXECUTABLES.items()}, \
        "installed entry points differ from setup.py: rerun ./scripts/setup_venv.sh"


def test_wrapper_is_valid_python_and_sh():
    text = (REPO / "scripts/lib/position_controller").read_text(encoding="utf-8")
    ast.parse(text)
    # sh only ever reads up to the final exec; that part must be valid sh
    sh_part = text[:text.index("exec python3")] + 'exec python3 "$0" "$@"\n'
    proc = subprocess.run(["sh", "-n"], input=sh_part, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr


# --------------------------------------------------------------------------------------------
# a. the editable install in this venv




@venv_only
def test_venv_install_layout():
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    assert sys.prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)
    prefix = Path(get_package_prefix(PKG))
    assert prefix.resolve() == Path(sys.prefix).resolve()
    assert Path(get_package_share_directory(PKG)).resolve() == (prefix / "share" / PKG).resolve()
    for name in EXECUTABLES:
        exe = prefix / "lib" / PKG / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing or not executable"
        assert exe.read_bytes() == (REPO / "scripts/lib" / name).read_bytes(), \
            f"{exe} is stale: rerun ./scripts/setup_venv.sh"
        assert (prefix / "bin" / name).is_file(), f"pip console script {prefix / 'bin' / name} missing"
    _check_share(prefix)
    dist = importlib.metadata.distribution(PKG)
    assert dist.version == "0.1.0"
    import vtolft_ros
    assert _is_within(vtolft_ros.__file__, REPO / PKG), "the venv's vtolft_ros is not the editable checkout"


@venv_only
def test_venv_config_dir_is_source_tree():
    from vtolft_ros.resources import config_dir

    assert config_dir() == REPO / "config"
    assert (config_dir() / "scenarios").is_dir()


@venv_only
def test_venv_wrapper_picks_venv_python(tmp_path):
    """The installed wrapper, run without an activated venv, uses the venv's Python.

    A stub module on PYTHONPATH stands in for the node so this runs before the nodes exist.
    """
    stub = tmp_path / "stub" / PKG / "nodes"
    stub.mkdir(parents=True)
    (stub.parent / "__init__.py").write_text("")
    (stub / "__init__.py").write_text("")
    (stub / "position_controller.py").write_text("def main():\n    raise SystemExit(7)\n")
    wrapper = Path(sys.prefix) / "lib" / PKG / "position_controller"
    env = _fresh_env(PYTHONPATH=str(tmp_path / "stub"))
    exe, module = _wrapper_check(wrapper, env, tmp_path)
    assert exe.parent.parent.resolve() == Path(sys.prefix).resolve(), f"wrapper ran {exe}, not the venv's Python"
    assert module == (stub / "position_controller.py").resolve()
    # without the check variable main() runs and its exit status is passed on
    proc = subprocess.run([str(wrapper), "--some-arg"], env=env, cwd=tmp_path, capture_output=True, timeout=60)
    assert proc.returncode == 7, proc.stderr


def test_ros2_run_helper(tmp_path):
    """scripts/ros2_run.py resolves the executable like `ros2 run` (ament index + lib/<pkg>/)."""
    stub = tmp_path / "stub" / PKG / "bag"
    stub.mkdir(parents=True)
    (stub.parent / "__init__.py").write_text("")
    (stub / "__init__.py").write_text("")
    (stub / "recorder.py").write_text("import sys\ndef main():\n    print('argv=' + repr(sys.argv[1:]))\n")
    env = _fresh_env(PYTHONPATH=str(tmp_path / "stub"))
    env.pop("AMENT_PREFIX_PATH", None)
    helper = [sys.executable, str(REPO / "scripts/ros2_run.py"), PKG]
    out = _run(helper + ["recorder", "--ros-args", "-r", "__ns:=/x"], env=env, cwd=tmp_path).stdout
    assert "argv=['--ros-args', '-r', '__ns:=/x']" in out
    assert subprocess.run(helper + ["no_such_node"], env=env, capture_output=True, timeout=60).returncode == 1


@venv_only
@pytest.mark.parametrize("name", sorted(EXECUTABLES))
def test_venv_wrapper_imports_module(name, tmp_path):
    import vtolft_ros
    exe, module = _wrapper_check(Path(sys.prefix) / "lib" / PKG / name, _fresh_env(), tmp_path)
    assert exe.parent.parent.resolve() == Path(sys.prefix).resolve()
    assert _is_within(module, Path(vtolft_ros.__file__).parent)
    assert module.with_suffix("").parts[-len(EXECUTABLES[name].split(".")):] == tuple(EXECUTABLES[name].split("."))


# --------------------------------------------------------------------------------------------
# b. fresh non-editable pip install


@pytest.fixture(scope="module")
def pip_prefix(tmp_path_factory):
    base = tmp_path_factory.mktemp("pip")
    src = _copy_package(base / "src")
    prefix = base / "prefix"
    # --ignore-installed: otherwise pip uninstalls the venv's (editable) vtolft_ros first
    _run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
          "--ignore-installed", "--disable-pip-version-check", "--no-compile", "--prefix", str(prefix),
          str(src)], timeout=180)
    return prefix


def _purelib(prefix):
    return Path(sysconfig.get_path("purelib", "posix_prefix", vars={"base": str(prefix), "platbase": str(prefix)}))


def test_pip_prefix_layout(pip_prefix):
    purelib = _purelib(pip_prefix)
    sources = sorted(p.relative_to(REPO) for p in (REPO / PKG).rglob("*.py") if "__pycache__" not in p.parts)
    missing = [str(p) for p in sources if not (purelib / p).is_file()]
    assert not missing, f"not installed (a package without __init__.py?): {missing}"
    for name in EXECUTABLES:
        exe = pip_prefix / "lib" / PKG / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing or not executable"
        assert exe.read_bytes() == (REPO / "scripts/lib" / name).read_bytes()
        console = pip_prefix / "bin" / name
        assert console.read_text().splitlines()[0] == "#!" + sys.executable
    _check_share(pip_prefix)


def test_pip_prefix_ament_and_config_dir(pip_prefix, tmp_path, monkeypatch):
    from ament_index_python.packages import get_package_prefix

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(pip_prefix))
    assert Path(get_package_prefix(PKG)) == pip_prefix
    code = ("import json, vtolft_ros; from vtolft_ros.resources import config_dir; "
            "print(json.dumps([vtolft_ros.__file__, str(config_dir())]))")
    env = _fresh_env(PYTHONPATH=str(_purelib(pip_prefix)))
    env.pop("AMENT_PREFIX_PATH", None)
    init, config = json.loads(_run([sys.executable, "-c", code], env=env, cwd=tmp_path).stdout)
    assert _is_within(init, _purelib(pip_prefix))
    assert Path(config) == pip_prefix / "share" / PKG / "config"


@pytest.mark.parametrize("name", sorted(EXECUTABLES))
def test_pip_prefix_wrapper_imports_module(name, pip_prefix, tmp_path):
    # no <prefix>/bin/python3 in a bare --prefix: VTOLFT_PYTHON selects the interpreter
    env = _fresh_env(PYTHONPATH=str(_purelib(pip_prefix)), VTOLFT_PYTHON=sys.executable)
    exe, module = _wrapper_check(pip_prefix / "lib" / PKG / name, env, tmp_path)
    assert exe == Path(sys.executable)
    assert _is_within(module, _purelib(pip_prefix))


# --------------------------------------------------------------------------------------------
# c. colcon


COLCON_REQUIREMENTS = ["colcon-common-extensions", "setuptools<80"]


def _colcon_dir():
    """colcon + its deps, pip --target-installed once per Python version and reused."""
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    tag = f"py{sys.version_info[0]}.{sys.version_info[1]}-" + "-".join(
        r.replace("<", "lt").replace(">", "gt").replace("=", "eq") for r in COLCON_REQUIREMENTS)
    target = cache / "vtolft_colcon" / tag
    if (target / ".complete").is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = target.parent / f".{tag}.{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    _run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
          "--target", str(staging), *COLCON_REQUIREMENTS], timeout=300)
    (staging / ".complete").write_text("")
    try:
        staging.rename(target)
    except OSError:  # another run finished first
        shutil.rmtree(staging, ignore_errors=True)
    return target


@pytest.fixture(scope="module")
def colcon_ws(tmp_path_factory):
    """A workspace with two install spaces: install/ (plain copy) and install_sym/ (built plain,
    then rebuilt with --symlink-install: colcon then passes --force to symlink_data, which is when
    any data file aimed at lib/vtolft_ros would replace the console scripts)."""
    colcon = _colcon_dir()
    ws = tmp_path_factory.mktemp("ws")
    _copy_package(ws / "src" / PKG)
    env = _fresh_env(PYTHONPATH=str(colcon), COLCON_HOME=str(ws / ".colcon_home"))
    for key in [k for k in env if k.startswith("COLCON") and k != "COLCON_HOME"]:
        del env[key]
    # colcon runs setup.py with the interpreter it runs under (sys.executable): the venv's
    # Python, the one with rclpy, as /usr/bin/python3 would be on a ROS machine.
    cmd = [sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())",
           "--log-base", "log", "build", "--packages-select", PKG, "--executor", "sequential",
           "--event-handlers", "console_direct+"]
    logs = {}
    for install, extra in (("install", []), ("install_sym", []), ("install_sym", ["--symlink-install"])):
        build = install.replace("install", "build")
        proc = _run(cmd + ["--build-base", build, "--install-base", install] + extra, env=env, cwd=ws, timeout=240)
        logs[install] = logs.get(install, "") + proc.stdout + proc.stderr
    return ws, logs


def _colcon_env_probe(ws, install):
    """Source <install>/setup.bash in a fresh shell and report what a ROS user would get."""
    probe = textwrap.dedent(f"""
        import importlib, importlib.metadata, importlib.util, json, os, sys
        from ament_index_python.packages import get_package_prefix
        from vtolft_ros.resources import config_dir
        import vtolft_ros
        site = [p for p in sys.path if p.startswith({str(ws / install)!r})]
        eps = {{}}
        for dist in importlib.metadata.distributions(path=site + [{str(ws / install.replace('install', 'build') / PKG)!r}]):
            if dist.metadata["Name"] == {PKG!r}:
                eps.update({{ep.name: ep.value for ep in dist.entry_points if ep.group == "console_scripts"}})
        loaded = {{}}
        for name, value in eps.items():
            module = value.split(":")[0]
            if importlib.util.find_spec(module.rsplit(".", 1)[0]) and importlib.util.find_spec(module):
                loaded[name] = importlib.import_module(module).__file__
        print(json.dumps(dict(prefix=get_package_prefix({PKG!r}), config=str(config_dir()),
                              init=vtolft_ros.__file__, eps=eps, loaded=loaded)))
    """)
    script = f'. "{ws / install}/setup.bash" && exec "{sys.executable}" -c "$PROBE"'
    env = _fresh_env(PROBE=probe)
    env.pop("AMENT_PREFIX_PATH", None)
    return json.loads(_run(["bash", "-c", script], env=env, cwd=ws).stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("install", ["install", "install_sym"])
def test_colcon_build(colcon_ws, install):
    ws, logs = colcon_ws
    assert "doesn't explicitly install" not in logs[install], logs[install]
    prefix = ws / install / PKG
    for name, module in EXECUTABLES.items():
        exe = prefix / "lib" / PKG / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing or not executable"
        assert not exe.is_symlink(), f"{exe} is a symlink ({os.readlink(exe)}), expected colcon's console script"
        text = exe.read_text(encoding="utf-8")
        # the setuptools console script, not our pip-only wrapper (no collision in lib/vtolft_ros)
        assert WRAPPER_MARKER not in text, f"{exe} is the pip wrapper, expected colcon's console script"
        assert text.splitlines()[0] == "#!" + sys.executable
    _check_share(prefix)

    info = _colcon_env_probe(ws, install)
    assert Path(info["prefix"]) == prefix
    assert info["eps"] == {name: f"{module}:main" for name, module in EXECUTABLES.items()}
    if install == "install":  # a real copy in the install space
        assert _is_within(info["init"], prefix)
        assert Path(info["config"]) == prefix / "share" / PKG / "config"
    else:  # --symlink-install: the package and config are the workspace sources
        assert _is_within(info["init"], ws / "src" / PKG / PKG)
        assert Path(info["config"]) == ws / "src" / PKG / "config"
    src = ws / "src" / PKG  # the copy that was built (the checkout may have changed since)
    for name, module in EXECUTABLES.items():
        rel = Path(*module.split("."))
        if (src / rel.with_suffix(".py")).is_file() or (src / rel / "__init__.py").is_file():
            assert name in info["loaded"], f"{module} not importable in the colcon environment"


# --------------------------------------------------------------------------------------------
# d. package.xml


PYTHON_KEYS = {"python3-numpy": "numpy", "python3-yaml": "yaml", "python3-matplotlib": "matplotlib",
               "python3-tqdm": "tqdm", "python3-pytest": "pytest", "python3-hypothesis": "hypothesis",
               "python3-rosbags-pip": "rosbags", "python3-websockets": "websockets"}
#: ROS packages by name (not recognisable by a suffix); launch and launch_ros only for launch/*.launch.py
ROS_KEYS = {"ament_index_python", "rosidl_parser", "rmw_dds_common", "launch", "launch_ros"}
#: keys importable only where the ros2 command line / launch is installed (../shared/ros2-tools here)
LAUNCH_KEYS = {"launch", "launch_ros"}
REQUIRED_EXEC = {"rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "sensor_msgs", "trajectory_msgs",
                 "rosgraph_msgs", "diagnostic_msgs", "builtin_interfaces", "python3-numpy", "python3-yaml"}


def _manifest():
    root = ET.parse(REPO / "package.xml").getroot()
    return root, {tag: {e.text.strip() for e in root.findall(tag)} for tag in ("exec_depend", "test_depend", "depend")}


def _is_ros_package(top):
    return top == "rclpy" or top in ROS_KEYS or top.endswith(("_msgs", "_srvs", "_interfaces"))


def _imported_top_levels(path):
    tops = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            tops.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__")):
            tops.add(node.args[0].value.split(".")[0])
    return tops


def test_package_xml():
    root, deps = _manifest()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PKG
    assert root.findtext("version") == importlib.metadata.version(PKG)
    import vtolft_ros
    assert root.findtext("version") == vtolft_ros.__version__
    assert root.findtext("license") == "Apache-2.0"
    assert root.find("maintainer").get("email")
    assert root.findtext("export/build_type") == "ament_python"
    assert REQUIRED_EXEC <= deps["exec_depend"] | deps["depend"], REQUIRED_EXEC - deps["exec_depend"]
    assert "python3-pytest" in deps["test_depend"]


def test_package_xml_exec_depends_importable():
    _, deps = _manifest()
    for key in sorted(deps["exec_depend"] | deps["depend"] | deps["test_depend"]):
        module = PYTHON_KEYS.get(key, key)
        assert key in PYTHON_KEYS or _is_ros_package(key), f"unknown dependency key {key}: extend PYTHON_KEYS"
        if key in LAUNCH_KEYS and not _module_exists(module):
            continue   # the launch file's; covered by test_ros2_cli.py where ros2 launch is installed
        assert _module_exists(module), f"{key} ({module}) is not importable in {sys.prefix}"
        if key.endswith("_msgs") or key == "builtin_interfaces":
            assert _module_exists(module + ".msg"), f"{module}.msg is not importable"


def test_package_xml_lists_every_imported_ros_package():
    _, deps = _manifest()
    declared = deps["exec_depend"] | deps["depend"]
    used = {}
    for path in sorted((REPO / PKG).rglob("*.py")) + sorted((REPO / "launch").glob("*.py")):
        for top in _imported_top_levels(path):
            if _is_ros_package(top):
                used.setdefault(top, path.relative_to(REPO))
    missing = {top: str(where) for top, where in used.items() if top not in declared}
    assert not missing, f"imported but not an exec_depend in package.xml: {missing}"


# --------------------------------------------------------------------------------------------
# e. the pure core


def _is_forbidden_in_core(top):
    return _is_ros_package(top) or top.startswith(("rclpy", "rosidl", "rcl_", "ament_index"))


def test_forbidden_import_detector_catches_violations(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(textwrap.dedent("""
        import numpy as np
        import rclpy.node
        from geometry_msgs.msg import Vector3
        def f():
            from builtin_interfaces.msg import Time
            import importlib
            return importlib.import_module("std_msgs.msg"), __import__("ament_index_python")
    """))
    found = {t for t in _imported_top_levels(bad) if _is_forbidden_in_core(t)}
    assert found == {"rclpy", "geometry_msgs", "builtin_interfaces", "std_msgs", "ament_index_python"}


def _core_modules():
    core = REPO / PKG / "core"
    files = sorted(p for p in core.rglob("*.py") if "__pycache__" not in p.parts)
    if not files:
        pytest.skip("vtolft_ros/core has no modules yet")
    return files


def test_core_imports_no_ros_statically():
    offenders = {}
    for path in _core_modules():
        bad = sorted(t for t in _imported_top_levels(path) if _is_forbidden_in_core(t))
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert not offenders, f"vtolft_ros/core must not import ROS: {offenders}"


def test_core_imports_no_ros_transitively(tmp_path):
    modules = [".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__") for p in _core_modules()]
    code = textwrap.dedent(f"""
        import importlib, json, sys
        errors = {{}}
        for m in {modules!r}:
            try:
                importlib.import_module(m)
            except Exception as e:
                errors[m] = f"{{type(e).__name__}}: {{e}}"
        ros = sorted(n for n in sys.modules if n.split(".")[0] in ("rclpy", "rosidl_runtime_py", "ament_index_python")
                     or n.split(".")[0].endswith(("_msgs", "_srvs", "_interfaces")))
        print(json.dumps(dict(errors=errors, ros=ros)))
    """)
    out = json.loads(_run([sys.executable, "-c", code], cwd=tmp_path).stdout.strip().splitlines()[-1])
    assert not out["ros"], f"importing vtolft_ros.core pulls in ROS modules: {out['ros']}"
    assert not out["errors"], f"vtolft_ros.core modules fail to import: {out['errors']}"


def _copy_tests(src):
    """What `colcon test` needs besides the package: the tests and the files they check."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    for name in ("test", "launch", "foxglove", ".ci"):
        if not (src / name).exists():
            shutil.copytree(REPO / name, src / name, ignore=ignore)
    for name in ("ruff.toml", "LICENSE", "README.md"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "scripts", src / "scripts", ignore=ignore, dirs_exist_ok=True)


@pytest.fixture(scope="module")
def colcon_test_ws(colcon_ws):
    """`colcon test` in the workspace colcon_ws built (its plain install space, tests added to the source)."""
    ws, _logs = colcon_ws
    _copy_tests(ws / "src" / PKG)
    colcon = _colcon_dir()
    env = _fresh_env(PYTHONPATH=str(colcon), COLCON_HOME=str(ws / ".colcon_home"))
    for key in [k for k in env if k.startswith("COLCON") and k != "COLCON_HOME"]:
        del env[key]
    colcon_cmd = [sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())",
                  "--log-base", "log"]
    # the package.xml, venv-layout (they skip themselves here) and README checks: the mechanism; the whole
    # suite under colcon test takes as long as the suite itself
    test = subprocess.run(colcon_cmd + ["test", "--packages-select", PKG, "--build-base", "build",
                                        "--install-base", "install", "--executor", "sequential",
                                        "--event-handlers", "console_direct+", "--pytest-args", "-m", "not slow",
                                        "-k", "venv or package_xml or readme", "test/test_packaging.py",
                                        "test/test_readme.py"],
                          capture_output=True, text=True, timeout=600, env=env, cwd=ws)
    results = subprocess.run(colcon_cmd[:-2] + ["test-result", "--test-result-base", str(ws / "build"), "--all"],
                             capture_output=True, text=True, timeout=120, env=env, cwd=ws)
    return ws, test, results


@pytest.mark.slow
def test_colcon_test_passes_in_a_fresh_workspace(colcon_test_ws):
    ws, test, results = colcon_test_ws
    out = test.stdout + test.stderr
    assert test.returncode == 0, out[-6000:]
    assert results.returncode == 0, results.stdout[-3000:] + results.stderr[-2000:]
    summary = re.search(r"(\d+) tests?, (\d+) errors?, (\d+) failures?, (\d+) skipped", results.stdout)
    assert summary, results.stdout
    tests, errors, failures, skipped = map(int, summary.groups())
    assert tests >= 15 and errors == 0 and failures == 0, results.stdout
    # the venv-layout checks skipped themselves: the package under test is the workspace's
    assert skipped >= 5, results.stdout
