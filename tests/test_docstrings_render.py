"""Every public docstring renders as the book's API page renders it (napoleon's numpydoc, then reST).

The book build treats a reST warning as an error, so a docstring whose list or field block is
malformed stops the main job; this finds it in the tests, naming the object and the message.
Sphinx's own roles (``:func:``, ``:class:``...) are registered as plain literals here: what is
checked is the reST structure, not the cross-references (the book build checks those).
"""

from __future__ import annotations

import importlib
import inspect
import io
import sys
from pathlib import Path

import pytest

docutils_core = pytest.importorskip("docutils.core")
roles = pytest.importorskip("docutils.parsers.rst.roles")
napoleon = pytest.importorskip("sphinx.ext.napoleon")
from sphinx.util.docutils import docutils_namespace  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "book" / "_ext"))
from kincal_api import own_members, public_modules  # noqa: E402

nodes = pytest.importorskip("docutils.nodes")
rst = pytest.importorskip("docutils.parsers.rst")

SPHINX_ROLES = ("func", "class", "mod", "meth", "attr", "data", "obj", "exc", "ref", "doc", "eq", "term", "py:func")
SPHINX_DIRECTIVES = ("attribute", "method", "seealso", "versionadded", "versionchanged", "deprecated", "todo")


class _Content(rst.Directive):
    """A Sphinx directive napoleon writes (``.. attribute::``...): its body is parsed, its options kept."""

    has_content, optional_arguments, final_argument_whitespace = True, 1, True
    option_spec = {"type": rst.directives.unchanged, "noindex": rst.directives.flag}

    def run(self):
        container = nodes.container()
        self.state.nested_parse(self.content, self.content_offset, container)
        return [container]


@pytest.fixture(autouse=True, scope="module")
def sphinx_names():
    """Sphinx's roles and directives, registered for this module's tests only: docutils keeps them in
    process-wide tables, and a Sphinx build later in the same test process warns about (and the book
    tests fail on) a directive registered twice, so the tables are restored afterwards."""
    with docutils_namespace():
        for role in SPHINX_ROLES:
            roles.register_generic_role(role, nodes.literal)
        for directive in SPHINX_DIRECTIVES:
            rst.directives.register_directive(directive, _Content)
        yield


def rendered_problems(docstring: str, what: str, name: str) -> list[str]:
    """reST warnings and errors of ``docstring`` once napoleon has converted it."""
    config = napoleon.Config(napoleon_numpy_docstring=True, napoleon_google_docstring=False)
    text = str(napoleon.NumpyDocstring(inspect.cleandoc(docstring), config, what=what, name=name))
    stream = io.StringIO()
    docutils_core.publish_doctree(text, settings_overrides={"report_level": 2, "halt_level": 5,
                                                            "warning_stream": stream})
    # "Unknown target name" is a reference to resolve (``name_`` of a parameter such as ``reduction_``,
    # which Sphinx's field lists do not take for one), not a structure error.
    return [line for line in stream.getvalue().splitlines()
            if ("WARNING" in line or "ERROR" in line) and "Unknown target name" not in line]


def documented_objects():
    for module_name in public_modules("kincal"):
        module = importlib.import_module(module_name)
        yield module_name, "module", module
        for member in own_members(module_name):
            obj = getattr(module, member)
            yield f"{module_name}.{member}", "class" if inspect.isclass(obj) else "function", obj
            if inspect.isclass(obj):
                for attr, value in vars(obj).items():
                    if not attr.startswith("_") and (inspect.isfunction(value) or isinstance(value, property)):
                        yield f"{module_name}.{member}.{attr}", "method", value


def test_every_public_docstring_renders_without_a_warning():
    problems = []
    for name, what, obj in documented_objects():
        doc = obj.__doc__ if not isinstance(obj, property) else obj.fget.__doc__
        if doc:
            problems += [f"{name}: {message}" for message in rendered_problems(doc, what, name)]
    assert not problems, "\n".join(problems)


def test_the_render_check_sees_a_broken_list():
    broken = "Summary.\n\n``a``   one;\n``b``  two\n         continued;\n"
    assert rendered_problems(broken, "module", "m")
