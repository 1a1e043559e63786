"""Every chapter notebook is committed clean and starts with a literal `parameters` cell."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
KERNELSPEC = {"name": "python3", "display_name": "Python 3", "language": "python"}


def _load(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _source(cell) -> str:
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


def literal_assignments_only(source: str) -> list[str]:
    """Problems that make ``source`` more than ``name = <literal>`` lines (empty list if none)."""
    problems = []
    for node in ast.parse(source).body:
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if not all(isinstance(t, ast.Name) for t in targets):
                problems.append(f"line {node.lineno}: assigns to something other than a plain name")
            try:
                ast.literal_eval(node.value)
            except (ValueError, TypeError, SyntaxError):
                problems.append(f"line {node.lineno}: {ast.unparse(node.value)!r} is not a literal")
        else:
            problems.append(f"line {node.lineno}: {type(node).__name__} is not an assignment")
    return problems


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks/*.ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_has_no_outputs(path):
    dirty = [
        i for i, cell in enumerate(_load(path)["cells"])
        if cell["cell_type"] == "code" and (cell.get("outputs") or cell.get("execution_count") is not None)
    ]
    assert not dirty, f"{path.name}: cells {dirty} have outputs or execution counts; run tools/clear_notebooks.py"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_first_code_cell_is_literal_parameters(path):
    nb = _load(path)
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, f"{path.name} has no code cell"
    first = code[0]
    assert "parameters" in first.get("metadata", {}).get("tags", []), f"{path.name}: first code cell not tagged 'parameters'"
    problems = literal_assignments_only(_source(first))
    assert not problems, f"{path.name} parameters cell: " + "; ".join(problems)
    assert "seed" in {n.targets[0].id for n in ast.parse(_source(first)).body if isinstance(n, ast.Assign)}
    assert nb["metadata"].get("kernelspec") == KERNELSPEC, f"{path.name}: kernelspec must be {KERNELSPEC}"


def test_literal_check_catches_code():
    assert literal_assignments_only("seed = 1\nnames = ['a', 'b']\nscale = -1e-3") == []
    assert literal_assignments_only("import numpy as np")
    assert literal_assignments_only("x = np.pi")
    assert literal_assignments_only("a.b = 1")
    assert literal_assignments_only("print(1)")
