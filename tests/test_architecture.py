"""The module graph of ffplan, read statically from the source (``ast``; nothing is imported).

Every ``.py`` file of the import package ``ffplan`` (the folders named in pyproject's
``package-dir``: ``ffplan/``, ``planner/``, ``service/``, ``problems/``) is a node; every
``import`` / ``from ... import`` of another ffplan module is an edge, wherever it is written
(module top, function or class body, ``if TYPE_CHECKING``; the cycle check leaves out the
type-checking ones, which never run).  ``from pkg import name`` points at
``pkg.name`` when that is a module, else at ``pkg``.  Imports by string
(``importlib.import_module(...)``) are not seen.

The rules (issue 11; common rules of the layout):

(a) the core does not import the layers on top of it: service, batch, cli, viz, pool;
(b) no import cycles between modules (Tarjan's strongly connected components);
(c) no module imports another module's private name (``from x import _y``) or reads
    ``m._name`` of an ffplan module ``m`` it imported;
(d) imports at the top of modules, except the heavy optional dependencies of
    :data:`DEFERRED_OK`;
(f) the layers of the core import only layers below them (model < analysis < problem <
    ocp < planning < results; errors, costs, cache below all; results.plan / results.replay /
    results.schema usable by every layer), and none of baselines / sim;
(e) a wheel built from the checkout holds exactly one top-level import name, ``ffplan``.

Each test lists every violation, one line each (``file:line: what``).
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "ffplan"

CORE_LAYERS = ("model", "analysis", "problem", "ocp", "planning", "results")   # bottom to top
CORE_BASE = ("ffplan.planner.errors", "ffplan.planner.costs", "ffplan.planner.cache")
CORE_SHARED_RESULTS = ("ffplan.planner.results.plan", "ffplan.planner.results.replay",
                       "ffplan.planner.results.dense_check", "ffplan.planner.results.schema")
NOT_FOR_CORE = ("ffplan.service", "ffplan.planner.batch", "ffplan.planner.cli", "ffplan.planner.viz",
                "ffplan.planner.pool")
ABOVE_CORE = ("ffplan.planner.baselines", "ffplan.planner.sim")
# heavy optional dependencies that a module may import inside a function, so that importing the
# module does not load them (plotting, the OMPL bindings, collision / 3-D viewers, image writers)
DEFERRED_OK = frozenset({"matplotlib", "ompl", "coal", "hppfcl", "viser", "meshcat", "PIL", "imageio",
                         "crocoddyl"})


@dataclass(frozen=True)
class Imp:
    """One import statement's target, as written in ``src`` at ``line``."""

    src: str          # importing module
    target: str       # imported module (ffplan module, or the top name of a third-party one)
    names: tuple      # names taken by ``from ... import``; () for ``import x``
    line: int
    where: str        # "module", "function", "class" or "type-checking" (``if TYPE_CHECKING:``)
    internal: bool    # the target is an ffplan module


def package_dirs() -> dict[str, Path]:
    """``{package name: folder}`` from pyproject's ``[tool.setuptools] package-dir``."""
    conf = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {pkg: REPO / d for pkg, d in conf["package-dir"].items()}


@lru_cache(maxsize=1)
def modules() -> dict[str, Path]:
    """Every module of the import package: ``{dotted name: file}``."""
    out: dict[str, Path] = {}
    dirs = package_dirs()
    for pkg, d in sorted(dirs.items(), key=lambda kv: len(kv[0])):
        for f in sorted(d.rglob("*.py")):
            rel = f.relative_to(d).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if any(p.startswith(".") or p == "__pycache__" for p in rel.parts):
                continue
            name = ".".join([pkg, *parts])
            # a sub-folder that is mapped as its own package is read under that name
            owner = max((p for p, pd in dirs.items() if f.is_relative_to(pd)), key=len)
            if owner == pkg:
                out[name] = f
    return out


def _resolve(src: str, is_pkg: bool, module: str | None, level: int) -> str:
    if level == 0:
        return module or ""
    base = src.split(".") if is_pkg else src.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


