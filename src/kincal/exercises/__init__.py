"""Course exercises with automatic checks.

Students write functions in the notebooks of the top-level ``exercises/`` folder. Each chapter
module holds the chapter's reference solutions (written the way a student would, shown in the
book's solution dropdowns, each runnable alone: one that needs another module imports it inside)
and their checkers, which call a student's function on seeded inputs and say what was expected,
what came back and where they differ (:mod:`~kincal.exercises.checking`):

* :mod:`~kincal.exercises.dh` — chapter 1: DH link transforms, Jacobian columns;
* :mod:`~kincal.exercises.kalman` — chapter 2: gain, Joseph update, EKF update, UKF weights;
* :mod:`~kincal.exercises.particles` — chapter 3: systematic resampling, ESS, tempering, the
  independent Metropolis–Hastings acceptance of the SMC sampler;
* :mod:`~kincal.exercises.experiments` — chapter 4: Δe statistics, noise-floor ratio;
* :mod:`~kincal.exercises.identifiability` — chapter 5: null direction, greedy D-optimal poses;
* :mod:`~kincal.exercises.monte_carlo` — chapter 6: sign test, bootstrap interval;
* :mod:`~kincal.exercises.real_arm` — calibrating a real arm: base registration, identifiable set, alarms;
* :mod:`~kincal.exercises.shop_floor` — chapter 8: a damped-least-squares IK step, the predicted
  validation error, the corrected target.

:mod:`~kincal.exercises.notebook` runs the checks of a student notebook (``kincal exercises check
FILE``); :mod:`~kincal.exercises.grading` grades a folder of notebooks (``kincal exercises grade
FOLDER``) through :mod:`~kincal.exercises.grader` (one submission, its definitions from
:mod:`~kincal.exercises.submission` run in the student process of :mod:`~kincal.exercises.sandbox`).
Units: mm and rad.
"""

import importlib

#: Chapter modules; importing them registers their exercises, in book order.
_CHAPTERS = ("dh", "kalman", "particles", "experiments", "identifiability", "monte_carlo", "real_arm", "shop_floor")
_FROM_CHECKING = ("Case", "CheckResult", "ExerciseFailure", "Mistake", "check")
_FROM_REGISTRY = ("BOOK_CHAPTERS", "EXERCISES", "NOTEBOOKS", "Exercise", "exercises_for")

__all__ = ["BOOK_CHAPTERS", "Case", "CheckResult", "EXERCISES", "Exercise", "ExerciseFailure", "Mistake", "NOTEBOOKS", "check",
           "exercises_for"]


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
