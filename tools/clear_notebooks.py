"""Strip outputs and execution counts from notebooks before committing them.

Usage: python tools/clear_notebooks.py [NOTEBOOK ...]   (default: notebooks/*.ipynb)
Prints the notebooks it changed; exits 0.  ``--check`` exits 1 if any would change.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def clear(notebook: dict) -> dict:
    """Return ``notebook`` with code-cell outputs and execution counts removed."""
    for cell in notebook.get("cells", []):
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
        cell.get("metadata", {}).pop("execution", None)
        cell.get("metadata", {}).pop("papermill", None)
    notebook.get("metadata", {}).pop("papermill", None)
    return notebook


def main(argv: list[str]) -> int:
    check = "--check" in argv
    paths = [Path(a) for a in argv if a != "--check"] or sorted(Path("notebooks").glob("*.ipynb"))
    changed = []
    for path in paths:
        text = path.read_text(encoding="utf-8")
        cleaned = json.dumps(clear(json.loads(text)), indent=1, ensure_ascii=False) + "\n"
        if cleaned != text:
            changed.append(path)
            if not check:
                path.write_text(cleaned, encoding="utf-8")
    for path in changed:
        print(("would clear " if check else "cleared ") + str(path))
    return 1 if (check and changed) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
