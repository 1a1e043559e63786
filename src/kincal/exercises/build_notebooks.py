"""Write the student notebooks of ``exercises/`` from the reference solutions.

Usage (from the repository root): ``python -m kincal.exercises.build_notebooks [OUT_DIR]`` (default
``exercises``). Stubs, headings, "How it is checked" sentences (from the book) and check cells are
generated; what a teacher writes by hand is kept from the committed notebooks (:data:`NOTEBOOK_DIR`):
the ``parameters`` cell, each exercise's statement and the cells after its check cell. Re-run it
after editing a solution's signature or docstring, a title or a book statement.
"""

from __future__ import annotations

import inspect
import json
import re
import sys
import textwrap
from pathlib import Path

from kincal.exercises import EXERCISES, NOTEBOOKS, exercises_for


def md(text, **meta):
    return {"cell_type": "markdown", "metadata": meta, "source": textwrap.dedent(text).strip("\n").splitlines(keepends=True)}


def code(text, tags=()):
    meta = {"tags": list(tags)} if tags else {}
    return {"cell_type": "code", "execution_count": None, "metadata": meta, "outputs": [],
            "source": textwrap.dedent(text).strip("\n").splitlines(keepends=True)}


def stub(name: str) -> str:
    """Source of the stub of exercise function ``name``: the solution's signature and docstring."""
    solution = EXERCISES[name].solution
    doc = "\n".join(("    " + line) if line else "" for line in inspect.getdoc(solution).splitlines())
    return (f'def {name}{inspect.signature(solution)}:\n    """{doc.lstrip()}\n    """\n'
            f'    raise NotImplementedError("{name}: replace this line with your code")\n')


TITLES = {1: ("Exercises 1 — DH modelling", "01_dh"), 2: ("Exercises 2 — Kalman filters", "02_kalman"),
          3: ("Exercises 3 — Particle filters", "03_particles"), 4: ("Exercises 4 — The RS10N experiments", "04_experiments"),
          5: ("Exercises 5 — Identifiability and pose selection", "05_identifiability"),
          6: ("Exercises 6 — Monte Carlo verdicts", "06_monte_carlo"),
          7: ("Exercises 7 — Calibrating a real arm", "07_real_arm"),
          8: ("Exercises 8 — From calibration to the shop floor", "08_shop_floor")}


#: The book's exercise pages (of the repository checkout): their "How it is checked" sentences are the notebooks'.
BOOK_PAGES = Path(__file__).resolve().parents[3] / "book" / "exercises"
#: The committed student notebooks, whose hand-written cells :func:`build` keeps.
NOTEBOOK_DIR = Path(__file__).resolve().parents[3] / "exercises"
#: Statement of an exercise that has none yet in its notebook.
NO_STATEMENT = "*(Statement: write it in this cell, above the line “How it is checked”.)*"


def checked_statements() -> dict[str, str]:
    """``{exercise function: its "How it is checked" sentence}``, read from the ``{exercise}`` blocks of
    the book's pages (:data:`BOOK_PAGES`)."""
    functions = {e.label: name for name, e in EXERCISES.items()}
    out = {}
    for page in sorted(BOOK_PAGES.glob("*.md")):
        for block in re.findall(r"^:::\{exercise\}.*?^:::$", page.read_text(encoding="utf-8"), flags=re.S | re.M):
            label = re.search(r"^:label: (\S+)$", block, flags=re.M).group(1)
            out[functions[label]] = re.search(r"^\*\*How it is checked:\*\* (.+)$", block, flags=re.M).group(1)
    return out


#: What `kincal exercises grade` adds to every statement (the teachers' page explains it).
GRADED = ("`kincal exercises grade` checks each exercise at three seeds, runs only the notebook's imports, "
          "`def`/`class` statements and constants (literals, and values computed from them with numpy, math or "
          "scipy), in a process of its own that cannot import `kincal.exercises` nor start `multiprocessing` "
          "processes, and that may write files of at most 1 MiB.")


def _written(path: Path) -> tuple[str | None, dict[str, str], dict[str, list[dict]]]:
    """The hand-written parts of a committed notebook: its ``parameters`` cell, each exercise's statement
    (by label) and the cells after each exercise's check cell (by label)."""
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"] if path.is_file() else []
    params, statements, after, label = None, {}, {}, None
    for cell in cells:
        text, tags = "".join(cell["source"]), cell["metadata"].get("tags", [])
        found = re.search(r"\(Book: exercise `([^`]+)`\.\)$", text) if cell["cell_type"] == "markdown" else None
        if found:
            label = found.group(1)
            statements[label] = text.split("\n\n", 1)[1].rsplit("\n\n**How it is checked:**", 1)[0]
        elif "parameters" in tags:
            params = text
        elif label is not None and "check" in tags:
            after[label] = []
        elif label in after and not {"exercise", "check"} & set(tags):
            after[label].append({**cell, "source": text})
    return params, statements, after


def build(out: Path) -> list[Path]:
    """Write the student notebook of every chapter into the folder ``out``; the paths written."""
    checked = checked_statements()
    written = []
    for chapter, nb_name in NOTEBOOKS.items():
        title, page = TITLES[chapter]
        params, statements, after = _written(NOTEBOOK_DIR / nb_name)
        exs = exercises_for(chapter)
        module = exs[0].checker.__module__
        checkers = ", ".join(e.checker_name for e in exs)
        cells = [code(params or "seed = 0  # seed of the checkers' random test inputs (any integer)\n",
                      tags=("parameters",)),
                 code(("import math\n" if chapter == 6 else "") + f"import numpy as np\n\nfrom {module} import {checkers}\n"),
                 md(f"""
    # {title}

    Fill in each function below — keep its name, it is the contract — run its cell, then run the check cell under it.
    A check calls your function on seeded test inputs, compares with a reference and tells you what it expected,
    what came back and where they differ. The statements, hints and solutions are in the book, page
    *Course exercises → {title}* (`book/exercises/{page}.md`).

    From a terminal you can check the whole notebook at once (save it first):
    `kincal exercises check exercises/{nb_name}` (or `python -m kincal.exercises check exercises/{nb_name}`).

    {GRADED}
    """)]
        for k, e in enumerate(exs, start=1):
            cells.append(md(f"## Exercise {chapter}.{k} — {e.title}\n\n{statements.get(e.label, NO_STATEMENT)}\n\n"
                            f"**How it is checked:** {checked[e.function]}\n\n(Book: exercise `{e.label}`.)"))
            cells.append(code(stub(e.function), tags=("exercise",)))
            cells.append(code(f"{e.checker_name}({e.function}, seed=seed)", tags=("check",)))
            cells.extend(md(c["source"], **c["metadata"]) if c["cell_type"] == "markdown"
                         else code(c["source"], tags=c["metadata"].get("tags", ())) for c in after.get(e.label, []))
        for k, cell in enumerate(cells):
            cell["id"] = f"{chapter}-{k:02d}"
        nb = {"cells": cells, "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
                                           "language_info": {"name": "python"}},
              "nbformat": 4, "nbformat_minor": 5}
        path = out / nb_name
        path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for written_path in build(Path(sys.argv[1] if len(sys.argv) > 1 else "exercises")):
        print("wrote", written_path)
