"""Course exercises with automatic checks.

Students write functions in the notebooks of the top-level ``exercises/``
folder; the checkers here call them on seeded inputs and compare with a
reference, with messages that say what was expected, what came back and where
they differ (:mod:`kincal.exercises.checking`).

* :mod:`~kincal.exercises.dh` — chapter 1: DH link transforms, Jacobian columns;
* :mod:`~kincal.exercises.kalman` — chapter 2: gain, Joseph update, EKF update, UKF weights;
* :mod:`~kincal.exercises.particles` — chapter 3: systematic resampling, ESS, tempering;
* :mod:`~kincal.exercises.experiments` — chapter 4: Δe statistics, noise-floor ratio;
* :mod:`~kincal.exercises.solutions` — reference solutions;
* :mod:`~kincal.exercises.notebook` — running the checks of a student notebook
  (``kincal exercises check FILE``).
"""

from kincal.exercises.checking import Case, CheckResult, ExerciseFailure, Mistake, check
from kincal.exercises.registry import EXERCISES, NOTEBOOKS, Exercise, exercises_for
# Importing the chapter modules registers their exercises, in book order.
from kincal.exercises import dh  # noqa: E402,F401
from kincal.exercises import kalman  # noqa: E402,F401
from kincal.exercises import particles  # noqa: E402,F401
from kincal.exercises import experiments  # noqa: E402,F401

__all__ = ["Case", "CheckResult", "EXERCISES", "Exercise", "ExerciseFailure", "Mistake", "NOTEBOOKS", "check",
           "exercises_for"]
