"""The layers a newcomer can see (issue #12), checked on the source.

1. The estimator layer (the kinematics, the error model, the filters, the calibration methods and
   the identifiability/observability mathematics) knows nothing of the experiments, the study,
   the pipeline, the command line or the notebooks' helpers: no module of it imports one of
   those, directly or through another kincal module, at module level or inside a function.
2. The I/O layer (:mod:`kincal.io`: reading inputs, atomic writers, JSON, CSV, the output policy)
   imports nothing of kincal but :mod:`kincal.errors` (and the version), so every layer may use
   it; nothing below the command line imports :mod:`kincal.cli` (the pipeline included): only
   the interfaces that run kincal commands do.
3. Notebook code cells are short calls into kincal: a function defined in a notebook is a helper
   that belongs in kincal with a test, so no code cell longer than :data:`MAX_CELL_LINES_WITH_DEF`
   lines defines one.

The import graph is read with :mod:`ast`, so nothing is imported to check it.
"""

from __future__ import annotations

import ast
import json
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

#: The estimator layer.
ESTIMATORS = ("kincal.model.kinematics", "kincal.model.error_model", "kincal.kalman", "kincal.particles", "kincal.calibration",
              "kincal.analysis.identifiability", "kincal.analysis.observability")

#: What calls the estimators and must never be called by them.
CALLERS = ("kincal.experiments", "kincal.study", "kincal.pipeline", "kincal.cli",
           "kincal.exercises", "kincal.experiments.real_arm", "kincal.experiments.shop_floor")

#: A code cell of at most this many lines may define a small function; a longer one may not.  The
#: same limit as ``tests/test_notebooks_clean.py``'s MAX_OPEN_CODE_LINES: a cell the book shows open.
MAX_CELL_LINES_WITH_DEF = 8

#: Notebooks that still define functions in long cells, outside this change's reach (other helpers
#: edit them this session).  Each entry must still be a violation, so the list cannot go stale.
KNOWN_NOTEBOOK_DEFS: dict[str, str] = {}


def _within(name: str, packages) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


@cache
def _module_path(name: str) -> Path | None:
    base = SRC.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _modules_under(package: str) -> list[str]:
    path = _module_path(package)
    if path is None:
        raise AssertionError(f"{package} not found under {SRC}")
    if path.name != "__init__.py":
        return [package]
    return sorted(
        ".".join(p.relative_to(SRC).with_suffix("").parts).removesuffix(".__init__")
        for p in path.parent.rglob("*.py")
    )


@cache
def kincal_imports(module: str) -> frozenset[str]:
    """kincal modules that ``module`` imports anywhere in its source (module level or in a function)."""
    path = _module_path(module)
    if path is None:
        return frozenset()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names if _module_path(f"{base}.{alias.name}"))
    return frozenset(name for name in found if _within(name, ("kincal",)) and _module_path(name))


def import_chain(start: str, forbidden) -> list[str] | None:
    """The shortest chain of kincal imports from ``start`` to a module of ``forbidden``, or None."""
    parents, frontier = {start: None}, [start]
    while frontier:
        following = []
        for module in frontier:
            for imported in sorted(kincal_imports(module)):
                if imported in parents:
                    continue
                parents[imported] = module
                if _within(imported, forbidden):
                    chain = [imported]
                    while parents[chain[-1]] is not None:
                        chain.append(parents[chain[-1]])
                    return chain[::-1]
                following.append(imported)
        frontier = following
    return None


ESTIMATOR_MODULES = [m for package in ESTIMATORS for m in _modules_under(package)]


@pytest.mark.parametrize("module", ESTIMATOR_MODULES)
def test_estimators_know_nothing_of_experiments(module):
    chain = import_chain(module, CALLERS)
    assert chain is None, f"the estimator module {module} reaches a calling layer: {' -> '.join(chain)}"


def test_observability_is_mathematics():
    """Observability indices and pose selection run no calibration and simulate nothing
    (the experiment that does, pose_count_curve, is kincal.experiments.pose_count)."""
    allowed = {"kincal", "kincal.analysis", "kincal.analysis.identifiability", "kincal.analysis.metrics", "kincal.model.error_model"}
    assert kincal_imports("kincal.analysis.observability") <= allowed, sorted(kincal_imports("kincal.analysis.observability") - allowed)


def test_the_import_graph_sees_imports():
    assert "kincal.analysis.observability" in kincal_imports("kincal.experiments.pose_count")
    assert "kincal.experiments.parameters" in kincal_imports("kincal.experiments.methods")
    chain = import_chain("kincal.experiments.run", ("kincal.kalman",))
    assert chain and chain[0] == "kincal.experiments.run" and chain[-1].startswith("kincal.kalman")
    assert len(ESTIMATOR_MODULES) > 10


# ---------------------------------------------------------------- the layers of the tree, in order

#: The layers, lowest first: a module may import its own layer and the layers below it, never above.
#: The package ``kincal`` itself (its ``__init__`` gathers the public names) is above them all.
LAYERS = (
    ("base", ("kincal.errors", "kincal.units", "kincal.io", "kincal.progress", "kincal.published",
              "kincal.workers")),
    ("model", ("kincal.model",)),
    ("formats", ("kincal.formats",)),
    ("estimators", ("kincal.kalman", "kincal.particles", "kincal.calibration", "kincal.analysis")),
    ("applications", ("kincal.arm", "kincal.simulation", "kincal.experiments", "kincal.study", "kincal.exercises",
                      "kincal.plotting")),
    ("interfaces", ("kincal.cli", "kincal.pipeline",
                    "kincal.__main__", "kincal.exercises.__main__", "kincal.experiments.shop_floor")),
)


