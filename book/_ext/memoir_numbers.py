"""The memoir's own numbers in the book, the companion's in a series of their own, and the equation index.

Numbering (Sphinx numbers every captioned figure, table and labelled equation 1, 2, 3... across the book):

* a figure whose class is ``memoir-figure-N`` (a regenerated memoir figure: ``:figclass:`` of
  ``glue:figure``, ``classes`` of a cell's ``mystnb: figure:`` metadata) is captioned "Figure N";
  ``memoir-table-N`` (a regenerated memoir table shown as a figure) "Table N".  ``{numref}`` to
  them gives the same text;
* the companion's own figures and tables are "Figure C.1", "Table C.1"... (``numfig_format``); a
  figure that holds a table (a glued DataFrame) is counted as a table when its class is
  ``companion-table``;
* a display equation labelled with a memoir label, ``$$ ... $$ (III.7)`` or ``:label: III.7``, is
  numbered "(III.7)" (and ``{eq}`III.7``` reads "(III.7)"); any other labelled equation "(C.1)"...
  Sphinx shows the number beside the equation itself: no ``\\tag``, which MathJax refuses inside
  the ``split`` environment Sphinx wraps multi-line equations in.

Equation mentions: every memoir label written in the text, "(III.7)", is recorded with the section
(or, in the API reference, the documented function) it appears in, and becomes a link: to the
equation where the book shows it, else to its row of the equation index.  The directive
``{memoir-equation-index}`` writes that index: label, where it is shown, the sections that explain
it, the functions whose docstrings cite it.  A label cited in the book that no documented function
cites is a build warning (an error in the book's warnings-as-errors build), unless the configuration
``memoir_equations_outside_scope`` says why kincal does not implement it.
"""

from __future__ import annotations

import re
from collections import defaultdict

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx import addnodes
from sphinx.transforms import SphinxTransform
from sphinx.util import logging

logger = logging.getLogger(__name__)

ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII")
#: A memoir equation label as the memoir prints it: chapter in Roman numerals, dot, number.
LABEL = re.compile(r"^(I|II|III|IV|V|VI|VII)\.(\d+)$")
MENTION = re.compile(r"\(((?:I|II|III|IV|V|VI|VII)\.\d+)\)")
MARKER = re.compile(r"^memoir-(figure|table)-(\d+)$")
#: Where a mention is neither recorded nor linked.
IGNORED = (nodes.raw, nodes.reference, nodes.target, addnodes.desc_signature, addnodes.pending_xref, addnodes.toctree)
#: Where a mention is recorded but not made a link (code, math, titles, captions).
NO_LINK = (nodes.literal, nodes.literal_block, nodes.math, nodes.math_block, nodes.FixedTextElement,
           nodes.title, nodes.caption, nodes.rubric)


class memoir_figure(nodes.figure):
    """A regenerated figure of the memoir, numbered with the memoir's number."""


class memoir_table(nodes.figure):
    """A regenerated table of the memoir shown as a figure, numbered "Table N" with the memoir's N."""


class companion_table(nodes.figure):
    """The companion's own table shown as a figure (a glued DataFrame): numbered "Table C.n"."""


class memoir_equation_ref(nodes.inline):
    """A memoir label in the text; becomes a link once every document has been read."""


class memoir_equation_index(nodes.General, nodes.Element):
    """Placeholder for the equation index, filled in once every document has been read."""


def label_key(label: str) -> tuple[int, int]:
    chapter, number = LABEL.match(label).groups()
    return ROMAN.index(chapter), int(number)


def anchor(label: str) -> str:
    return "memoir-equation-" + label.replace(".", "-").lower()


