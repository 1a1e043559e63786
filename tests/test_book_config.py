"""Static checks of the book sources: table of contents, citations, bibliography, configuration.

These run without building the book (the build itself is the main job, `kincal reproduce`).
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"
NOTEBOOKS = ROOT / "notebooks"

CITE = re.compile(r"\{cite(?::[a-z]+)?\}`([^`]+)`")
BIB_ENTRY = re.compile(r"^@(\w+)\s*\{\s*([^,\s]+)\s*,", re.MULTILINE)


def _toc_files(node) -> list[str]:
    """Every ``root``/``file`` entry of a (nested) _toc.yml structure."""
    found = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("root", "file") and isinstance(value, str):
                found.append(value)
            else:
                found += _toc_files(value)
    elif isinstance(node, list):
        for item in node:
            found += _toc_files(item)
    return found


def _declared_runs() -> set[str]:
    runs = NOTEBOOKS / "runs.toml"
    if not runs.exists():
        return set()
    return {entry["name"] for entry in tomllib.loads(runs.read_text(encoding="utf-8")).get("run", [])}


def _parse_bib(text: str) -> dict[str, str]:
    """``{key: entry type}`` of a BibTeX file; raises on unbalanced braces or duplicate keys."""
    entries: dict[str, str] = {}
    for match in BIB_ENTRY.finditer(text):
        kind, key = match.group(1).lower(), match.group(2)
        if kind in ("comment", "preamble", "string"):
            continue
        depth, i = 0, text.index("{", match.start())
        for i in range(i, len(text)):
            depth += {"{": 1, "}": -1}.get(text[i], 0)
            if depth == 0:
                break
        if depth != 0:
            raise ValueError(f"references.bib: entry {key!r} has unbalanced braces")
        body = text[match.end() : i]
        if key in entries:
            raise ValueError(f"references.bib: duplicate key {key!r}")
        for field in ("title", "year"):
            if not re.search(rf"(?:^|[\s,]){field}\s*=", body):
                raise ValueError(f"references.bib: entry {key!r} has no {field}")
        if not re.search(r"(?:^|[\s,])(author|editor)\s*=", body):
            raise ValueError(f"references.bib: entry {key!r} has no author or editor")
        entries[key] = kind
    return entries


def _cited_keys() -> dict[str, set[str]]:
    """``{key: files citing it}`` over book/*.md and the markdown cells of notebooks/*.ipynb."""
    cited: dict[str, set[str]] = {}
    sources = [(p.name, p.read_text(encoding="utf-8")) for p in sorted(BOOK.glob("*.md"))]
    for nb in sorted(NOTEBOOKS.glob("*.ipynb")):
        cells = json.loads(nb.read_text(encoding="utf-8"))["cells"]
        sources.append((nb.name, "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")))
    for name, text in sources:
        for group in CITE.findall(text):
            for key in group.split(","):
                cited.setdefault(key.strip(), set()).add(name)
    return cited


@pytest.fixture(scope="module")
def toc():
    return yaml.safe_load((BOOK / "_toc.yml").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def config():
    return yaml.safe_load((BOOK / "_config.yml").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def bib():
    return _parse_bib((BOOK / "references.bib").read_text(encoding="utf-8"))


def test_toc_is_a_book_rooted_at_the_introduction(toc):
    assert toc["format"] == "jb-book"
    assert toc["root"] == "intro"
    captions = [part.get("caption") for part in toc["parts"]]
    assert captions[0] == "The memoir, re-run" and "Reference" in captions


def test_every_toc_entry_exists(toc):
    runs = _declared_runs()
    files = _toc_files(toc)
    assert files, "empty table of contents"
    missing = []
    for entry in files:
        stem = entry.removesuffix(".ipynb").removesuffix(".md")
        if stem.startswith("notebooks/"):
            name = stem.removeprefix("notebooks/")
            if not (NOTEBOOKS / f"{name}.ipynb").exists() and name not in runs:
                missing.append(f"{entry} (no notebooks/{name}.ipynb and no run {name!r} in notebooks/runs.toml)")
        elif not (BOOK / f"{stem}.md").exists():
            missing.append(f"{entry} (no book/{stem}.md)")
    assert not missing, "table of contents names missing files: " + "; ".join(missing)
    assert len(files) == len(set(files)), "a file is listed twice in _toc.yml"


def test_every_notebook_is_in_the_toc_or_only_a_run(toc):
    listed = {f.removeprefix("notebooks/") for f in _toc_files(toc) if f.startswith("notebooks/")}
    unlisted = [nb.stem for nb in sorted(NOTEBOOKS.glob("*.ipynb")) if nb.stem not in listed]
    assert not unlisted, f"notebooks not in book/_toc.yml (only_build_toc_files hides them): {unlisted}"


def test_references_parse_and_hold_the_key_works(bib):
    assert len(bib) >= 48  # the memoir's 51 numbered references, 4 listed twice, plus ours
    for key in ("jiang2018", "craig2005", "denavit1955", "kalman1960", "julier1997", "welch2003",
                "gordon1993", "kitagawa1996", "carpenter1999", "arulampalam2002", "cappe2007",
                "simon2006", "park2012", "vincze1994", "khalil2002", "dombre2012"):
        assert key in bib, f"references.bib lacks {key}"


def test_bib_parser_rejects_broken_files():
    with pytest.raises(ValueError, match="duplicate"):
        _parse_bib("@book{a, author={X}, title={T}, year={1}}\n@book{a, author={X}, title={T}, year={1}}\n")
    with pytest.raises(ValueError, match="unbalanced"):
        _parse_bib("@book{a, author={X}, title={T, year={1}\n")
    with pytest.raises(ValueError, match="no year"):
        _parse_bib("@book{a, author={X}, title={T}}\n")


def test_every_cited_key_is_in_the_bibliography(bib):
    cited = _cited_keys()
    assert cited, "no {cite} roles found at all"
    unknown = {key: sorted(files) for key, files in cited.items() if key not in bib}
    assert not unknown, f"cited but not in book/references.bib: {unknown}"


def test_config_renders_without_executing_and_with_local_mathjax(config):
    assert config["execute"]["execute_notebooks"] == "off"
    assert config.get("only_build_toc_files") is True
    assert config["sphinx"]["local_extensions"].get("local_mathjax") == "_ext"
    assert (BOOK / "_ext" / "local_mathjax.py").exists()
    assert "references.bib" in config["bibtex_bibfiles"]
    for extension in ("amsmath", "dollarmath"):
        assert extension in config["parse"]["myst_enable_extensions"]


def test_bibliography_page_lists_the_references():
    text = (BOOK / "bibliography.md").read_text(encoding="utf-8")
    assert "```{bibliography}" in text
