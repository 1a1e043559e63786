"""Course exercises with automatic checks.

Students write functions in the notebooks of the top-level ``exercises/`` folder. Each chapter
module (``dh``, ``kalman``, …, ``shop_floor``; its first line names its exercises) holds the
chapter's reference solutions (shown in the book's solution dropdowns, each runnable alone) and
their checkers (:mod:`~kincal.exercises.checking`). :mod:`~kincal.exercises.notebook` runs the checks of a
notebook (``kincal exercises check FILE``); :mod:`~kincal.exercises.grading` grades a folder
(``kincal exercises grade FOLDER``) through :mod:`~kincal.exercises.grader`. Units: mm and rad.
"""

import importlib

#: Chapter modules; importing them registers their exercises, in book order.
_CHAPTERS = ("dh", "kalman", "particles", "experiments", "identifiability", "monte_carlo", "real_arm", "shop_floor")
_FROM_CHECKING = ("Case", "CheckResult", "ExerciseFailure", "Mistake", "check")
_FROM_REGISTRY = ("BOOK_CHAPTERS", "EXERCISES", "NOTEBOOKS", "Exercise", "exercises_for")

__all__ = sorted(_FROM_CHECKING + _FROM_REGISTRY)


def load_exercises():
    """Import every chapter module (registering its exercises); returns the registry :data:`EXERCISES`."""
    for name in _CHAPTERS:
        importlib.import_module(f"kincal.exercises.{name}")
    return importlib.import_module("kincal.exercises.registry").EXERCISES


def __getattr__(name):
    # Lazy, so that the student process of the grader (kincal.exercises.sandbox) loads neither the
    # checkers nor the reference solutions: it imports this package, and nothing else of it.
    if name in _FROM_CHECKING:
        return getattr(importlib.import_module("kincal.exercises.checking"), name)
    if name in _FROM_REGISTRY:
        load_exercises()
        return getattr(importlib.import_module("kincal.exercises.registry"), name)
    raise AttributeError(f"module 'kincal.exercises' has no attribute {name!r}")