class MarkMemoirItems(SphinxTransform):
    """Give marked figures their own node class, so Sphinx numbers them in their own series."""

    default_priority = 400  # before the domains record labels and titles

    def apply(self, **kwargs) -> None:
        store = _store(self.env)
        for figure in list(self.document.findall(nodes.figure)):
            if type(figure) is not nodes.figure:
                continue
            marks = [MARKER.match(c) for c in figure["classes"]]
            marks = [m for m in marks if m]
            if marks:
                kind, number = marks[0].groups()
                cls = memoir_figure if kind == "figure" else memoir_table
            elif "companion-table" in figure["classes"]:
                cls, number = companion_table, None
            else:
                continue
            new = cls(figure.rawsource, *figure.children, **figure.attributes)
            new.source, new.line = figure.source, figure.line
            figure.replace_self(new)
            for node_id in new["ids"]:  # {numref} looks the target up by id: point it at the new node
                self.document.ids[node_id] = new
            if not new["ids"]:
                self.document.set_id(new)  # Sphinx numbers only nodes with an id
            if number is not None:
                store["items"][self.env.docname][new["ids"][0]] = int(number)


def _store(env) -> dict:
    if not hasattr(env, "kincal_memoir"):
        env.kincal_memoir = {"items": defaultdict(dict), "equations": defaultdict(dict), "mentions": defaultdict(list),
                             "index_doc": None}
    return env.kincal_memoir


def _context(node) -> tuple[str, str, str]:
    """(kind, anchor id, title) of where a mention sits: the documented object, else the section."""
    for parent in _ancestors(node):
        if isinstance(parent, addnodes.desc) and parent.get("domain") == "py":
            signature = next((c for c in parent.children if isinstance(c, addnodes.desc_signature)), None)
            if signature is not None and signature["ids"]:
                return "api", signature["ids"][0], signature["ids"][0]
    for parent in _ancestors(node):
        if isinstance(parent, nodes.section) and parent["ids"]:
            ids = list(parent["ids"]) + [i for c in parent.children if isinstance(c, nodes.target) for i in c["ids"]]
            module = next((i for i in ids if i.startswith("module-")), None)
            if module:  # a module docstring in the API reference
                return "api", module, module.removeprefix("module-")
            title = next((c for c in parent.children if isinstance(c, nodes.title)), None)
            return "text", parent["ids"][0], title.astext() if title else ""
    return "text", "", ""


def _ancestors(node):
    parent = node.parent
    while parent is not None:
        yield parent
        parent = parent.parent


def collect(app, doctree) -> None:
    """Record labelled equations and label mentions of this document; wrap mentions for linking."""
    env = app.env
    store = _store(env)
    docname = env.docname
    for block in doctree.findall(nodes.math_block):
        if block.get("label") and block["ids"]:
            store["equations"][docname][block["ids"][0]] = block["label"]
            if LABEL.match(block["label"]):
                kind, section, title = _context(block)
                store["mentions"][docname].append({"label": block["label"], "kind": "shown", "anchor": block["ids"][0],
                                                   "section": section, "title": title})
    if any(True for _ in doctree.findall(memoir_equation_index)):
        store["index_doc"] = docname
        return
    for text in list(doctree.findall(nodes.Text)):
        if not MENTION.search(text) or any(isinstance(p, IGNORED) for p in _ancestors(text)):
            continue
        kind, section, title = _context(text)
        parent = text.parent
        pieces, last = [], 0
        for match in MENTION.finditer(text):
            label = match.group(1)
            store["mentions"][docname].append({"label": label, "kind": kind, "anchor": section, "title": title})
            pieces.append(nodes.Text(text[last:match.start()]))
            pieces.append(memoir_equation_ref(match.group(0), match.group(0), label=label))
            last = match.end()
        pieces.append(nodes.Text(text[last:]))
        if any(isinstance(p, NO_LINK) for p in _ancestors(text)):
            continue  # recorded, but code, math, a title or a caption is not made a link
        parent.replace(text, [p for p in pieces if not (isinstance(p, nodes.Text) and not str(p))])


def renumber(app, env) -> list[str]:
    """After Sphinx has numbered everything: memoir items get the memoir's numbers, the rest a C series."""
    store = _store(env)
    for docname, numbers in env.toc_fignumbers.items():
        for figtype in ("memoir-figure", "memoir-table"):
            for node_id in list(numbers.get(figtype, {})):
                numbers[figtype][node_id] = (store["items"][docname].get(node_id, 0),)
    # Equations: the memoir's labels are their numbers; the companion's own equations are C.1, C.2...
    ordered = sorted(((number, docname, node_id) for docname, numbers in env.toc_fignumbers.items()
                      for node_id, number in numbers.get("displaymath", {}).items()), key=lambda t: t[0])
    k = 0
    for _, docname, node_id in ordered:
        label = store["equations"][docname].get(node_id, "")
        if LABEL.match(label):
            env.toc_fignumbers[docname]["displaymath"][node_id] = tuple(label.split("."))
        else:
            k += 1
            env.toc_fignumbers[docname]["displaymath"][node_id] = ("C", k)
    return []


