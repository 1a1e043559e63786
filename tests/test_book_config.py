"""Static checks of the book sources: table of contents, citations, bibliography, configuration.

These run without building the book (the build itself is the main job, `kincal reproduce`).
"""

from __future__ import annotations

import io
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
        depth, start = 0, text.index("{", match.start())
        for i in range(start, len(text)):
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


# --- the memoir's numbering and the equation index (book/_ext/memoir_numbers.py) ---------------------

MEMOIR_LABEL = re.compile(r"\(((?:I|II|III|IV|V|VI|VII)\.\d+)\)")


def _book_texts() -> dict[str, str]:
    """Every text a reader sees: the book's pages and the notebooks' markdown cells."""
    texts = {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8") for p in sorted(BOOK.rglob("*.md"))}
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        texts[str(path.relative_to(ROOT))] = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
    return texts


def _docstring_labels() -> dict[str, set[str]]:
    """``{label: {qualified names}}`` of the public kincal objects (and modules) whose docstrings cite it."""
    import importlib
    import inspect
    import sys

    sys.path.insert(0, str(BOOK / "_ext"))
    try:
        from kincal_api import own_members, public_modules
    finally:
        sys.path.pop(0)
    found: dict[str, set[str]] = {}
    for module_name in public_modules():
        module = importlib.import_module(module_name)
        objects = [(module_name, module)]
        for name in own_members(module_name):
            obj = getattr(module, name)
            objects.append((f"{module_name}.{name}", obj))
            if inspect.isclass(obj):
                objects += [(f"{module_name}.{name}.{m}", v) for m, v in vars(obj).items()
                            if not m.startswith("_") and callable(v)]
        for qualified, obj in objects:
            for label in MEMOIR_LABEL.findall(inspect.getdoc(obj) or ""):
                found.setdefault(label, set()).add(qualified)
    return found


def test_every_memoir_equation_the_book_cites_is_implemented_by_a_documented_function(config):
    cited = {label: sorted(name for name, text in _book_texts().items() if f"({label})" in text)
             for text in _book_texts().values() for label in MEMOIR_LABEL.findall(text)}
    implemented = _docstring_labels()
    outside = config["sphinx"]["config"]["memoir_equations_outside_scope"]
    missing = {label: pages for label, pages in cited.items() if label not in implemented and label not in outside}
    assert not missing, f"labels cited in the book that no kincal docstring cites (equation index row without a function): {missing}"
    assert not set(outside) & set(implemented), "a label marked outside kincal's scope is implemented after all"
    assert {"III.7", "III.24", "II.38", "I.1"} <= set(cited) & set(implemented)


def test_the_book_displays_memoir_equations_with_labels_not_tags():
    texts = _book_texts()
    assert not [name for name, text in texts.items() if "\\tag{" in text], "use $$ ... $$ (III.7): MathJax refuses \\tag in split"
    chapter1 = texts["notebooks/01_dh_modelling.ipynb"]
    for label in ("I.1", "I.4", "III.1", "III.7"):
        assert f"$$ ({label})" in chapter1


@pytest.fixture(scope="module")
def mini_book(tmp_path_factory):
    """A three-page Sphinx project using the book's extension: a chapter, an API page, the index."""
    from sphinx.application import Sphinx

    src = tmp_path_factory.mktemp("mini")
    (src / "mini_module.py").write_text(
        '"""A module."""\n\n\ndef jacobian():\n    """The identification Jacobian (III.7)."""\n\n\n'
        'def other():\n    """Nothing cited."""\n', encoding="utf-8")
    (src / "conf.py").write_text(
        "import sys\n"
        f"sys.path[:0] = [{str(BOOK / '_ext')!r}, {str(src)!r}]\n"
        "extensions = ['sphinx.ext.autodoc', 'sphinx.ext.napoleon', 'memoir_numbers']\n"
        "numfig = True\nmemoir_equations_outside_scope = {'I.19': 'dynamics'}\n", encoding="utf-8")
    (src / "index.rst").write_text(
        "Chapter\n=======\n\n.. toctree::\n\n   api\n   equations\n\n"
        "Section one\n-----------\n\nThe model (III.7) and the dynamics (I.19), see :eq:`III.7` and :numref:`fig-23`.\n\n"
        ".. math::\n   :label: III.7\n\n   Y = J X \\\\\n   J \\in R^{3 \\times 24}\n\n"
        ".. math::\n   :label: own\n\n   a = b\n\n"
        ".. figure:: pixel.png\n   :name: fig-23\n   :figclass: memoir-figure-23\n\n   Regenerated.\n\n"
        ".. figure:: pixel.png\n   :name: fig-own\n\n   The companion's.\n\n"
        ".. figure:: pixel.png\n   :figclass: memoir-table-3\n\n   Regenerated table.\n", encoding="utf-8")
    (src / "pixel.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (src / "api.rst").write_text("API\n===\n\n.. autofunction:: mini_module.jacobian\n\n.. autofunction:: mini_module.other\n",
                                 encoding="utf-8")
    (src / "equations.rst").write_text("Equations\n=========\n\n.. memoir-equation-index::\n", encoding="utf-8")
    out = src / "_build"
    warnings = io.StringIO()
    app = Sphinx(str(src), str(src), str(out), str(src / "_doctrees"), "html", status=None, warning=warnings,
                 freshenv=True)
    app.build()
    return out, warnings.getvalue()


def test_memoir_items_carry_the_memoirs_numbers_and_the_companions_a_c_series(mini_book):
    out, warnings = mini_book
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Figure 23" in page and "Table 3" in page and "Figure C.1" in page
    assert "Fig. 1" not in page and "Figure C.2" not in page  # the memoir items are not counted in the C series
    assert '<span class="eqno">(III.7)' in page and '<span class="eqno">(C.1)' in page
    assert "\\tag" not in page and 'href="#equation-iii-7">(III.7)</a>' in page  # {eq} reads (III.7)
    assert ">Figure 23<" in page  # {numref} to a memoir figure
    assert "WARNING" not in warnings.replace("WARNING: image file not readable", ""), warnings


def test_equation_index_links_label_section_and_function(mini_book):
    out, _ = mini_book
    index = (out / "equations.html").read_text(encoding="utf-8")
    row = index[index.index('id="memoir-equation-iii-7"'):]
    row = row[: row.index("</dd>")]
    assert 'href="index.html#equation-iii-7"' in row  # where it is shown
    assert 'href="index.html#section-one"' in row  # the section that explains it
    assert 'href="api.html#mini_module.jacobian"' in row and "other" not in row  # the function citing it
    assert "outside kincal: dynamics" in index
    chapter = (out / "index.html").read_text(encoding="utf-8")
    assert 'class="memoir-equation-ref reference internal" href="#equation-iii-7"' in chapter  # text mention is a link
    assert 'href="equations.html#memoir-equation-i-19"' in chapter  # not shown: to its row of the index
    api = (out / "api.html").read_text(encoding="utf-8")
    assert 'href="index.html#equation-iii-7"' in api  # the docstring's label links to the equation


def test_a_cited_but_unimplemented_equation_fails_the_build(tmp_path):
    from sphinx.application import Sphinx

    (tmp_path / "conf.py").write_text(f"import sys\nsys.path.insert(0, {str(BOOK / '_ext')!r})\n"
                                      "extensions = ['sphinx.ext.autodoc', 'memoir_numbers']\n", encoding="utf-8")
    (tmp_path / "mod.py").write_text('def f():\n    """Implements (III.7)."""\n', encoding="utf-8")
    (tmp_path / "index.rst").write_text(
        "T\n=\n\n.. toctree::\n\n   eq\n\nUses (III.7) and (III.24).\n\n"
        ".. autofunction:: mod.f\n", encoding="utf-8")
    (tmp_path / "eq.rst").write_text("E\n=\n\n.. memoir-equation-index::\n", encoding="utf-8")
    (tmp_path / "conf.py").write_text((tmp_path / "conf.py").read_text() + f"sys.path.insert(0, {str(tmp_path)!r})\n")
    warnings = io.StringIO()
    Sphinx(str(tmp_path), str(tmp_path), str(tmp_path / "_b"), str(tmp_path / "_d"), "html", status=None,
           warning=warnings, freshenv=True).build()
    text = warnings.getvalue()
    assert "(III.24) is cited in the book but no documented kincal function cites it" in text
    assert "(III.7)" not in text.replace("(III.24)", "")


def test_bibliography_labels_are_author_year_clean_and_unique():
    import sys

    from pybtex.database import parse_file

    sys.path.insert(0, str(BOOK / "_ext"))
    try:
        import bib_author_year
    finally:
        sys.path.pop(0)
    entries = sorted(parse_file(str(BOOK / "references.bib")).entries.values(),
                     key=bib_author_year.AuthorYearSorting().sorting_key)
    labels = list(bib_author_year.AuthorYearLabelStyle().format_labels(entries))
    assert len(set(labels)) == len(labels)
    bad = [label for label in labels if not re.fullmatch(r"[^\W\d][^\\{}$]* (\d{4}|n\.d\.)[a-z]?", label)]
    assert not bad, bad
    assert {"Kalman 1960", "Julier & Uhlmann 1997", "Jiang et al. 2018", "Cappé et al. 2007", "Rotella n.d.",
            "OQLF 2022a"} <= set(labels)
    titles = [e.fields.get("title", "") for e in entries]
    assert not [t for t in titles if "$" in t], "math in a title renders raw: write it in Unicode (H∞)"


SUBSTITUTION = re.compile(r"\{\{\s*([A-Za-z_]\w*)\s*\}\}")


def test_every_substitution_a_page_uses_is_computed():
    from kincal.plotting.glue import book_substitutions

    computed = book_substitutions()
    used = {(p.relative_to(BOOK).as_posix(), name)
            for p in sorted(BOOK.rglob("*.md")) if "_build" not in p.parts
            for name in SUBSTITUTION.findall(p.read_text(encoding="utf-8"))}
    assert used, "no page uses a computed substitution"
    missing = sorted((page, name) for page, name in used if name not in computed)
    assert not missing, f"substitutions used but not computed by book_substitutions(): {missing}"


def test_per_chapter_exercise_counts_add_up_to_the_registry():
    from kincal.exercises import EXERCISES
    from kincal.exercises import NOTEBOOKS as EXERCISE_NOTEBOOKS
    from kincal.plotting.glue import book_substitutions

    values = book_substitutions()
    chapters = sorted(EXERCISE_NOTEBOOKS)
    assert sum(int(values[f"n_exercises_{c}"]) for c in chapters) == len(EXERCISES) == int(values["n_exercises"])
    assert int(values["min_exercises_per_chapter"]) == min(int(values[f"n_exercises_{c}"]) for c in chapters)
    for c in chapters:
        functions = [e.function for e in EXERCISES.values() if e.chapter == c]
        assert values[f"exercise_functions_{c}"] == ", ".join(f"`{f}`" for f in functions)
    teachers = (BOOK / "teachers.md").read_text(encoding="utf-8")
    assert not re.search(r"chapter \d: \d+ exercises", teachers), "a per-chapter count is typed on the teachers' page"


def test_exercise_pages_share_one_title_pattern_that_is_not_a_chapter_title():
    """The shop-floor page's "Next" link is the first exercise page's title: it must not read "Chapter 1"."""
    from kincal.exercises.build_notebooks import TITLES

    for chapter, (title, page) in TITLES.items():
        heading = (BOOK / "exercises" / f"{page}.md").read_text(encoding="utf-8").splitlines()[0]
        assert heading == f"# {title}", f"book/exercises/{page}.md: title {heading!r}, build_notebooks says {title!r}"
        assert re.fullmatch(rf"Exercises {chapter} — \S.*", title), title