class _Collector(ast.NodeVisitor):
    def __init__(self, src: str, is_pkg: bool, mods: dict):
        self.src, self.is_pkg, self.mods = src, is_pkg, mods
        self.scope: list[str] = []
        self.imports: list[Imp] = []

    def _add(self, target: str, names: tuple, line: int) -> None:
        internal = target == PACKAGE or target.startswith(PACKAGE + ".")
        if not internal:
            target = target.split(".")[0]
        where = self.scope[-1] if self.scope else "module"
        self.imports.append(Imp(self.src, target, names, line, where, internal))

    def visit_FunctionDef(self, node):
        self.scope.append("function")
        self.generic_visit(node)
        self.scope.pop()

    visit_AsyncFunctionDef = visit_FunctionDef
    visit_Lambda = visit_FunctionDef

    def visit_If(self, node):
        t = node.test
        if (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
                isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"):
            self.scope.append("type-checking" if not self.scope else self.scope[-1])
            for n in node.body:
                self.visit(n)
            self.scope.pop()
            for n in node.orelse:
                self.visit(n)
        else:
            self.generic_visit(node)

    def visit_ClassDef(self, node):
        self.scope.append("class" if not self.scope else self.scope[-1])
        self.generic_visit(node)
        self.scope.pop()

    def visit_Import(self, node):
        for a in node.names:
            self._add(a.name, (), node.lineno)

    def visit_ImportFrom(self, node):
        base = _resolve(self.src, self.is_pkg, node.module, node.level)
        plain = []
        for a in node.names:
            sub = f"{base}.{a.name}"
            if sub in self.mods:
                self._add(sub, (), node.lineno)
            else:
                plain.append(a.name)
        if plain or not node.names:
            self._add(base, tuple(plain), node.lineno)


@lru_cache(maxsize=1)
def parsed() -> dict[str, ast.Module]:
    return {m: ast.parse(f.read_text(), filename=str(f)) for m, f in modules().items()}


@lru_cache(maxsize=1)
def imports() -> tuple[Imp, ...]:
    mods = modules()
    out = []
    for m, tree in parsed().items():
        c = _Collector(m, mods[m].name == "__init__.py", mods)
        c.visit(tree)
        out += c.imports
    return tuple(out)


def edge_target(target: str) -> str | None:
    """The module node an internal import points at (a missing module: its nearest existing parent)."""
    mods = modules()
    t = target
    while t and t not in mods:
        t = t.rpartition(".")[0]
    return t or None


def loc(i: Imp) -> str:
    return f"{modules()[i.src].relative_to(REPO)}:{i.line}"


def under(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def core_layer(name: str) -> int | None:
    """Rank of a core module (0: errors / costs / cache; 1..6: model .. results), None outside the core."""
    if under(name, CORE_BASE):
        return 0
    for k, layer in enumerate(CORE_LAYERS, start=1):
        if under(name, (f"ffplan.planner.{layer}",)):
            return k
    return None


def report(violations: list[str], what: str) -> None:
    """Fail with every violation on its own line."""
    if violations:
        pytest.fail(f"{len(set(violations))} {what}:\n" + "\n".join(sorted(set(violations))), pytrace=False)


# ------------------------------------------------------------------------------------------------
def test_the_graph_is_read():
    """Not vacuous: the files and the edges are there."""
    mods = modules()
    for m in ("ffplan", "ffplan.planner.errors", "ffplan.planner.results.plan", "ffplan.service.protocol",
              "ffplan.planner.cli.main"):
        assert m in mods, m
    internal = [i for i in imports() if i.internal]
    assert len(internal) > 100
    assert any(i.src == "ffplan.planner.results.replay" and i.target == "ffplan.planner.results.plan"
               for i in internal)


def test_core_does_not_import_the_layers_on_top():
    bad = [f"{loc(i)}: {i.src} imports {i.target} ({i.where} level)" for i in imports()
           if i.internal and core_layer(i.src) is not None and under(i.target, NOT_FOR_CORE)]
    report(bad, "imports of service / batch / cli / viz / pool by the core")


def tarjan(graph: dict[str, set]) -> list[list[str]]:
    """Strongly connected components of more than one node (or with a self-loop), iteratively."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on, stack, out = set(), [], []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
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
                    if len(comp) > 1 or v in graph.get(v, ()):
                        out.append(sorted(comp))
    return out


def test_tarjan_finds_cycles():
    assert tarjan({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert tarjan({"a": {"b"}, "b": set()}) == []
    assert tarjan({"a": {"a"}}) == [["a"]]


def test_no_import_cycles():
    graph: dict[str, set] = {m: set() for m in modules()}
    where: dict[tuple, Imp] = {}
    for i in imports():
        t = edge_target(i.target) if i.internal and i.where != "type-checking" else None
        if t is None or t == i.src:
            continue
        graph[i.src].add(t)
        where.setdefault((i.src, t), i)
    bad = []
    for comp in tarjan(graph):
        members = set(comp)
        edges = [where[(a, b)] for a in comp for b in sorted(graph[a] & members)]
        bad.append(f"cycle {' <-> '.join(comp)}: " + "; ".join(f"{loc(e)} {e.src} -> {edge_target(e.target)}"
                                                             for e in edges))
    report(bad, "import cycles")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_names_across_modules():
    bad = [f"{loc(i)}: {i.src} imports {i.target}.{n}" for i in imports()
           if i.internal and edge_target(i.target) != i.src for n in i.names if _private(n)]
    mods = modules()
    for m, tree in parsed().items():
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith(PACKAGE + ".") and a.asname:
                        aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(m, mods[m].name == "__init__.py", node.module, node.level)
                for a in node.names:
                    if f"{base}.{a.name}" in mods:
                        aliases[a.asname or a.name] = f"{base}.{a.name}"
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and _private(node.attr) and aliases[node.value.id] != m):
                bad.append(f"{mods[m].relative_to(REPO)}:{node.lineno}: {m} uses "
                           f"{aliases[node.value.id]}.{node.attr}")
    report(bad, "uses of another module's private names")


# (module, ffplan module it may import inside a function, why): the one deferred import of the core
# stack; `ffplan problems` lists the shipped files without loading pinocchio / casadi (test_problems).
DEFERRED_INTERNAL_OK = {("ffplan.planner.cli.problems", "ffplan.planner.problem.loading")}


def test_imports_at_the_top():
    bad = [f"{loc(i)}: {i.src} imports {i.target} at {i.where} level" for i in imports()
           if i.where not in ("module", "type-checking") and not (not i.internal and i.target in DEFERRED_OK)
           and (i.src, i.target) not in DEFERRED_INTERNAL_OK]
    report(bad, f"imports inside functions / classes (allowed there: {', '.join(sorted(DEFERRED_OK))})")


def test_core_layers_import_only_layers_below():
    bad = []
    for i in imports():
        src_rank = core_layer(i.src)
        if not i.internal or src_rank is None:
            continue
        if under(i.target, ABOVE_CORE):
            bad.append(f"{loc(i)}: core module {i.src} imports {i.target} (baselines / sim sit on the core)")
            continue
        rank = core_layer(i.target)
        if rank is None or under(i.target, CORE_SHARED_RESULTS):
            continue
        if rank > src_rank:
            bad.append(f"{loc(i)}: {i.src} (layer {CORE_LAYERS[src_rank - 1] if src_rank else 'base'}) "
                       f"imports {i.target} (layer {CORE_LAYERS[rank - 1]}, above it)")
    for i in imports():   # results.plan / replay / schema may be used by anything: they import no planning
        if i.internal and under(i.src, CORE_SHARED_RESULTS) and under(i.target, ("ffplan.planner.planning",)):
            bad.append(f"{loc(i)}: {i.src} imports {i.target} (must stay free of planning)")
    report(bad, "imports against the core's layer order")


# ------------------------------------------------------------------------------------------------
SOURCE_FILES = ("pyproject.toml", "README.md", "LICENSE")
SOURCE_DIRS = ("ffplan", "planner", "service", "problems", "docs/schema")


def test_wheel_has_one_top_level_name(tmp_path):
    """``pip wheel`` of a copy of the checkout (setuptools writes build/ beside the sources): every
    file is under ``ffplan/`` (or the dist-info), and the shipped data (problems, robots, the plan
    schema) is inside.  About 3 s."""
    src = tmp_path / "src"
    for f in SOURCE_FILES:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, src / f)
    for d in SOURCE_DIRS:
        shutil.copytree(REPO / d, src / d, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    env = {**os.environ, "PIP_NO_INPUT": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    out = tmp_path / "wheel"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(out), str(src)], capture_output=True, text=True, timeout=600,
                          cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    wheels = list(out.glob("ffplan-*.whl"))
    assert len(wheels) == 1, os.listdir(out)
    with zipfile.ZipFile(wheels[0]) as z:
        names = z.namelist()
        tops = {n.split("/")[0] for n in names}
        dist_info = {t for t in tops if t.endswith((".dist-info", ".data"))}
        assert tops - dist_info == {PACKAGE}, sorted(tops)
        top_level = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        if top_level:
            assert z.read(top_level[0]).decode().split() == [PACKAGE]
        for must in ("ffplan/__init__.py", "ffplan/planner/results/plan.py",
                     "ffplan/planner/results/plan.schema.json", "ffplan/problems/planar3-reach.toml",
                     "ffplan/problems/robots/planar3.urdf", "ffplan/service/protocol.py"):
            assert must in names, must
        assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), "the LICENSE is in the wheel"
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        assert "License-Expression: BSD-3-Clause" in meta and "Requires-Dist: jsonschema" in meta
        schema = z.read("ffplan/planner/results/plan.schema.json")
    assert schema == (REPO / "docs/schema/plan.schema.json").read_bytes(), "the wheel carries the docs' schema"
    modules_in_wheel = {n[:-3].replace("/", ".").removesuffix(".__init__") for n in names if n.endswith(".py")}
    missing = sorted(set(modules()) - modules_in_wheel)
    assert not missing, f"modules of the checkout missing from the wheel (packages list in pyproject?): {missing}"
