"""The architecture rules of docs/architecture.md, checked on the source with ``ast``.

- no import circle between ``cimloc.*`` modules (imports inside functions count);
- no layer imports a layer above it (:data:`LAYERS`, the same order as the docs);
- no module over :data:`MAX_LINES` lines unless :data:`LONG_MODULES` gives the reason;
- tests mirror the modules: every module has a test module of its name (``cimloc.cim.array``:
  ``tests/test_cim_array.py``), or :data:`TESTED_IN` names the test module that imports or names
  it, or :data:`NOT_NAMED_BY_TESTS` says what is to be done;
- nothing in the repository refers to design notes kept outside it.

Each rule has an explicit list of known exceptions; every entry must still be needed,
so the lists can only shrink.
"""

from __future__ import annotations

import ast
import re
from collections import deque
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "cimloc"
TESTS = REPO / "tests"
ARCHITECTURE_DOC = REPO / "docs" / "architecture.md"

#: The layers, bottom first: a module may import its own layer and the layers below it.
#: A layer is the first name after ``cimloc.`` (``cimloc`` itself for the package root).
#: docs/architecture.md lists the same order (checked below).
LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "cimloc",
        "errors",
        "paths",
        "compiled",
        "kernel_cache",
        "fields",
        "fileio",
        "lazy",
        "locks",
        "outdirs",
        "resources",
        "runconfig",
        "threads",
        "openmp",
        "progress",
        "plotting",
    ),
    ("geometry",),
    ("datasets",),
    ("maps",),
    ("device",),
    ("cim",),
    ("localize",),
    ("studies",),
    ("commands",),
    ("cli", "__main__"),
)

MAX_LINES = 400

#: Modules allowed over MAX_LINES lines: module -> why it is one concept, or the TODO that splits it.
LONG_MODULES: dict[str, str] = {
    "cimloc.cim.config": "the CIM configuration: one validated dataclass per hardware section, and the presets",
    "cimloc.device.analyses": "the ngspice analyses of the inverter, one function and one result type per analysis",
    "cimloc.device.spice": "the inverter's SPICE deck and running ngspice on it",
    "cimloc.maps.kernels": "the compiled passes of the maps layer: GMM and HMGM EM steps and the particle likelihood",
}

