"""The book on one page (Sphinx's ``singlehtml`` builder), which the main job prints as the book's PDF.

MyST-NB registers its collapsed-cell node (``HideCodeCellNode``, the ``hide-cell`` toggles) for the
``html`` builder only; the single-page builder writes the same HTML, so it gets the same visitors.
"""

from __future__ import annotations


def _register(app) -> None:
    from myst_nb.sphinx_ import HideCodeCellNode, depart_HideCellInput, visit_HideCellInput

    app.registry.add_translation_handlers(HideCodeCellNode, singlehtml=(visit_HideCellInput, depart_HideCellInput))


def setup(app):
    app.connect("builder-inited", _register)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
