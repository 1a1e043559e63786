"""Gluing a dict of computed values into a book page (``myst_nb.glue``), as the chapters' prose reads them."""

from __future__ import annotations

from kincal.exercises import EXERCISES  # importing the package registers every exercise

__all__ = ["book_substitutions", "glue_values"]


def glue_values(values: dict) -> None:
    """Glue every entry of ``values``: text as Markdown (for ``{glue:md}``), numbers as numbers.

    Parameters
    ----------
    values : dict of str to object
        ``str`` values are glued as :class:`IPython.display.Markdown`; ``bool``,
        ``int``, ``float`` and ``None`` as they are (for ``{glue:text}``); anything
        else (lists, arrays) is skipped: the page cannot show it inline.
    """
    from IPython.display import Markdown
    from myst_nb import glue

    for key, value in values.items():
        if isinstance(value, str):
            glue(key, Markdown(value), display=False)
        elif isinstance(value, (bool, int, float)) or value is None:
            glue(key, value, display=False)


def book_substitutions() -> dict:
    """Numbers the book's Markdown pages state, computed (``{{ name }}`` in a page, MyST substitutions).

    The pipeline writes them into the built book's ``_config.yml`` (``parse.myst_substitutions``):
    a count such as the number of exercises is never typed in the prose.

    Returns
    -------
    dict of str to str
        ``n_exercises`` (registered in :mod:`kincal.exercises`), ``n_exercise_chapters``,
        ``min_exercises_per_chapter`` and, for every exercise chapter ``N``,
        ``n_exercises_N`` (its count) and ``exercise_functions_N`` (the functions it asks
        for, as inline code, comma-separated, in registration order).
    """
    by_chapter: dict[int, list[str]] = {}
    for e in EXERCISES.values():
        by_chapter.setdefault(e.chapter, []).append(e.function)
    values = {"n_exercises": str(len(EXERCISES)),
              "n_exercise_chapters": str(len(by_chapter)),
              "min_exercises_per_chapter": str(min(len(f) for f in by_chapter.values()))}
    for chapter, functions in sorted(by_chapter.items()):
        values[f"n_exercises_{chapter}"] = str(len(functions))
        values[f"exercise_functions_{chapter}"] = ", ".join(f"`{name}`" for name in functions)
    return values