#: Source modules without a test module of their own name (:func:`mirror_test_name`): module -> the
#: test module (in tests/) that imports or names it and so covers it.
TESTED_IN: dict[str, str] = {
    "cimloc": "test_kernel_cache",
    "cimloc.__main__": "test_cli",
    "cimloc.cim.circuits": "test_energy",
    "cimloc.cim.energy": "test_energy",
    "cimloc.cim.energy_table": "test_energy",
    "cimloc.cim.errors": "test_cim_array",
    "cimloc.cim.evaluation": "test_cim_array",
    "cimloc.cim.frame_cost": "test_cim_noise",
    "cimloc.cim.loads": "test_energy",
    "cimloc.cim.table_kernels": "test_cim_array",
    "cimloc.cim.variability": "test_cim_programming",
    "cimloc.commands._bag_options": "test_datasets_rosbag",
    "cimloc.commands.characterize": "test_device_characterize",
    "cimloc.commands.demo": "test_demo",
    "cimloc.commands.energy": "test_energy",
    "cimloc.commands.localize": "test_map_cli",
    "cimloc.commands.map": "test_map_cli",
    "cimloc.commands.report": "test_studies_report_build",
    "cimloc.commands.sweep": "test_reliability_sweep",
    "cimloc.commands.validate": "test_cim_validation",
    "cimloc.datasets.errors": "test_datasets_clouds",
    "cimloc.datasets.intrinsics": "test_datasets_depth_png",
    "cimloc.datasets.normals": "test_map_frame",
    "cimloc.datasets.pointcloud": "test_datasets_ply",
    "cimloc.datasets.scene_frame": "test_map_frame",
    "cimloc.datasets.sequence": "test_datasets_folders",
    "cimloc.datasets.splatting": "test_datasets_rendering",
    "cimloc.datasets.tf_tree": "test_datasets_rosbag",
    "cimloc.device.column_fit": "test_device_fit",
    "cimloc.device.errors": "test_device_analyses",
    "cimloc.device.model": "test_device_characterize",
    "cimloc.device.pdk": "test_device_spice",
    "cimloc.device.plots": "test_device_characterize",
    "cimloc.errors": "test_fileio",
    "cimloc.geometry.errors": "test_geometry_camera",
    "cimloc.localize.backends": "test_localize_backends_contract",
    "cimloc.localize.estimates": "test_localize_motion",
    "cimloc.localize.initialization": "test_localize_filter",
    "cimloc.localize.measure": "test_localize_fused_step",
    "cimloc.localize.outputs": "test_localize_metrics",
    "cimloc.localize.particles": "test_localize_parts",
    "cimloc.localize.pipeline": "test_localize_backends_contract",
    "cimloc.localize.recovery": "test_localize_parts",
    "cimloc.localize.run": "test_localize_filter",
    "cimloc.localize.weighting": "test_localize_resampling",
    "cimloc.locks": "test_reliability_sweep",
    "cimloc.maps.culling": "test_maps_models",
    "cimloc.maps.errors": "test_maps_contract",
    "cimloc.maps.gmm": "test_maps_contract",
    "cimloc.maps.hmgm": "test_maps_contract",
    "cimloc.maps.kernels": "test_maps_init",
    "cimloc.maps.model": "test_maps_contract",
    "cimloc.outdirs": "test_fileio",
    "cimloc.resources": "test_reliability_files",
    "cimloc.studies.analysis": "test_studies_report_build",
    "cimloc.studies.errors": "test_studies_kinds_registry",
    "cimloc.studies.kinds.banks": "test_studies_kinds",
    "cimloc.studies.kinds.cells": "test_studies_kinds",
    "cimloc.studies.kinds.components": "test_studies_kinds",
    "cimloc.studies.kinds.kmeans_check": "test_reliability_files",
    "cimloc.studies.kinds.options": "test_studies_kinds",
    "cimloc.studies.kinds.precision": "test_studies_kinds",
    "cimloc.studies.kinds.variability": "test_studies_kinds",
    "cimloc.studies.kinds.weighting": "test_studies_evaluation",
    "cimloc.studies.provenance": "test_studies_store",
    "cimloc.studies.report.chip": "test_studies_report_claims",
    "cimloc.studies.report.evaluation": "test_studies_evaluation",
    "cimloc.studies.report.html": "test_reliability_files",
    "cimloc.studies.report.inputs": "test_studies_report_claims",
    "cimloc.studies.report.model": "test_studies_report_run_figures",
    "cimloc.studies.report.pipeline": "test_studies_report_build",
    "cimloc.studies.report.sweep_figures": "test_studies_report_build",
    "cimloc.studies.runner": "test_sweep",
    "cimloc.studies.scenes": "test_studies_evaluation",
    "cimloc.studies.shipping": "test_reliability_sweep",
    "cimloc.studies.slurm": "test_reliability_sweep",
    "cimloc.studies.workload": "test_energy",
}

#: Source modules that no test module imports or names (they run only under other modules' tests):
#: module -> TODO.  An entry must go once a test names the module.
NOT_NAMED_BY_TESTS: dict[str, str] = {}

#: Imports that close a known circle, each to be removed: (importer, imported) -> TODO.
KNOWN_CYCLE_IMPORTS: dict[tuple[str, str], str] = {}

#: Known upward imports, each to be removed: (importer, imported) -> TODO.
KNOWN_UPWARD_IMPORTS: dict[tuple[str, str], str] = {}

#: Files that still refer to the external design notes: path relative to the repo -> TODO.
KNOWN_DESIGN_NOTE_REFERENCES: dict[str, str] = {}

#: The external design notes' file name, as a pattern (so that this file does not name it).
_DESIGN_NOTES = re.compile(r"design\.md", re.IGNORECASE)


