# SPDX-License-Identifier: Apache-2.0
"""The package's layers, enforced on every import (module level and inside functions alike).

Layers, lowest first; a module may import its own layer and the layers listed for it, nothing else:

========  ==========================================================================  =====================
layer     modules                                                                     may import
========  ==========================================================================  =====================
core      ``core.*`` (laws, estimators, plant, scenarios, parameters, the in-process  --
          loop) and the package's leaf modules ``errors``, ``resources``, ``summary``
          (a run's summary as JSON / text / exit status), ``memtrace`` (the memory
          probe every process starts with VTOLFT_MEMTRACE), the package ``__init__``
wire      ``wire`` (the loop's message codecs: encode, decode, exact size) and        core
          ``topics`` (the topic contract: names, types, QoS)
bag       ``bag.*`` but the recorder node: MCAP writer/reader, message definitions,   core, wire
          the in-process run's bag (``bag.sim_bag``)
nodes     ``nodes.*`` and ``bag.recorder`` (the recorder is a node): rclpy lives      core, wire, bag
          here and above
analysis  ``analysis.*`` but its CLI: a bag -> metrics, figures, reports (no rclpy)   core, wire, bag
runtime   ``orchestrate`` (processes, domain lease, params files, the run): it        core, wire, bag,
          analyses the bag it recorded (summary.json), so analysis is below it        nodes, analysis
studies   ``studies.*`` but its CLI: reproduction, sweeps, robustness (in-process)    core, wire, bag,
                                                                                      analysis
bench     ``bench.*`` but its CLI: speed of every layer, runs the real processes      core, wire, bag,
                                                                                      nodes, analysis,
                                                                                      runtime
app       ``cli`` and ``analysis.cli``, ``studies.cli``, ``bench.cli``: argument      everything
          parsing, printing, exit statuses
========  ==========================================================================  =====================

The order differs from "nodes -> runtime -> analysis" in one place: analysis and nodes are side by
side (neither imports the other; the analysis works without rclpy), and the orchestrator, which
analyses its own bag, sits above both.

Also checked: no import cycle between modules, nor between the top-level units (a subpackage or a
top-level module), whether the import is at module level or inside a function; no private name
(``_x``, not dunder) of another module imported or read as ``module._x``; no command-line code (an
``argparse`` import, a ``print`` call) in the runtime layer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "vtolft_ros"

#: layer -> the layers it may import (besides its own)
ALLOWED = {
    "core": set(),
    "wire": {"core"},
    "bag": {"core", "wire"},
    "nodes": {"core", "wire", "bag"},
    "analysis": {"core", "wire", "bag"},
    "runtime": {"core", "wire", "bag", "nodes", "analysis"},
    "studies": {"core", "wire", "bag", "analysis"},
    "bench": {"core", "wire", "bag", "nodes", "analysis", "runtime"},
    "app": {"core", "wire", "bag", "nodes", "analysis", "runtime", "studies", "bench"},
}

#: module (or package prefix) -> layer; the longest matching entry wins
LAYER_OF = {
    "vtolft_ros": "core",
    "vtolft_ros.errors": "core",
    "vtolft_ros.resources": "core",
    "vtolft_ros.summary": "core",
    "vtolft_ros.memtrace": "core",
    "vtolft_ros.core": "core",
    "vtolft_ros.wire": "wire",
    "vtolft_ros.topics": "wire",
    "vtolft_ros.bag": "bag",
    "vtolft_ros.bag.recorder": "nodes",
    "vtolft_ros.nodes": "nodes",
    "vtolft_ros.analysis": "analysis",
    "vtolft_ros.analysis.cli": "app",
    "vtolft_ros.orchestrate": "runtime",
    "vtolft_ros.studies": "studies",
    "vtolft_ros.studies.cli": "app",
    "vtolft_ros.bench": "bench",
    "vtolft_ros.bench.cli": "app",
    "vtolft_ros.cli": "app",
}


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer_of(module: str) -> str:
    best = max((k for k in LAYER_OF if module == k or module.startswith(k + ".")), key=len, default=None)
    if best is None:
        raise KeyError(f"{module} is in no layer: add it to LAYER_OF in {__file__}")
    return LAYER_OF[best]


def package_imports(source: str, module: str, is_package: bool, modules: set) -> list:
    """Every import of a package module in ``source``: [(line, imported module, name or None)].

    Module level, inside functions and under ``if TYPE_CHECKING`` alike; relative imports resolved;
    ``from pkg import name`` is an import of ``pkg.name`` when that is a module, else of ``pkg``."""
    out = []
    base = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names if a.name.split(".")[0] == "vtolft_ros"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parent = base[:len(base) - node.level + 1]
                target = ".".join(parent + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "vtolft_ros":
                continue
            for a in node.names:
                full = f"{target}.{a.name}"
                out.append((node.lineno, full, None) if full in modules else (node.lineno, target, a.name))
    return out


def private_attribute_reads(source: str, module: str, is_package: bool, modules: set) -> list:
    """``alias._name`` reads where ``alias`` is bound to another package module by an import."""
    tree = ast.parse(source)
    base = module.split(".") if is_package else module.split(".")[:-1]
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in modules and a.asname:
                    aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            parent = base[:len(base) - node.level + 1] if node.level else []
            target = ".".join(parent + ([node.module] if node.module else []))
            for a in node.names:
                if f"{target}.{a.name}" in modules:
                    aliases[a.asname or a.name] = f"{target}.{a.name}"
    return [(n.lineno, aliases[n.value.id], n.attr) for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in aliases
            and n.attr.startswith("_") and not n.attr.startswith("__")]


def import_graph(root: Path = PKG) -> dict:
    """module -> {"path", "is_package", "imports": [(line, module, name)], "private_attrs": [...]}."""
    paths = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    modules = set(paths)
    graph = {}
    for mod, path in paths.items():
        src = path.read_text(encoding="utf-8")
        pkg = path.name == "__init__.py"
        graph[mod] = {"path": path, "imports": package_imports(src, mod, pkg, modules),
                      "private_attrs": private_attribute_reads(src, mod, pkg, modules)}
    return graph


def layer_violations(graph: dict) -> list:
    out = []
    for mod, info in graph.items():
        mine = layer_of(mod)
        for line, target, _name in info["imports"]:
            theirs = layer_of(target)
            if theirs != mine and theirs not in ALLOWED[mine]:
                out.append(f"{info['path'].name}:{line}: {mod} ({mine}) imports {target} ({theirs})")
    return sorted(out)


def private_imports(graph: dict) -> list:
    out = []
    for mod, info in graph.items():
        for line, target, name in info["imports"]:
            short = target.rsplit(".", 1)[-1] if name is None else name
            if target != mod and short.startswith("_") and not short.startswith("__"):
                out.append(f"{info['path'].name}:{line}: {mod} imports the private {target}"
                           + (f".{name}" if name else ""))
        for line, target, attr in info["private_attrs"]:
            if target != mod:
                out.append(f"{info['path'].name}:{line}: {mod} reads the private {target}.{attr}")
    return sorted(out)


def _cycles(edges: dict) -> list:
    """Strongly connected components with more than one node (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in edges:
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def _unit(module: str) -> str:
    """The top-level unit of a module: ``vtolft_ros.bag.writer`` -> ``vtolft_ros.bag``."""
    return ".".join(module.split(".")[:2])


def cycles(graph: dict) -> dict:
    mods = {m: {t for _l, t, _n in info["imports"] if t != m} for m, info in graph.items()}
    units: dict = {}
    for m, targets in mods.items():
        units.setdefault(_unit(m), set()).update(_unit(t) for t in targets if _unit(t) != _unit(m))
    return {"modules": _cycles(mods), "units": _cycles(units)}


# ------------------------------------------------------------------------------------------ tests

@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_every_module_is_in_a_layer(graph):
    missing = []
    for mod in graph:
        try:
            layer_of(mod)
        except KeyError as e:
            missing.append(str(e))
    assert not missing, missing


def test_no_import_against_the_layering(graph):
    assert not layer_violations(graph), "\n".join(layer_violations(graph))


def test_no_import_cycles(graph):
    assert cycles(graph) == {"modules": [], "units": []}


def test_no_private_names_across_modules(graph):
    assert not private_imports(graph), "\n".join(private_imports(graph))


def app_code(graph: dict, layer: str = "runtime") -> list:
    """Command-line code in ``layer``: an ``argparse`` import or a ``print(...)`` call (the orchestrator reports
    through ``logging`` and a progress callback; the app parses, prints and shows the progress bar)."""
    out = []
    for mod, info in graph.items():
        if layer_of(mod) != layer:
            continue
        for node in ast.walk(ast.parse(info["path"].read_text(encoding="utf-8"))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                if any(n.split(".")[0] == "argparse" for n in names):
                    out.append(f"{info['path'].name}:{node.lineno}: {mod} imports argparse")
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                out.append(f"{info['path'].name}:{node.lineno}: {mod} calls print")
    return sorted(out)


def test_the_runtime_holds_no_command_line_code(graph):
    """The orchestrator is the runtime: `vtolft run`'s options, progress bar and printing are the app's (cli)."""
    found = app_code(graph)
    assert not found, "\n".join(found)


# -------------------------------------------------------------------------------- test of the test

def _fake_package(tmp_path: Path, files: dict) -> Path:
    root = tmp_path / "vtolft_ros"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for d in [root, *[p for p in root.rglob("*") if p.is_dir()]]:
        (d / "__init__.py").touch()
    return root


def test_the_checks_catch_a_reversed_import_a_cycle_and_a_private_name(tmp_path):
    root = _fake_package(tmp_path, {
        "core/plant.py": "def step():\n    from ..nodes import common  # hidden in a function\n",
        "nodes/common.py": "from vtolft_ros.core.plant import step\nfrom vtolft_ros.wire import _secret\n",
        "wire.py": "_secret = 1\n",
        "bag/writer.py": "import vtolft_ros.core.plant as P\nx = P._hidden\n",
        "analysis/report.py": "from . import figures\n",
        "analysis/figures.py": "from .report import x\n",
    })
    g = import_graph(root)
    assert layer_violations(g) == ["plant.py:2: vtolft_ros.core.plant (core) imports vtolft_ros.nodes.common (nodes)"]
    assert cycles(g) == {"modules": [["vtolft_ros.analysis.figures", "vtolft_ros.analysis.report"],
                                     ["vtolft_ros.core.plant", "vtolft_ros.nodes.common"]],
                         "units": [["vtolft_ros.core", "vtolft_ros.nodes"]]}
    assert private_imports(g) == ["common.py:2: vtolft_ros.nodes.common imports the private vtolft_ros.wire._secret",
                                  "writer.py:2: vtolft_ros.bag.writer reads the private vtolft_ros.core.plant._hidden"]


def test_the_app_code_check_finds_argparse_and_print_below_the_app(tmp_path):
    root = _fake_package(tmp_path, {"orchestrate.py": "import argparse\n\n\ndef run():\n    print('x')\n",
                                    "cli.py": "import argparse\nprint('ok')\n"})
    assert app_code(import_graph(root)) == ["orchestrate.py:1: vtolft_ros.orchestrate imports argparse",
                                            "orchestrate.py:5: vtolft_ros.orchestrate calls print"]


def test_the_checks_pass_a_clean_package_and_resolve_relative_imports(tmp_path):
    root = _fake_package(tmp_path, {
        "core/plant.py": "from . import quaternion\nfrom ..errors import E\n",
        "core/quaternion.py": "",
        "errors.py": "class E(Exception):\n    pass\n",
        "nodes/common.py": "from ..core import plant\nimport vtolft_ros.wire as W\n\n\ndef f():\n    return W.clock\n",
        "wire.py": "",
        "cli.py": "def main():\n    from .nodes.common import f\n",
    })
    g = import_graph(root)
    assert {t for _l, t, _n in g["vtolft_ros.core.plant"]["imports"]} == {"vtolft_ros.core.quaternion",
                                                                        "vtolft_ros.errors"}
    assert not layer_violations(g) and not private_imports(g)
    assert cycles(g) == {"modules": [], "units": []}