def _shown(store) -> dict[str, tuple[str, str]]:
    return {m["label"]: (docname, m["anchor"]) for docname, ms in store["mentions"].items() for m in ms if m["kind"] == "shown"}


def check(app, env) -> None:
    store = _store(env)
    cited_in_text = {m["label"] for ms in store["mentions"].values() for m in ms if m["kind"] in ("text", "shown")}
    cited_in_api = {m["label"] for ms in store["mentions"].values() for m in ms if m["kind"] == "api"}
    api_docs = any(m["kind"] == "api" for ms in store["mentions"].values() for m in ms)
    outside = set(app.config.memoir_equations_outside_scope)
    if api_docs and store["index_doc"]:
        for label in sorted(cited_in_text - cited_in_api - outside, key=label_key):
            logger.warning(f"memoir equation ({label}) is cited in the book but no documented kincal function cites it "
                           "(add the label to the docstring of the function that implements it)",
                           type="memoir", subtype="unimplemented")
    seen: dict[str, str] = {}
    for docname, equations in store["equations"].items():
        for label in equations.values():
            if LABEL.match(label) and label in seen and seen[label] != docname:
                logger.warning(f"memoir equation ({label}) is shown in both {seen[label]} and {docname}",
                               type="memoir", subtype="duplicate")
            seen[label] = docname


def resolve(app, doctree, fromdocname) -> None:
    """Turn mentions into links and write the equation index."""
    store = _store(app.env)
    builder = app.builder
    shown = _shown(store)
    index_doc = store["index_doc"]

    def uri(docname: str, node_id: str) -> str:
        return (builder.get_relative_uri(fromdocname, docname) if docname != fromdocname else "") + "#" + node_id

    for ref in list(doctree.findall(memoir_equation_ref)):
        label = ref["label"]
        if label in shown:
            target = uri(*shown[label])
        elif index_doc:
            target = uri(index_doc, anchor(label))
        else:
            ref.replace_self(nodes.Text(ref.astext()))
            continue
        link = nodes.reference("", ref.astext(), internal=True, refuri=target, classes=["memoir-equation-ref"],
                               reftitle=f"the memoir's equation ({label})")
        ref.replace_self(link)
    for placeholder in list(doctree.findall(memoir_equation_index)):
        placeholder.replace_self(_index_table(store, shown, uri, app))