# ----------------------------------------------------------------------------- the graph
def module_files(root: Path) -> dict[str, Path]:
    """``{dotted module name: file}`` of every ``.py`` file of the package at ``root``."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve_relative(importer: str, is_package: bool, level: int, name: str | None) -> str:
    base = importer.split(".")
    if not is_package:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _nearest_module(name: str, modules: dict[str, Path]) -> str | None:
    while name not in modules:
        if "." not in name:
            return None
        name = name.rsplit(".", 1)[0]
    return name


def _lazy_table(node: ast.Call) -> list[str] | None:
    """The modules of a ``lazy_exports(package, {module: names})`` call (cimloc.lazy), else None."""
    f = node.func
    name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
    if name != "lazy_exports" or len(node.args) < 2 or not isinstance(node.args[1], ast.Dict):
        return None
    return [k.value for k in node.args[1].keys if isinstance(k, ast.Constant) and isinstance(k.value, str)]


def import_graph(root: Path) -> dict[str, dict[str, list[int]]]:
    """``{importer: {imported: [lines]}}`` between the modules of the package at ``root``.

    Every ``import`` and ``from ... import`` statement counts, wherever it is (module
    level, inside a function or a ``try``), and so does each module of a package's lazy
    re-export table (``lazy_exports(__name__, {module: names})``, imported on first use).
    ``from P import n`` is an import of the module ``P.n`` when that is a module, else of
    ``P``.  The parent packages that Python imports on the way are not counted (every
    submodule would otherwise depend on its package's ``__init__``).
    """
    modules = module_files(root)
    top = root.name
    graph: dict[str, dict[str, list[int]]] = {m: {} for m in modules}
    for mod, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module if node.level == 0 else _resolve_relative(mod, is_package, node.level, node.module)
                if not base:
                    continue
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            elif isinstance(node, ast.Call) and _lazy_table(node) is not None:
                targets = _lazy_table(node)
            for t in targets:
                if t.split(".")[0] != top:
                    continue
                t = _nearest_module(t, modules)
                if t is not None and t != mod and node.lineno not in graph[mod].setdefault(t, []):
                    graph[mod][t].append(node.lineno)
    return {m: {t: sorted(lines) for t, lines in targets.items()} for m, targets in graph.items()}


def strongly_connected(graph: dict[str, dict[str, list[int]]]) -> list[list[str]]:
    """The components of more than one module (Tarjan's algorithm, iterative), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    advanced = True
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return sorted(out)


def shortest_cycle(graph: dict[str, dict[str, list[int]]], members: list[str]) -> list[str]:
    """A shortest circle through the first of ``members`` (a strongly connected set)."""
    inside = set(members)
    start = members[0]
    prev: dict[str, str] = {}
    queue = deque([start])
    seen = {start}
    while queue:
        v = queue.popleft()
        for w in sorted(graph[v]):
            if w not in inside:
                continue
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(prev[path[-1]])
                return [start, *reversed(path[:-1]), start]
            if w not in seen:
                seen.add(w)
                prev[w] = v
                queue.append(w)
    raise AssertionError(f"no circle through {start} in {members}")


def describe_cycle(graph, cycle: list[str]) -> str:
    steps = [cycle[0]]
    for a, b in zip(cycle, cycle[1:]):
        steps.append(f"-> {b} (line {', '.join(map(str, graph[a][b]))} of {a})")
    return " ".join(steps)


def describe_component(graph, members: list[str]) -> str:
    """A circle through ``members`` and every import between them, by name and line."""
    inside = [
        f"    {a} imports {b} (line {', '.join(map(str, ln))})"
        for a in members
        for b, ln in sorted(graph[a].items())
        if b in members
    ]
    return "\n".join([f"  {describe_cycle(graph, shortest_cycle(graph, members))}; the imports among them:", *inside])


def layer_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def layer_rank(layers=LAYERS) -> dict[str, int]:
    return {name: i for i, group in enumerate(layers) for name in group}


def upward_imports(graph, layers=LAYERS) -> list[tuple[str, str, list[int]]]:
    """``(importer, imported, lines)`` for every import of a higher layer."""
    rank = layer_rank(layers)
    return [
        (a, b, lines)
        for a in sorted(graph)
        for b, lines in sorted(graph[a].items())
        if rank[layer_of(b)] > rank[layer_of(a)]
    ]


def without(graph, edges) -> dict[str, dict[str, list[int]]]:
    return {a: {b: ln for b, ln in targets.items() if (a, b) not in edges} for a, targets in graph.items()}


@pytest.fixture(scope="module")
def graph():
    return import_graph(SRC)


# ----------------------------------------------------------------------------- tests mirror the modules
def mirror_test_name(module: str) -> str:
    """The test module named for ``module``: ``cimloc.cim.array`` -> ``test_cim_array``.

    ``cimloc.fields`` -> ``test_fields``: the package's name is left out.
    """
    return "test_" + module.removeprefix(f"{SRC.name}.").replace(".", "_")


def only_reexports(path: Path) -> bool:
    """A package ``__init__`` whose body is its docstring, imports and assignments of re-exports (``__all__``)."""
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            continue
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and not isinstance(node.value, ast.Lambda):
            continue
        return False
    return True


def reexports(modules: dict[str, Path]) -> dict[str, dict[str, str]]:
    """``{package: {name: module}}``: where each name a package ``__init__`` re-exports is defined.

    Read from the source: ``from M import n`` in the ``__init__`` and its ``lazy_exports`` table
    (a tuple of names, or ``OWN_ALL`` for the module's own ``__all__``, :func:`cimloc.lazy.module_all`).
    """
    from cimloc.lazy import module_all

    out: dict[str, dict[str, str]] = {}
    for pkg, path in modules.items():
        if path.name != "__init__.py":
            continue
        names = out.setdefault(pkg, {})
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in modules:
                names.update({a.asname or a.name: node.module for a in node.names})
            elif isinstance(node, ast.Call) and _lazy_table(node) is not None:
                for key, value in zip(node.args[1].keys, node.args[1].values):
                    if isinstance(value, ast.Tuple):
                        exported = [e.value for e in value.elts if isinstance(e, ast.Constant)]
                    else:
                        exported = list(module_all(key.value))
                    names.update({n: key.value for n in exported})
    return out


def _subcommand(node: ast.AST) -> str | None:
    """The subcommand of a CLI argument list literal (``["map", ...]``, ``[python, "-m", "cimloc", "map", ...]``)
    or of a call that passes the arguments one by one (``cimloc("sweep", ...)``, a test's helper)."""
    if isinstance(node, ast.Call):
        elts = node.args
    elif isinstance(node, (ast.List, ast.Tuple)):
        elts = node.elts
    else:
        return None
    words = [e.value if isinstance(e, ast.Constant) and isinstance(e.value, str) else None for e in elts]
    at = words.index("cimloc") if "cimloc" in words else -1
    if 0 < at < len(words) - 1 and words[at - 1] == "-m":
        return words[at + 1]
    return words[0] if words else None


def modules_named_by(test: Path, modules: dict[str, Path], exported: dict[str, dict[str, str]]) -> set[str]:
    """The source modules the test module ``test`` exercises by name.

    A module counts when the test imports it (``import M``, ``from M import x``, ``from P import M``),
    imports a name its package re-exports from it (``from cimloc.cim import program_array``),
    names it in full (``"cimloc.studies.accuracy"`` in a subprocess, a ``monkeypatch`` target or the
    text), or, for ``cimloc.commands.X``, runs the subcommand ``X`` through ``cimloc.cli`` or
    ``python -m cimloc``.
    """
    text = test.read_text()
    out = {m for m in modules if "." in m and re.search(rf"(?<![\w.]){re.escape(m)}(?![\w])", text)}
    words = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in modules:
            out.add(node.module)
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in modules else exported.get(node.module, {}).get(a.name, node.module))
        elif (word := _subcommand(node)) is not None:
            words.add(word)
    python_m = '"-m", "cimloc"' in text
    if python_m:
        out.add(f"{SRC.name}.__main__")
    if python_m or f"{SRC.name}.cli" in out:
        out.update(c for c in (f"{SRC.name}.commands.{w.replace('-', '_')}" for w in words) if c in modules)
    return out


@pytest.fixture(scope="module")
def named_by_tests() -> dict[str, set[str]]:
    modules = module_files(SRC)
    exported = reexports(modules)
    # this module names every module in its tables, which tests none of them
    tests = [p for p in sorted(TESTS.glob("test_*.py")) if p.stem != Path(__file__).stem]
    return {p.stem: modules_named_by(p, modules, exported) for p in tests}


def mirror_problems(
    modules: dict[str, Path], named_by_tests: dict[str, set[str]], tested_in: dict[str, str], not_named: dict[str, str]
) -> list[str]:
    """What breaks "tests mirror the modules": a module (other than a package ``__init__`` that only
    re-exports) with neither a test module of its name nor a ``tested_in`` entry whose test module
    exists and names it; and entries of ``tested_in`` / ``not_named`` that are no longer needed."""
    problems = []
    for module, path in sorted(modules.items()):
        if path.name == "__init__.py" and only_reexports(path):
            continue
        own = mirror_test_name(module)
        naming = sorted(t for t, named in named_by_tests.items() if module in named)
        if module in not_named:
            if naming:
                problems.append(f"NOT_NAMED_BY_TESTS lists {module}, which {naming[0]} names: move it to TESTED_IN")
            continue
        where = own if own in named_by_tests else tested_in.get(module)
        if where is None:
            problems.append(f"{module}: no tests/{own}.py; write it, or name the test module covering it in TESTED_IN")
        elif where not in named_by_tests:
            problems.append(f"TESTED_IN[{module!r}] = {where!r}: no tests/{where}.py")
        elif module not in named_by_tests[where]:
            problems.append(f"tests/{where}.py neither imports nor names {module}")
        elif module in tested_in and where == own:
            problems.append(f"TESTED_IN lists {module}, which has tests/{own}.py now: remove the entry")
    for table, entries in (("TESTED_IN", tested_in), ("NOT_NAMED_BY_TESTS", not_named)):
        problems += [f"{table} lists {m}, which is no module" for m in sorted(entries) if m not in modules]
    problems += [f"{m} is in both TESTED_IN and NOT_NAMED_BY_TESTS" for m in sorted(set(tested_in) & set(not_named))]
    return problems


def test_every_module_has_a_test_module(named_by_tests):
    problems = mirror_problems(module_files(SRC), named_by_tests, TESTED_IN, NOT_NAMED_BY_TESTS)
    assert not problems, "tests mirror the modules:\n" + "\n".join(problems)


# ----------------------------------------------------------------------------- the checker itself
def _write_package(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root / "pkg"


def test_the_graph_counts_every_kind_of_import_and_finds_a_circle_through_a_function(tmp_path):
    root = _write_package(
        tmp_path,
        {
            "pkg/__init__.py": "from pkg.base import A\n",
            "pkg/base.py": "import os\n\nA = 1\n",
            "pkg/sub/__init__.py": "",
            "pkg/sub/a.py": "from . import b\nfrom ..base import A\n",
            "pkg/sub/b.py": "def f():\n    import pkg.sub.c\n",
            "pkg/sub/c.py": "from pkg.sub import a\nfrom pkg import base, A\n",
            "pkg/top.py": "try:\n    from pkg.sub.a import x\nexcept ImportError:\n    pass\n",
            "pkg/lazy.py": "from pkg.lazy_helper import lazy_exports\n\nf = lazy_exports('x', {'pkg.top': ()})\n",
            "pkg/lazy_helper.py": "def lazy_exports(package, table):\n    return None\n",
        },
    )
    g = import_graph(root)
    assert g == {
        "pkg": {"pkg.base": [1]},
        "pkg.base": {},
        "pkg.sub": {},
        "pkg.sub.a": {"pkg.sub.b": [1], "pkg.base": [2]},
        "pkg.sub.b": {"pkg.sub.c": [2]},
        "pkg.sub.c": {"pkg.sub.a": [1], "pkg.base": [2], "pkg": [2]},
        "pkg.top": {"pkg.sub.a": [2]},
        "pkg.lazy": {"pkg.lazy_helper": [1], "pkg.top": [3]},
        "pkg.lazy_helper": {},
    }
    assert strongly_connected(g) == [["pkg.sub.a", "pkg.sub.b", "pkg.sub.c"]]
    cycle = shortest_cycle(g, ["pkg.sub.a", "pkg.sub.b", "pkg.sub.c"])
    assert cycle == ["pkg.sub.a", "pkg.sub.b", "pkg.sub.c", "pkg.sub.a"]
    assert describe_cycle(g, cycle) == (
        "pkg.sub.a -> pkg.sub.b (line 1 of pkg.sub.a) -> pkg.sub.c (line 2 of pkg.sub.b)"
        " -> pkg.sub.a (line 1 of pkg.sub.c)"
    )
    # pkg.sub.c imports the package root pkg, which imports pkg.base: no circle through pkg
    layers = (("pkg", "base", "lazy_helper"), ("sub",), ("top",), ("lazy",))
    assert upward_imports(g, layers) == []
    assert upward_imports(g, (("pkg", "base", "top", "lazy", "lazy_helper"), ("sub",))) == [
        ("pkg.top", "pkg.sub.a", [2])
    ]


def test_the_mirror_check_reads_what_tests_name_and_keeps_its_tables_needed(tmp_path):
    src = (
        _write_package(
            tmp_path / "src",
            {
                "cimloc/__init__.py": '"""Root."""\n\nfrom cimloc.a import x\n\n__all__ = ["x"]\n',
                "cimloc/a.py": "x = 1\n",
                "cimloc/b.py": "y = 2\n",
                "cimloc/d.py": "z = 3\n",
                "cimloc/__main__.py": "from cimloc.cli import main\n\nmain()\n",
                "cimloc/cli.py": "def main(argv=None):\n    return 0\n",
                "cimloc/sub/__init__.py": "from cimloc.sub.c import thing\n",
                "cimloc/sub/c.py": "thing = 4\n",
                "cimloc/commands/__init__.py": "",
                "cimloc/commands/go.py": "def register(p):\n    pass\n",
            },
        ).parent
        / "cimloc"
    )
    tests = _write_package(
        tmp_path / "tests",
        {
            "test_a.py": "from cimloc import a\n",
            "test_misc.py": '"""Also covers cimloc.b."""\n\nfrom cimloc.cli import main\n'
            'from cimloc.sub import thing\n\nmain(["go", "--fast"])\n',
            "test_sub.py": 'import subprocess, sys\n\nsubprocess.run([sys.executable, "-m", "cimloc", "go"])\n',
        },
    ).parent
    modules = module_files(src)
    exported = reexports(modules)
    named = {p.stem: modules_named_by(p, modules, exported) for p in sorted(tests.glob("test_*.py"))}
    assert named == {
        "test_a": {"cimloc", "cimloc.a"},
        "test_misc": {"cimloc.b", "cimloc.cli", "cimloc.sub", "cimloc.sub.c", "cimloc.commands.go"},
        "test_sub": {"cimloc.__main__", "cimloc.commands.go"},
    }
    tested_in = {"cimloc.b": "test_misc", "cimloc.sub.c": "test_misc", "cimloc.__main__": "test_sub"}
    tested_in |= {"cimloc.commands.go": "test_sub"}
    assert mirror_problems(modules, named, tested_in, {}) == [  # test_misc imports cimloc.cli, but no entry says so
        f"cimloc.{m}: no tests/test_{m}.py; write it, or name the test module covering it in TESTED_IN"
        for m in ("cli", "d")
    ]
    assert mirror_problems(modules, named, tested_in | {"cimloc.cli": "test_misc"}, {"cimloc.d": "TODO"}) == []
    ok = tested_in | {"cimloc.cli": "test_misc"}
    assert mirror_problems(modules, named, ok | {"cimloc.b": "test_none"}, {"cimloc.d": "TODO"}) == [
        "TESTED_IN['cimloc.b'] = 'test_none': no tests/test_none.py"
    ]
    assert mirror_problems(modules, named, ok | {"cimloc.b": "test_a"}, {"cimloc.d": "TODO"}) == [
        "tests/test_a.py neither imports nor names cimloc.b"
    ]
    assert mirror_problems(modules, named, ok | {"cimloc.a": "test_misc"}, {"cimloc.d": "TODO"}) == [
        "TESTED_IN lists cimloc.a, which has tests/test_a.py now: remove the entry"
    ]
    assert mirror_problems(modules, named, ok, {"cimloc.d": "TODO", "cimloc.gone": "TODO"}) == [
        "NOT_NAMED_BY_TESTS lists cimloc.gone, which is no module"
    ]
    without_b = {k: v for k, v in ok.items() if k != "cimloc.b"}
    assert mirror_problems(modules, named, without_b, {"cimloc.d": "TODO", "cimloc.b": "TODO"}) == [
        "NOT_NAMED_BY_TESTS lists cimloc.b, which test_misc names: move it to TESTED_IN"
    ]


def test_the_real_graph_holds_the_imports_the_code_has(graph):
    # a few edges read off the source by hand: module-level, function-level, package __init__
    assert "cimloc.geometry" in graph["cimloc.localize.filter"]
    assert "cimloc.maps.hmg" in graph["cimloc.device.fit"]
    assert "cimloc.commands" in graph["cimloc.cli"]
    assert "cimloc.errors" in graph["cimloc"]
    assert sum(len(t) for t in graph.values()) > 300


# ----------------------------------------------------------------------------- the rules
def test_the_layer_order_is_the_one_in_docs_architecture():
    text = ARCHITECTURE_DOC.read_text()
    m = re.search(r"<!-- layer-order[^>]*-->\s*```\n(.*?)```", text, re.S)
    assert m, f"{ARCHITECTURE_DOC}: no fenced block after the '<!-- layer-order -->' comment"
    doc = []
    for line in m.group(1).strip().splitlines():
        number, names = line.split(None, 1)
        assert int(number) == len(doc), f"layers numbered out of order at {line!r}"
        doc.append(tuple(n.strip() for n in names.split(",")))
    assert tuple(doc) == LAYERS
    names = [n for group in LAYERS for n in group]
    assert len(names) == len(set(names)), f"a name in two layers: {sorted(n for n in names if names.count(n) > 1)}"


def test_every_module_belongs_to_a_layer(graph):
    rank = layer_rank()
    unknown = sorted(m for m in graph if layer_of(m) not in rank)
    assert not unknown, f"modules of no layer: {unknown}; add their layer to LAYERS here and to docs/architecture.md"


def test_no_import_circle(graph):
    known = set(KNOWN_CYCLE_IMPORTS)
    problems = []
    gone = sorted(e for e in known if e[1] not in graph.get(e[0], {}))
    if gone:
        problems.append(f"KNOWN_CYCLE_IMPORTS lists imports that are gone, remove them: {gone}")
    g = without(graph, known)
    problems += [f"import circle:\n{describe_component(g, comp)}" for comp in strongly_connected(g)]
    present = known - set(gone)
    idle = sorted(
        e for e in present if not any(e[0] in c and e[1] in c for c in strongly_connected(without(graph, known - {e})))
    )
    if idle:
        problems.append(f"KNOWN_CYCLE_IMPORTS lists imports that no longer close a circle, remove them: {idle}")
    assert not problems, "\n".join(problems)


def test_no_layer_imports_upward(graph):
    rank = layer_rank()
    known = set(KNOWN_UPWARD_IMPORTS)
    found = upward_imports(
        {a: {b: ln for b, ln in t.items() if layer_of(b) in rank} for a, t in graph.items() if layer_of(a) in rank}
    )
    problems = [
        f"{a} imports {b} (line {', '.join(map(str, ln))}), a layer above its own"
        for a, b, ln in found
        if (a, b) not in known
    ]
    gone = sorted(known - {(a, b) for a, b, _ in found})
    if gone:
        problems.append(f"KNOWN_UPWARD_IMPORTS lists imports that are gone, remove them: {gone}")
    assert not problems, "upward imports (see LAYERS):\n" + "\n".join(problems)


def test_no_module_over_the_line_limit_without_a_reason():
    lengths = {m: len(p.read_text().splitlines()) for m, p in module_files(SRC).items()}
    long = {m: n for m, n in lengths.items() if n > MAX_LINES}
    problems = [
        f"{m} has {n} lines (more than {MAX_LINES}): split it by concept"
        for m, n in sorted(long.items())
        if m not in LONG_MODULES
    ]
    problems += [
        f"LONG_MODULES lists {m}, which is gone or short now: remove it" for m in sorted(LONG_MODULES) if m not in long
    ]
    problems += [
        f"LONG_MODULES[{m!r}] needs a one-line reason" for m, r in LONG_MODULES.items() if not r.strip() or "\n" in r
    ]
    assert not problems, "\n".join(problems)


def _repository_text_files() -> list[Path]:
    """Text files of the repository (sources, docs, tests, benchmarks, top-level files), not this one."""
    files = [REPO / n for n in ("README.md", "Makefile", "pyproject.toml") if (REPO / n).is_file()]
    for root in (REPO / "src", REPO / "docs", REPO / "tests", REPO / "benchmarks"):
        files += [p for p in sorted(root.rglob("*")) if p.is_file() and p.suffix in {".py", ".md", ".json", ".txt"}]
    built = ("__pycache__", ".egg-info")
    me = Path(__file__).resolve()
    return [p for p in files if p.resolve() != me and not any(b in part for part in p.parts for b in built)]


def test_nothing_refers_to_design_notes_outside_the_repository():
    found: dict[str, list[int]] = {}
    for p in _repository_text_files():
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if _DESIGN_NOTES.search(line):
                found.setdefault(p.relative_to(REPO).as_posix(), []).append(i)
    problems = [
        f"{f}, line {', '.join(map(str, ln))}: refers to design notes outside the repository (explain it in docs/)"
        for f, ln in sorted(found.items())
        if f not in KNOWN_DESIGN_NOTE_REFERENCES
    ]
    problems += [
        f"KNOWN_DESIGN_NOTE_REFERENCES lists {f}, which no longer refers to them: remove it"
        for f in sorted(set(KNOWN_DESIGN_NOTE_REFERENCES) - set(found))
    ]
    assert not problems, "\n".join(problems)
