"""The list of course exercises: which function each asks for, in which notebook, checked how.

Every chapter module registers its checkers with :func:`exercise`; the command
line (``kincal exercises``), the tests and the teachers' page read
:data:`EXERCISES`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Callable

__all__ = ["BOOK_CHAPTERS", "EXERCISES", "NOTEBOOKS", "Exercise", "exercise", "exercises_for"]

#: Student notebook of each chapter, in the top-level ``exercises/`` folder.
NOTEBOOKS = {
    1: "01_dh_exercises.ipynb",
    2: "02_kalman_exercises.ipynb",
    3: "03_particle_exercises.ipynb",
    4: "04_experiments_exercises.ipynb",
    5: "05_identifiability_exercises.ipynb",
    6: "06_monte_carlo_exercises.ipynb",
    7: "07_real_arm_exercises.ipynb",
    8: "08_shop_floor_exercises.ipynb",
}

#: Book chapters (``book/_toc.yml`` entries) each exercise chapter goes with; 3 and 7 serve two.
BOOK_CHAPTERS = {
    1: ("notebooks/01_dh_modelling",),
    2: ("notebooks/02_kalman_filters",),
    3: ("notebooks/03_particle_filters", "smc_sampler"),
    4: ("rs10n_experiments", "notebooks/04_rs10n_campaign", "notebooks/04_rs10n_experiments"),
    5: ("notebooks/05_identifiability",),
    6: ("notebooks/06_monte_carlo",),
    7: ("own_arm", "notebooks/07_ur10_real_arm"),
    8: ("notebooks/08_shop_floor",),
}


@dataclass(frozen=True)
class Exercise:
    """One exercise.

    Attributes
    ----------
    label : str
        Label of the ``{exercise}`` block in the book (``ex-dh-craig-link``).
    chapter : int
        Companion chapter (1 DH, 2 Kalman, 3 particles, 4 experiments, 5 identifiability,
        6 Monte Carlo, 7 calibrating a real arm, 8 the shop floor).
    function : str
        Name of the function the student writes — the contract.
    title : str
        Short title.
    checker : callable ``(student_function, *, seed=0) -> CheckResult``
    """

    label: str
    chapter: int
    function: str
    title: str
    checker: Callable

    @property
    def notebook(self) -> str:
        return NOTEBOOKS[self.chapter]

    @property
    def checker_name(self) -> str:
        return self.checker.__name__

    @property
    def solution(self) -> Callable:
        """The reference solution: the function ``function`` of the checker's chapter module."""
        return getattr(sys.modules[self.checker.__module__], self.function)


#: Exercises by function name, in chapter order.
EXERCISES: dict[str, Exercise] = {}


def exercise(label: str, chapter: int, function: str, title: str):
    """Decorator registering a checker ``check_<function>`` as an exercise."""

    def register(checker: Callable) -> Callable:
        if function in EXERCISES:
            raise ValueError(f"exercise function {function!r} registered twice")
        if checker.__name__ != f"check_{function}":
            raise ValueError(f"checker for {function!r} must be named check_{function}, got {checker.__name__}")
        EXERCISES[function] = Exercise(label, chapter, function, title, checker)
        return checker

    return register


def exercises_for(chapter: int) -> list[Exercise]:
    """The exercises of one chapter, in registration (book) order."""
    return [e for e in EXERCISES.values() if e.chapter == chapter]