def _index_table(store, shown, uri, app) -> nodes.Node:
    """A definition list, one entry per label: where it is shown, the sections using it, its functions."""
    by_label: dict[str, dict[str, dict]] = defaultdict(lambda: {"text": {}, "api": {}})
    titles = app.env.titles
    for docname, mentions in store["mentions"].items():
        for m in mentions:
            if m["kind"] != "shown":
                by_label[m["label"]][m["kind"]][(docname, m["anchor"])] = m["title"]
    for label in shown:
        by_label.setdefault(label, {"text": {}, "api": {}})
    outside = app.config.memoir_equations_outside_scope
    page_title = lambda docname: titles[docname].astext() if docname in titles else docname  # noqa: E731
    entries = nodes.definition_list(classes=["memoir-equation-index"])
    for label in sorted(by_label, key=label_key):
        mentions = by_label[label]
        item = nodes.definition_list_item()
        item += nodes.term("", "", nodes.strong("", f"({label})"), ids=[anchor(label)])
        definition = nodes.definition()
        item += definition
        where = nodes.paragraph("", "", nodes.emphasis("", "Shown in: "))
        if label in shown:
            docname, node_id = shown[label]
            where += nodes.reference("", page_title(docname), internal=True, refuri=uri(docname, node_id))
        else:
            where += nodes.Text("not displayed in the book (the memoir prints it)")
        definition += where
        pages: dict[str, list] = defaultdict(list)
        for (docname, node_id), title in sorted(mentions["text"].items()):
            pages[docname].append((node_id, title))
        if pages:
            used = nodes.paragraph("", "", nodes.emphasis("", "Explained or used in: "))
            for i, (docname, sections) in enumerate(sorted(pages.items(), key=lambda kv: page_title(kv[0]))):
                if i:
                    used += nodes.Text("; ")
                used += nodes.reference("", page_title(docname), internal=True, refuri=uri(docname, sections[0][0]))
                named = [(node_id, title) for node_id, title in sections if title and title != page_title(docname)]
                if named:
                    used += nodes.Text(" (")
                    for j, (node_id, title) in enumerate(named):
                        if j:
                            used += nodes.Text(", ")
                        used += nodes.reference("", title, internal=True, refuri=uri(docname, node_id))
                    used += nodes.Text(")")
            definition += used
        code = nodes.paragraph("", "", nodes.emphasis("", "Implemented by: "))
        if mentions["api"]:
            for i, ((docname, node_id), _) in enumerate(sorted(mentions["api"].items(), key=lambda kv: kv[0][1])):
                if i:
                    code += nodes.Text(", ")
                code += nodes.reference("", "", nodes.literal("", node_id.removeprefix("module-").removeprefix("kincal.")),
                                        internal=True, refuri=uri(docname, node_id))
        elif label in outside:
            code += nodes.Text(f"outside kincal: {outside[label]}")
        else:
            code += nodes.Text("no documented function")
        definition += code
        entries += item
    return entries


class EquationIndexDirective(Directive):
    """``{memoir-equation-index}``: the table of every memoir label the companion uses."""

    def run(self):
        return [memoir_equation_index()]


def purge(app, env, docname) -> None:
    store = _store(env)
    for key in ("items", "equations", "mentions"):
        store[key].pop(docname, None)
    if store["index_doc"] == docname:
        store["index_doc"] = None


def merge(app, env, docnames, other) -> None:
    store, theirs = _store(env), _store(other)
    for key in ("items", "equations", "mentions"):
        for docname in docnames:
            if docname in theirs[key]:
                store[key][docname] = theirs[key][docname]
    store["index_doc"] = store["index_doc"] or theirs["index_doc"]


def _visit_figure(self, node):
    self.visit_figure(node)


def _depart_figure(self, node):
    self.depart_figure(node)


def _caption_title(node) -> str | None:
    caption = next((c for c in node.children if isinstance(c, nodes.caption)), None)
    return caption.astext() if caption is not None else None


def _config(app, config) -> None:
    formats = {"figure": "Figure C.%s", "table": "Table C.%s", "code-block": "Listing C.%s",
               "memoir-figure": "Figure %s", "memoir-table": "Table %s"}
    config.numfig_format = {**(config.numfig_format or {}), **formats}
    config.math_eqref_format = "({number})"


def setup(app):
    for cls, figtype in ((memoir_figure, "memoir-figure"), (memoir_table, "memoir-table"), (companion_table, "table")):
        app.add_enumerable_node(cls, figtype, _caption_title,
                                html=(_visit_figure, _depart_figure), latex=(_visit_figure, _depart_figure),
                                text=(_visit_figure, _depart_figure), man=(_visit_figure, _depart_figure),
                                texinfo=(_visit_figure, _depart_figure))
    app.add_node(memoir_equation_ref, html=(lambda self, node: self.visit_inline(node), lambda self, node: self.depart_inline(node)))
    app.add_node(memoir_equation_index)
    app.add_directive("memoir-equation-index", EquationIndexDirective)
    # {label: why kincal does not implement it}, for labels the book cites only to place a term
    # (the glossary) and that no function of the companion implements.
    app.add_config_value("memoir_equations_outside_scope", {}, "env", types=[dict])
    app.add_transform(MarkMemoirItems)
    app.connect("config-inited", _config)
    app.connect("doctree-read", collect)
    app.connect("env-get-updated", renumber, priority=900)
    app.connect("env-check-consistency", check)
    app.connect("doctree-resolved", resolve)
    app.connect("env-purge-doc", purge)
    app.connect("env-merge-info", merge)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "env_version": 1}
