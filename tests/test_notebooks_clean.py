"""Every chapter notebook is committed clean and starts with a literal `parameters` cell."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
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


#: C0 controls other than tab, newline and carriage return, DEL and the C1 controls: never meant in a
#: source (a "\a" in a non-raw string is how a BEL replaced the "\a" of "\approx" once).
CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")
BOOK_SOURCES = sorted((ROOT / "book").rglob("*.md")) + sorted((ROOT / "book").rglob("*.bib")) + sorted((ROOT / "book").rglob("*.yml"))


def control_characters(text: str) -> list[str]:
    """``"line L col C: U+XXXX"`` for every control character in ``text``."""
    found = []
    for number, line in enumerate(text.splitlines(), start=1):
        found += [f"line {number} col {m.start() + 1}: U+{ord(m.group()):04X}" for m in CONTROL.finditer(line)]
    return found


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_cells_have_no_control_characters(path):
    problems = [f"cell {i} {p}" for i, cell in enumerate(_load(path)["cells"]) for p in control_characters(_source(cell))]
    assert not problems, f"{path.name}: " + "; ".join(problems)


@pytest.mark.parametrize("path", BOOK_SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_book_sources_have_no_control_characters(path):
    problems = control_characters(path.read_text(encoding="utf-8"))
    assert not problems, f"{path.relative_to(ROOT)}: " + "; ".join(problems)


def test_control_character_check_finds_a_bel():
    assert control_characters("$2/\\sqrt 2 \approx 1.41$") == ["line 1 col 12: U+0007"]
    assert control_characters("tab\tand\r\nnewline, é, ≈") == []


#: Code cells longer than this are folded in the book (shown on demand), so that the prose leads.
MAX_OPEN_CODE_LINES = 8
FOLDED = {"hide-input", "hide-cell", "remove-input", "remove-cell"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_long_code_cells_are_folded(path):
    cells = _load(path)["cells"]
    first_text = next(i for i, c in enumerate(cells) if c["cell_type"] == "markdown")  # the pipeline folds those above
    open_long = [
        f"cell {i} ({len(_source(c).splitlines())} lines)" for i, c in enumerate(cells)
        if i > first_text and c["cell_type"] == "code" and len(_source(c).splitlines()) > MAX_OPEN_CODE_LINES
        and not FOLDED & set(c.get("metadata", {}).get("tags", []))
    ]
    assert not open_long, f"{path.name}: tag hide-input on " + ", ".join(open_long)
