"""``{kincal-api}``: the API reference of every public module of kincal, generated, never hand-kept.

For each public module (no part of its dotted name starts with ``_``) the directive writes a
section with the module's docstring and its own functions and classes (those defined in it:
a package's re-exports are documented once, where they are defined), through
``sphinx.ext.autodoc``; docstrings are numpydoc, read by ``sphinx.ext.napoleon``.
Options: ``:package:`` (default ``kincal``).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def public_modules(package: str = "kincal") -> list[str]:
    """Dotted names of the public modules of ``package``, the package first, then sorted."""
    root = importlib.import_module(package)
    names = [package] + sorted(m.name for m in pkgutil.walk_packages(root.__path__, package + "."))
    return [n for n in names if not any(part.startswith("_") for part in n.split("."))]


def own_members(module_name: str) -> list[str]:
    """Public functions and classes defined in the module itself (re-exports excluded), in source order."""
    module = importlib.import_module(module_name)
    members = [(name, obj) for name, obj in vars(module).items()
               if not name.startswith("_") and (inspect.isfunction(obj) or inspect.isclass(obj))
               and getattr(obj, "__module__", None) == module_name]
    def line(obj):
        try:
            return inspect.getsourcelines(obj)[1]
        except (OSError, TypeError):
            return 0
    return [name for name, obj in sorted(members, key=lambda item: line(item[1]))]


class KincalApiDirective(SphinxDirective):
    has_content = False
    option_spec = {"package": directives.unchanged}

    def run(self):
        package = self.options.get("package", "kincal")
        lines = []  # MyST: a heading per module, the autodoc directives in an eval-rst block (docstrings are reST)
        for name in public_modules(package):
            lines += [f"## `{name}`", "", "```{eval-rst}", f".. automodule:: {name}", "   :no-members:", ""]
            members = own_members(name)
            for member in members:
                obj = getattr(importlib.import_module(name), member)
                kind = "autoclass" if inspect.isclass(obj) else "autofunction"
                lines += [f".. {kind}:: {name}.{member}"] + (["   :members:", "   :show-inheritance:"] if kind == "autoclass" else []) + [""]
            lines += ["```", ""]
        container = nodes.section()
        container.document = self.state.document
        nested_parse_with_titles(self.state, StringList(lines, source="kincal-api"), container)
        return container.children


def setup(app):
    app.setup_extension("sphinx.ext.autodoc")
    app.setup_extension("sphinx.ext.napoleon")
    app.add_directive("kincal-api", KincalApiDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
