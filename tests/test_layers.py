"""The package's layers depend one way: ``flexarm`` (physics, control, design) below,
``flexarm_fmi`` (FMI tables, slaves, native layer) above it, ``orchestrator`` on top.
Read from the source (imports anywhere in a module, also inside functions), and checked
by importing every module alone in a fresh interpreter."""
import ast
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: package -> its folder (pyproject.toml's package-dir)
PACKAGES = {"flexarm": ROOT / "fmus/common/flexarm", "flexarm_fmi": ROOT / "fmus/fmi",
            "flexarm_fmi.slaves.plant": ROOT / "fmus/plant",
            "flexarm_fmi.slaves.controller": ROOT / "fmus/controller",
            "orchestrator": ROOT / "orchestrator"}
#: what each layer may import of the others
ALLOWED = {"flexarm": {"flexarm"}, "flexarm_fmi": {"flexarm", "flexarm_fmi"},
           "orchestrator": {"flexarm", "flexarm_fmi", "orchestrator"}}
OURS = set(ALLOWED)


def _modules():
    """module name -> source path, for every .py file of our packages."""
    out = {}
    for pkg, folder in PACKAGES.items():
        for f in sorted(folder.rglob("*.py")):
            rel = f.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


MODULES = _modules()


def _imports(name: str, path: Path):
    """Absolute names of everything the module imports, anywhere in it."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                mod = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.add(mod)
            for a in node.names:                 # `from . import x`: x may be a module
                if f"{mod}.{a.name}" in MODULES:
                    out.add(f"{mod}.{a.name}")
    return out


def _graph():
    g = {}
    for name, path in MODULES.items():
        deps = set()
        for imp in _imports(name, path):
            # the module itself, or the nearest enclosing module of ours
            while imp and imp not in MODULES:
                imp = imp.rpartition(".")[0]
            if imp and imp != name and not name.startswith(imp + "."):
                deps.add(imp)
        g[name] = deps
    return g


def _layer(name: str) -> str:
    return "flexarm_fmi" if name.startswith("flexarm_fmi") else name.split(".")[0]


def test_every_module_is_found():
    assert {"flexarm.plant", "flexarm.control", "flexarm_fmi.slave",
            "flexarm_fmi.slaves.plant.FlexArmPlant", "orchestrator.master"} <= set(MODULES)


def test_layers_depend_one_way():
    bad = []
    for name, path in MODULES.items():
        for imp in _imports(name, path):
            top = "flexarm_fmi" if imp.startswith("flexarm_fmi") else imp.split(".")[0]
            if top in OURS and top not in ALLOWED[_layer(name)]:
                bad.append(f"{name} imports {imp}")
            if _layer(name) == "flexarm" and top in ("fmpy", "pythonfmu"):
                bad.append(f"{name} imports {imp}")
    assert not bad, bad


def test_the_import_graph_is_acyclic():
    """No cycle, also through imports placed inside functions."""
    g = _graph()
    state, cycles = {}, []

    def visit(n, path):
        state[n] = 1
        for d in sorted(g[n]):
            if state.get(d) == 1:
                cycles.append(" -> ".join(path[path.index(d):] + [d]))
            elif d not in state:
                visit(d, path + [d])
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n, [n])
    assert not cycles, cycles


def test_physics_knows_no_fmi_concept():
    """No name in flexarm's code speaks of FMI: no fmi/fmu identifiers, no 'stale'
    output flags, no native fast path (docstrings and comments may mention the FMUs)."""
    bad = []
    for name, path in MODULES.items():
        if _layer(name) != "flexarm":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            ids = []
            if isinstance(node, ast.Name):
                ids = [node.id]
            elif isinstance(node, ast.Attribute):
                ids = [node.attr]
            elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                ids = [node.name]
            elif isinstance(node, ast.arg):
                ids = [node.arg]
            bad += [f"{name}: {i}" for i in ids
                    if any(w in i.lower() for w in ("fmi", "fmu", "stale"))]
    kernel = (PACKAGES["flexarm"] / "_kernel.c").read_text().lower()
    bad += [f"_kernel.c: {w}" for w in ("fmi", "stale") if w in kernel]
    assert not bad, bad


def _import_alone(name):
    res = subprocess.run([sys.executable, "-c", f"import {name}"], capture_output=True,
                         text=True, timeout=120)
    return name, res.returncode, res.stderr.strip().splitlines()[-1:] or [""]


@pytest.mark.integration
def test_every_module_imports_alone_in_a_fresh_interpreter():
    # the slaves' modules are loaded by the FMUs from their resources (tests/test_fmus.py)
    names = [n for n in MODULES if not n.endswith("__main__") and ".slaves." not in n]
    with ThreadPoolExecutor(2) as ex:
        results = list(ex.map(_import_alone, names))
    bad = [f"{n}: {err[0]}" for n, rc, err in results if rc]
    assert not bad, bad