def layer_of(module: str) -> int | None:
    """Index in :data:`LAYERS` of the most specific layer that holds ``module`` (None: in none)."""
    best = None
    for index, (_, packages) in enumerate(LAYERS):
        for package in packages:
            if _within(module, (package,)) and (best is None or len(package) > best[1]):
                best = (index, len(package))
    return None if best is None else best[0]


LAYERED_MODULES = [m for m in _modules_under("kincal") if m != "kincal"]


@pytest.mark.parametrize("module", LAYERED_MODULES)
def test_a_module_imports_only_its_layer_and_below(module):
    own = layer_of(module)
    assert own is not None, f"{module} is in no layer of LAYERS: place its package"
    above = sorted(m for m in kincal_imports(module) - {"kincal"} if (layer_of(m) or 0) > own)
    assert not above, (f"{module} ({LAYERS[own][0]}) imports "
                       + ", ".join(f"{m} ({LAYERS[layer_of(m)][0]})" for m in above))


def test_the_layer_check_places_modules():
    assert LAYERS[layer_of("kincal.model.kinematics")][0] == "model"
    assert LAYERS[layer_of("kincal.experiments.shop_floor")][0] == "interfaces"
    assert LAYERS[layer_of("kincal.experiments.run")][0] == "applications"
    assert layer_of("kincal.somewhere_else") is None


def _private_imports(module: str) -> list[str]:
    """``from kincal.x import _name`` (or ``import kincal.x._y``) in ``module`` reaching outside its own package."""
    path = _module_path(module)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").startswith("kincal"):
            targets = [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names if a.name.startswith("kincal")]
        else:
            continue
        for target in targets:
            private = [i for i, part in enumerate(target.split(".")) if part.startswith("_") and not part.startswith("__")]
            if private and not _within(package, (".".join(target.split(".")[: private[0]]),)):
                found.append(target)
    return found


@pytest.mark.parametrize("module", LAYERED_MODULES)
def test_no_private_name_is_imported_from_another_package(module):
    assert not _private_imports(module), f"{module} imports private names of another package: {_private_imports(module)}"


# ---------------------------------------------------------------- the I/O layer; nothing below the CLI imports it

#: Modules that run kincal commands (the command line itself, its entry points, chapter 8's helper that
#: shows a command and its output): the only ones allowed to import kincal.cli.
INTERFACES = ("kincal.cli", "kincal.__main__", "kincal.exercises.__main__", "kincal.experiments.shop_floor")


@pytest.mark.parametrize("module", _modules_under("kincal.io"))
def test_the_io_layer_imports_only_the_errors(module):
    outside = {m for m in kincal_imports(module) if not _within(m, ("kincal.io",))} - {"kincal", "kincal.errors"}
    assert not outside, f"{module} imports {sorted(outside)}: the I/O layer must stay below every other layer"
    assert import_chain(module, ("kincal.cli", "kincal.pipeline")) is None


@pytest.mark.parametrize("module", [m for m in _modules_under("kincal") if not _within(m, INTERFACES)])
def test_nothing_below_the_cli_imports_it(module):
    chain = import_chain(module, ("kincal.cli",))
    assert chain is None, f"{module} reaches the command line: {' -> '.join(chain)}"


def test_the_cli_check_sees_a_cli_import():
    assert import_chain("kincal.experiments.shop_floor", ("kincal.cli",)) == ["kincal.experiments.shop_floor", "kincal.cli"]


# ---------------------------------------------------------------- notebooks: short calls into kincal


NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def long_cells_defining_functions(path: Path) -> list[str]:
    """``"cell i (n lines): name, ..."`` for each code cell over the limit that defines a function or class."""
    found = []
    for i, cell in enumerate(json.loads(path.read_text(encoding="utf-8"))["cells"]):
        if cell["cell_type"] != "code":
            continue
        source = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
        lines = len(source.splitlines())
        if lines <= MAX_CELL_LINES_WITH_DEF:
            continue
        try:
            tree = ast.parse(source)
        except SyntaxError:  # IPython magics: not ours to judge here
            continue
        names = [n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
        if names:
            found.append(f"cell {i} ({lines} lines): {', '.join(names)}")
    return found


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_cells_are_short_calls_into_kincal(path):
    found = long_cells_defining_functions(path)
    if path.name in KNOWN_NOTEBOOK_DEFS:
        assert found, f"{path.name} no longer defines functions in long cells: remove it from KNOWN_NOTEBOOK_DEFS"
        pytest.xfail(f"{path.name} still defines {KNOWN_NOTEBOOK_DEFS[path.name]} in a long cell (issue #12)")
    assert not found, (f"{path.name}: code cells longer than {MAX_CELL_LINES_WITH_DEF} lines define functions "
                       f"({'; '.join(found)}); move them into kincal, with a test")


def test_the_cell_check_finds_a_helper(tmp_path):
    cell = {"cell_type": "code", "source": ["x = 1\n"] * 8 + ["def helper():\n", "    return 2\n"], "metadata": {}}
    short = {"cell_type": "code", "source": ["def f():\n", "    return 1\n"], "metadata": {}}
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps({"cells": [short, cell]}), encoding="utf-8")
    assert long_cells_defining_functions(path) == ["cell 1 (10 lines): helper"]


def _code_metrics():
    import importlib.util

    spec = importlib.util.spec_from_file_location("code_metrics", ROOT / "tools" / "code_metrics.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_no_import_cycle():
    """Strongly connected groups of the module import graph, function-local imports included."""
    metrics = _code_metrics()
    assert metrics.cycles(metrics.import_graph(SRC / "kincal")) == []


def test_the_cycle_check_sees_a_cycle():
    metrics = _code_metrics()
    assert metrics.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
