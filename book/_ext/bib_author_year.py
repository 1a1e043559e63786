"""Author-year labels for the bibliography, matching the author-year citations in the text.

sphinxcontrib-bibtex labels the reference list with pybtex's ``alpha`` labels ("Kal60",
"Officequebecoisdllfranccaise22a") even when the text cites author-year.  This registers a pybtex
label style ``authoryear`` — "Kalman 1960", "Julier & Uhlmann 1997", "Jiang et al. 2018", with
a/b/c for the same authors and year — and a formatting style ``authoryear`` (pybtex's ``unsrt``
sorted by author, year and title, as read) that uses it.  A corporate author can give a short form in the
field ``shortauthor`` (e.g. ``{OQLF}``).  Select it with ``bibtex_default_style: authoryear``.
"""

from __future__ import annotations

import codecs
from collections import Counter

from pybtex.plugin import register_plugin
from pybtex.richtext import Text
from pybtex.style.formatting.unsrt import Style as UnsrtStyle
from pybtex.style.labels import BaseLabelStyle
from pybtex.style.sorting.author_year_title import SortingStyle


def _surname(person) -> str:
    parts = person.prelast_names + person.last_names
    return Text(" ".join(parts)).render_as("text").replace("{", "").replace("}", "")


def author_part(entry) -> str:
    """"Kalman", "Julier & Uhlmann", "Jiang et al." (or the ``shortauthor`` field)."""
    if "shortauthor" in entry.fields:
        return entry.fields["shortauthor"]
    people = entry.persons.get("author") or entry.persons.get("editor") or []
    names = [_surname(p) for p in people]
    if not names:
        return entry.fields.get("organization", entry.key)
    if len(names) == 1:
        return names[0]
    if len(names) == 2:
        return f"{names[0]} & {names[1]}"
    return f"{names[0]} et al."


class AuthorYearLabelStyle(BaseLabelStyle):
    def format_labels(self, sorted_entries):
        entries = list(sorted_entries)
        labels = [f"{_latex_to_text(author_part(e))} {e.fields.get('year', 'n.d.')}" for e in entries]
        counts = Counter(labels)
        seen: Counter = Counter()
        for label in labels:
            if counts[label] > 1:
                seen[label] += 1
                yield label + "abcdefghijklmnopqrstuvwxyz"[seen[label] - 1]
            else:
                yield label


def _latex_to_text(text: str) -> str:
    """``Capp\\'e`` → ``Cappé``, braces dropped (latexcodec comes with pybtex)."""
    import latexcodec  # noqa: F401  (registers the "ulatex" codec)

    return codecs.decode(text, "ulatex").replace("{", "").replace("}", "")


class AuthorYearSorting(SortingStyle):
    """pybtex's author-year-title order, on the names as read (no braces, accents decoded)."""

    def sorting_key(self, entry):
        author, year, title = super().sorting_key(entry)
        return (_latex_to_text(author).lower(), year, title)


class AuthorYearStyle(UnsrtStyle):
    default_label_style = "authoryear"
    default_sorting_style = "authoryear"


def setup(app):
    register_plugin("pybtex.style.labels", "authoryear", AuthorYearLabelStyle)
    register_plugin("pybtex.style.sorting", "authoryear", AuthorYearSorting)
    register_plugin("pybtex.style.formatting", "authoryear", AuthorYearStyle)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
