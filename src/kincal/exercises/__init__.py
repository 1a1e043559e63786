"""Course exercises with automatic checks.

Students write functions in the notebooks of the top-level ``exercises/``
folder; the checkers here call them on seeded inputs and compare with a
reference, with messages that say what was expected, what came back and where
they differ (:mod:`kincal.exercises.checking`).

* :mod:`~kincal.exercises.dh` — chapter 1: DH link transforms, Jacobian columns;
* :mod:`~kincal.exercises.kalman` — chapter 2: gain, Joseph update, EKF update, UKF weights;
* :mod:`~kincal.exercises.particles` — chapter 3: systematic resampling, ESS, tempering, the independent
  Metropolis–Hastings acceptance of the SMC sampler;
* :mod:`~kincal.exercises.experiments` — chapter 4: Δe statistics, noise-floor ratio;
* :mod:`~kincal.exercises.identifiability` — chapter 5: null direction, greedy D-optimal poses;
* :mod:`~kincal.exercises.monte_carlo` — chapter 6: sign test, bootstrap interval;
* :mod:`~kincal.exercises.real_arm` — calibrating a real arm (own arm, UR10): base registration,
  identifiable set, alarms;
* :mod:`~kincal.exercises.shop_floor` — chapter 8 (the shop floor): a damped-least-squares IK step, the
  predicted validation error;
* :mod:`~kincal.exercises.solutions` — reference solutions;
* :mod:`~kincal.exercises.notebook` — running the checks of a student notebook
  (``kincal exercises check FILE``);
* :mod:`~kincal.exercises.grading` — grading a folder of notebooks
  (``kincal exercises grade FOLDER``), with :mod:`~kincal.exercises.submission`
  (the definitions only) and :mod:`~kincal.exercises.sandbox` (the checking process).
"""

from kincal.exercises.checking import Case, CheckResult, ExerciseFailure, Mistake, check
from kincal.exercises.registry import BOOK_CHAPTERS, EXERCISES, NOTEBOOKS, Exercise, exercises_for
# Importing the chapter modules registers their exercises, in book order.
from kincal.exercises import dh  # noqa: E402,F401
from kincal.exercises import kalman  # noqa: E402,F401
from kincal.exercises import particles  # noqa: E402,F401
from kincal.exercises import experiments  # noqa: E402,F401
from kincal.exercises import identifiability  # noqa: E402,F401
from kincal.exercises import monte_carlo  # noqa: E402,F401
from kincal.exercises import real_arm  # noqa: E402,F401
from kincal.exercises import shop_floor  # noqa: E402,F401

__all__ = ["BOOK_CHAPTERS", "Case", "CheckResult", "EXERCISES", "Exercise", "ExerciseFailure", "Mistake", "NOTEBOOKS", "check",
           "exercises_for"]
