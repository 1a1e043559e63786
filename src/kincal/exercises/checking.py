"""Checking a student's function against a reference, with messages a student can act on.

The function name is the contract (as in Tedrake's manipulation exercises): a checker calls the
student's function on seeded inputs and the reference on the same inputs, compares with
tolerances, and says *what was expected, what came back and where they differ*. It recognises the
stub (``NotImplementedError``), exceptions, ``None`` (a forgotten ``return``), wrong types and
shapes (a transpose), NaN, values off by a constant factor (sign, degrees, mm/m, 2), inputs
modified in place, random functions, and each exercise's known mistakes (:class:`Mistake`).
:func:`check` returns a :class:`CheckResult`, a short report in a notebook.
"""

from __future__ import annotations

import copy
import html
import inspect
import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from kincal.exercises.analysis import explicit_inverses_of

__all__ = ["Case", "CheckResult", "Diff", "ExerciseFailure", "Mistake", "check", "compare", "describe_value",
           "random_configurations", "random_spd"]

#: Constant factors recognised as unit or bookkeeping mistakes: ``(factor, what it suggests, short name)``.
FACTOR_HINTS = (
    (-1.0, "the sign is flipped everywhere (a sign error: check the order of a subtraction or a cross product)",
     "sign flipped"),
    (180.0 / math.pi, "it is 180/π ≈ 57.3 times the expected one: degrees where radians are expected",
     "degrees where radians are expected (x 57.3)"),
    (math.pi / 180.0, "it is π/180 ≈ 1/57.3 of the expected one: radians converted to degrees twice, "
                      "or a derivative per degree instead of per radian",
     "radians converted twice, or per degree (x 1/57.3)"),
    (1000.0, "it is 1000 times the expected one: a unit mix-up (m vs mm, or mm vs µm)", "unit mix-up (x 1000)"),
    (1e-3, "it is 1/1000 of the expected one: a unit mix-up (mm vs m)", "unit mix-up (x 1/1000)"),
    (2.0, "it is exactly twice the expected one: a factor 2 too many", "a factor 2 too many"),
    (0.5, "it is exactly half the expected one: a factor 2 missing", "a factor 2 missing"),
)

#: Short diagnosis of each kind of failure (see :attr:`CheckResult.diagnosis`).
KIND_NAMES = {
    "passed": "passed",
    "not-implemented": "not implemented yet",
    "exception": "raised an exception",
    "none": "returned None (missing return?)",
    "type": "wrong type",
    "shape": "wrong shape",
    "transpose": "looks transposed",
    "nan": "non-finite values (NaN or inf)",
    "value": "wrong values",
    "factor": "off by a constant factor",
    "mistake": "a known mistake",
    "mutation": "modified an input in place",
    "style": "formed an explicit inverse",
    "random": "not deterministic",
    "reference": "imports the reference solutions",
    "missing": "function missing",
    "memory": "out of memory",
    "timeout": "time limit exceeded",
    "crash": "crashed",
    "unreadable": "unreadable notebook",
}


class ExerciseFailure(AssertionError):
    """Raised by :meth:`CheckResult.assert_passes` when a check fails."""


@dataclass(frozen=True)
class Case:
    """One set of inputs for the function under test.

    Attributes
    ----------
    args : tuple
        Positional arguments.
    kwargs : dict
        Keyword arguments.
    label : str
        Short description shown in messages ("random link, seed 3").
    expected : object, optional
        Known correct output; when given, the reference is not called.
    """

    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    label: str = ""
    expected: Any = None

    def call(self, function):
        """Call ``function`` on deep copies of the inputs (so mutations are detectable)."""
        return function(*copy.deepcopy(self.args), **copy.deepcopy(self.kwargs))

    def signature(self, name: str, parameter_names: Sequence[str] | None = None) -> str:
        """``name(arg=…, …)`` with the inputs in short form, for messages."""
        names = [*(parameter_names or ()), *[""] * len(self.args)]  # an argument past the names has none
        parts = [(f"{key}=" if key else "") + describe_value(value, short=True) for key, value in zip(names, self.args)]
        parts += [f"{key}={describe_value(value, short=True)}" for key, value in self.kwargs.items()]
        return f"{name}({', '.join(parts)})"


@dataclass(frozen=True)
class Mistake:
    """A known wrong answer: if the student's output matches ``function``'s (same arguments), say ``message``.

    ``name`` is a short label for grade sheets, by default the first sentence of ``message``.
    """

    function: Callable
    message: str
    name: str = ""


@dataclass
class CheckResult:
    """Outcome of :func:`check`; prints as a report in a notebook.

    Attributes
    ----------
    name : str
        Name of the function checked.
    passed : bool
    n_passed, n_cases : int
        Cases passed before the first failure, and cases in all.
    message : str
        Empty when passed; otherwise what went wrong, student-friendly.
    kind : str
        A key of :data:`KIND_NAMES`.
    case : Case or None
        The failing case: ``your_function(*result.case.args, **result.case.kwargs)`` reproduces it.
    expected, got : object
        The reference output and the student's output on the failing case.
    detail : str
        Short specifics of the diagnosis (the mistake's name, the factor, the exception type).
    """

    name: str
    passed: bool
    n_passed: int
    n_cases: int
    message: str = ""
    kind: str = "passed"
    case: Case | None = None
    expected: Any = None
    got: Any = None
    detail: str = ""

    @property
    def diagnosis(self) -> str:
        """One short line for a grade sheet (``"mistake: standard DH instead of modified"``), equal for equal mistakes."""
        text = KIND_NAMES.get(self.kind, self.kind)
        if self.kind == "mistake" and self.detail:
            return f"mistake: {self.detail}"
        return f"{text}: {self.detail}" if self.detail else text

    def __bool__(self) -> bool:
        return self.passed

    def headline(self) -> str:
        if self.passed:
            return f"✓ {self.name}: all {self.n_cases} test cases pass."
        if self.kind == "not-implemented":
            return f"✗ {self.name}: not implemented yet."
        return f"✗ {self.name}: failed test case {self.n_passed + 1} of {self.n_cases}."

    def __str__(self) -> str:
        return self.headline() + ("" if self.passed else "\n" + self.message)

    __repr__ = __str__

    def _repr_html_(self) -> str:
        colour = "#1a7f37" if self.passed else "#b42318"
        body = "" if self.passed else f"<pre style='white-space: pre-wrap; margin: 0.3em 0 0 0'>{html.escape(self.message)}</pre>"
        return (f"<div style='border-left: 4px solid {colour}; padding: 0.3em 0.8em'>"
                f"<strong style='color: {colour}'>{html.escape(self.headline())}</strong>{body}</div>")

    def assert_passes(self) -> "CheckResult":
        """Raise :class:`ExerciseFailure` with the report unless the check passed."""
        if not self.passed:
            raise ExerciseFailure(str(self))
        return self


# --------------------------------------------------------------------------- test inputs


def random_configurations(robot, rng, m: int, scale: float = 1.0) -> np.ndarray:
    """``m`` joint configurations uniform within ``scale`` times the joint limits of ``robot``.

    Returns
    -------
    q : ndarray, shape (m, n_joints)
        Joint values [rad, mm].
    """
    low, high = robot.joint_limits.T
    return rng.uniform(scale * low, scale * high, size=(m, robot.n_joints))


def random_spd(rng, n: int, scale: float = 1.0) -> np.ndarray:
    """A random symmetric positive-definite matrix, shape (n, n), condition number of order 10, times ``scale``."""
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.5 * np.eye(n))


# --------------------------------------------------------------------------- formatting


def describe_value(value, *, short: bool = False) -> str:
    """A compact text form of a value: numbers to 6 significant digits, arrays summarised."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    if isinstance(value, np.ndarray):
        if short and value.size > 6:
            return f"array(shape={value.shape}, dtype={value.dtype})"
        with np.printoptions(precision=6, suppress=False, threshold=30, edgeitems=3, linewidth=100):
            return np.array2string(value, separator=", ")
    if isinstance(value, tuple) and not short:
        return "(" + ", ".join(describe_value(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    if isinstance(value, dict) and not short:
        return "{" + ", ".join(f"{k!r}: {describe_value(v)}" for k, v in value.items()) + "}"
    text = repr(value)
    return text if len(text) <= 80 or not short else text[:77] + "..."


def _index(idx) -> str:
    return "[" + ", ".join(str(int(i)) for i in idx) + "]" if len(idx) else "(scalar)"


# --------------------------------------------------------------------------- comparison


@dataclass
class Diff:
    """A difference :func:`compare` found: its kind, the message for the student, a short name."""

    kind: str
    message: str
    short: str = ""


def _as_array(value, what: str):
    """``np.asarray(value)`` or a :class:`Diff` explaining why it is not numeric."""
    if value is None:
        return Diff("none", f"{what} is None. Did you forget a `return` statement?")
    if type(value).__name__ == "Unsupported" and hasattr(value, "type_name"):  # kincal.exercises.sandbox
        return Diff("type", f"{what} is a {value.type_name} object; the grader receives numbers, numpy arrays of "
                            "numbers, tuples, lists and dicts of them: return one of those.")
    if isinstance(value, (str, bytes, dict, set)):
        return Diff("type", f"{what} is a {type(value).__name__} ({describe_value(value, short=True)}); "
                            "expected numbers (a float or a numpy array).")
    try:
        arr = np.asarray(value)
    except Exception:  # ragged lists and the like
        return Diff("type", f"{what} could not be turned into a numpy array: {describe_value(value, short=True)}.")
    if arr.dtype.kind not in "biuf":
        return Diff("type", f"{what} has dtype {arr.dtype} ({type(value).__name__}); expected numbers. "
                            "Return a numpy array of floats (or of integers for indexes).")
    return arr


def _factor_of(got: np.ndarray, expected: np.ndarray, rtol: float, atol: float):
    """The constant c with got ≈ c · expected (tolerances scaled), or None."""
    e2 = float(np.sum(expected * expected))
    if e2 == 0.0 or not np.all(np.isfinite(got)):
        return None
    c = float(np.sum(got * expected)) / e2
    return c if np.allclose(got, c * expected, rtol=max(rtol, 1e-6), atol=atol * max(1.0, abs(c))) else None


def _compare_layout(arr, exp, rtol, atol, what):
    """Integer indexes where integers are expected, and the shape (a transpose recognised)."""
    if exp.dtype.kind in "iu" and arr.dtype.kind not in "iu":
        return Diff("type", f"{what} has dtype {arr.dtype}, but integer indexes are expected "
                            f"(numpy cannot index with floats). Convert with `.astype(int)` if the values are right.")
    if arr.shape == exp.shape:
        return None
    if exp.ndim == 0:
        return Diff("shape", f"{what} should be a single number, but it has shape {arr.shape}. "
                             "Use float(...) or .item() to return a scalar.")
    msg = f"{what} has shape {arr.shape}, but shape {exp.shape} is expected."
    if arr.ndim == 2 and arr.shape == exp.shape[::-1] and np.allclose(arr.T, exp, rtol=rtol, atol=atol):
        return Diff("transpose", msg + " It equals the transpose of the expected result: "
                                       "return its transpose (.T), or check the order of your indexes.")
    if arr.size == exp.size:
        msg += f" It has the right number of entries ({exp.size}); check how you build or reshape it."
    return Diff("shape", msg)


def _compare_booleans(arr, exp, what):
    if exp.ndim == 0:  # np.argwhere of a 0-d array has no entries even where it is True
        return None if bool(arr) == bool(exp) else Diff("value", f"{what} is {bool(arr)!r}, but {bool(exp)!r} is expected.")
    bad = np.argwhere(arr != exp)
    if bad.size:
        i = tuple(bad[0])
        return Diff("value", f"{what} differs at index {_index(i)}: expected {exp[i]!r}, got {arr[i]!r}.")
    return None


def _factor_hint(arr, expf, excess, rtol, atol, what, where):
    """A :class:`Diff` when the whole result, or the entries that are off, are off by a known factor; and c."""
    # A constant factor means something only across several non-zero entries: any two numbers have a ratio.
    c = _factor_of(arr, expf, rtol, atol) if arr.ndim else None
    off = excess > 0
    n_bad = int(np.sum(off))
    if c is not None:
        for factor, hint, short in FACTOR_HINTS:
            if math.isclose(c, factor, rel_tol=1e-4):
                return Diff("factor", f"{what} is off: {hint}. {where}.", short), c
    elif arr.ndim and n_bad < arr.size and np.all(expf[off] != 0):
        # Only some entries are off: are they all off by the same factor (e.g. the lengths in m, not mm)?
        for factor, hint, short in FACTOR_HINTS:
            if np.allclose(arr[off] / expf[off], factor, rtol=1e-4):
                indexes = ", ".join(_index(i) for i in np.argwhere(off)[:6]) + (" …" if n_bad > 6 else "")
                return Diff("factor", f"{what} is off in {n_bad} of {arr.size} entries ({indexes}), and in those "
                                      f"{hint}. {where}.", short + " in some entries"), c
    return None, c


def _compare_numbers(arr, expf, rtol, atol, what):
    bad_finite = ~np.isfinite(arr) & np.isfinite(expf)
    if bad_finite.any():
        i = tuple(np.argwhere(bad_finite)[0])
        n = int(bad_finite.sum())
        return Diff("nan", f"{what} contains {arr[i]} at index {_index(i)} ({n} non-finite "
                           f"entr{'y' if n == 1 else 'ies'} in all), where {describe_value(expf[i])} "
                           "is expected. Look for a division by zero, the log of zero, or exp of a large number "
                           "(overflow): subtract the largest value before exponentiating.")
    if np.allclose(arr, expf, rtol=rtol, atol=atol, equal_nan=True):
        return None
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1] and np.allclose(arr.T, expf, rtol=rtol, atol=atol):
        return Diff("transpose", f"{what} is the transpose of the expected result. "
                                 "Swap rows and columns (.T), or check the order of your indexes.")
    excess = np.abs(arr - expf) - (atol + rtol * np.abs(expf))
    if arr.ndim:
        worst = tuple(np.unravel_index(int(np.nanargmax(excess)), arr.shape))
        where = (f"The largest difference is {abs(arr[worst] - expf[worst]):.6g} at index {_index(worst)}: "
                 f"expected {describe_value(expf[worst])}, got {describe_value(arr[worst])}")
        count = f" ({int(np.sum(excess > 0))} of {arr.size} entries are off)"
    else:
        where = (f"Expected {describe_value(float(expf))}, got {describe_value(float(arr))}"
                 f" (difference {abs(float(arr) - float(expf)):.6g})")
        count = ""
    diff, c = _factor_hint(arr, expf, excess, rtol, atol, what, where)
    if diff is not None:
        return diff
    message = f"{what} does not match. {where}{count}. Tolerance: |got − expected| ≤ {atol:g} + {rtol:g}·|expected|."
    if c is not None and abs(c) > 0:
        message += f" Your result is {c:.6g} times the expected one everywhere: a missing constant factor?"
    return Diff("value", message)


def compare(got, expected, *, rtol: float = 1e-9, atol: float = 1e-12, what: str = "Your result",
            output_names: Sequence[str] | None = None) -> Diff | None:
    """Compare one output with the expected one; ``None`` if they agree, else a :class:`Diff`.

    Handles numbers and arrays, and recursively tuples (an output per entry) and dicts (an output per key).
    """
    if isinstance(expected, dict):
        if not isinstance(got, dict):
            return Diff("type", f"{what} should be a dict with keys {sorted(expected)}; got "
                                f"{type(got).__name__}: {describe_value(got, short=True)}.")
        missing = [k for k in expected if k not in got]
        if missing:
            return Diff("type", f"{what} is missing the key(s) {missing} (expected keys: {list(expected)}).")
        return next((d for key, value in expected.items()
                     if (d := compare(got[key], value, rtol=rtol, atol=atol, what=f"{what}[{key!r}]"))), None)
    if isinstance(expected, tuple):
        if not isinstance(got, (tuple, list)) or len(got) != len(expected):
            n = f"{len(got)} value(s)" if isinstance(got, (tuple, list)) else "one value"
            return Diff("type", f"{what} should be a tuple of {len(expected)} values, got {n} ({type(got).__name__}).")
        names = output_names or getattr(expected, "_fields", None)
        return next((d for k, (g, e) in enumerate(zip(got, expected))
                     if (d := compare(g, e, rtol=rtol, atol=atol, what=f"{what}, output {k + 1} of {len(expected)}"
                                      + (f" ({names[k]})" if names else "")))), None)
    exp = np.asarray(expected)
    arr = _as_array(got, what)
    if isinstance(arr, Diff):
        return arr
    layout = _compare_layout(arr, exp, rtol, atol, what)
    if layout is not None:
        return layout
    if exp.dtype.kind == "b" or arr.dtype.kind == "b":
        return _compare_booleans(arr, exp, what)
    return _compare_numbers(arr.astype(float), exp.astype(float), rtol, atol, what)


# --------------------------------------------------------------------------- the checker


def _first_sentence(text: str, limit: int = 100) -> str:
    """The first sentence of a message, at most ``limit`` characters."""
    sentence = re.split(r"(?<=[.:;])\s", text.strip(), maxsplit=1)[0].rstrip(".:;")
    return sentence if len(sentence) <= limit else sentence[: limit - 1].rstrip() + "…"


def _parameter_names(function) -> list[str]:
    try:
        return [p.name for p in inspect.signature(function).parameters.values()]
    except (TypeError, ValueError):
        return []


def _same(a, b) -> bool:
    """Exact equality of inputs before and after a call (arrays, tuples, dicts, numbers)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and np.array_equal(a, b, equal_nan=True))
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    try:
        return bool(a == b) or (a != a and b != b)
    except Exception:
        return True


def _is_random(function, case: Case, got) -> bool:
    """Two more calls on the same inputs disagree with ``got`` (a random function, or one that keeps state).

    Two, because a random function rarely repeats itself three times (a coarse output — the quantile
    of a few medians — can repeat once by chance). A call that raises does not count.
    """
    if compare(got, got, rtol=1e-12, atol=0.0) is not None:  # NaN-like outputs equal nothing, not even themselves
        return False
    for _ in range(2):
        try:
            again = case.call(function)
        except Exception:
            continue
        if compare(again, got, rtol=1e-12, atol=0.0) is not None:
            return True
    return False


def _randomness_failure(diff: Diff, parameter_names) -> tuple[str, str]:
    """``(message, detail)`` for a function that is not deterministic."""
    seeded = [p for p in parameter_names if p in ("seed", "rng", "u", "random_state")]
    if seeded:
        return (f"Your function is random but ignores `{seeded[0]}`: two calls with the same inputs "
                f"(`{seeded[0]}` included) returned different results. Draw every random number "
                f"from `{seeded[0]}` (np.random.default_rng(seed)), never from np.random.* or an "
                "unseeded generator.\n(" + diff.message + ")", f"random but ignores `{seeded[0]}`")
    return ("Your function returned different results on two calls with the same inputs: it must not draw "
            "random numbers (or keep state between calls).\n(" + diff.message + ")", "not deterministic")


def _inverse_failure(student_function) -> tuple[str, str] | None:
    """``(message, detail)`` if the student's code forms an explicit inverse."""
    found = getattr(student_function, "explicit_inverses", None)  # the grader's, from the notebook's code
    if found is None:
        found = explicit_inverses_of(student_function) or []
    if not found:
        return None
    return ("Your code forms an explicit matrix inverse (" + "; ".join(found[:3]) + "). Solve the linear system "
            "instead: np.linalg.solve(S, B) or scipy.linalg.cho_solve(cho_factor(S), B) — faster, and accurate "
            "when S is ill-conditioned.", _first_sentence(found[0].split(": ", 1)[-1], 40))


def check(
    student_function: Callable,
    reference: Callable | None,
    cases: Sequence[Case],
    *,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    name: str | None = None,
    mistakes: Sequence[Mistake] = (),
    forbid_inverse: bool = False,
    validate: Callable[[Any, Case], str | None] | None = None,
    hints: dict[str, str] | None = None,
    parameter_names: Sequence[str] | None = None,
    output_names: Sequence[str] | None = None,
    accept: Callable[[Any, Any, Case], tuple | None] | None = None,
) -> CheckResult:
    """Call ``student_function`` on every case and compare it with ``reference``.

    Parameters
    ----------
    student_function : callable
        The student's implementation.
    reference : callable or None
        Correct implementation with the same signature; may be None when
        every case carries its ``expected`` output.
    cases : sequence of Case
        Seeded inputs (build them with ``np.random.default_rng(seed)``).
    rtol, atol : float
        Tolerances of the comparison, as in :func:`numpy.allclose`.
    name : str, optional
        Function name shown in messages (default: the reference's name).
    mistakes : sequence of Mistake
        Known wrong answers to recognise (checked after a mismatch).
    forbid_inverse : bool
        Fail if the student's source calls ``inv``/``pinv`` or raises to the
        power −1 (the course asks for a solve or a Cholesky factorisation).
    validate : callable ``(output, case) -> str | None``, optional
        Extra requirement on a matching output (e.g. symmetry); returns a
        failure message or None.
    hints : dict, optional
        Extra advice appended to a failure of the given kind
        (``{"shape": "A homogeneous transform is 4x4 …"}``).
    parameter_names : sequence of str, optional
        Argument names shown in messages (default: the reference's, else the
        student's).
    output_names : sequence of str, optional
        Names of the outputs when the function returns a tuple ("Wm", "Wc").
    accept : callable ``(output, expected, case) -> None | (kind, message, detail)``, optional
        Replaces the comparison with the expected output, for exercises with
        more than one right answer (a null vector of either sign, any valid
        identifiable set): returns None for an acceptable output, else the
        failure.  Known mistakes are still recognised first.

    Returns
    -------
    CheckResult
    """
    if not callable(student_function):
        return CheckResult(name or "function", False, 0, len(cases), kind="type",
                           message=f"The checker needs your function itself, got {type(student_function).__name__}: "
                                   f"{describe_value(student_function, short=True)}. Pass the function name without "
                                   "calling it, e.g. check_x(x), not check_x(x()).")
    name = name or getattr(reference, "__name__", None) or getattr(student_function, "__name__", "function")
    hints = hints or {}
    if parameter_names is None:
        parameter_names = _parameter_names(reference if reference is not None else student_function)

    def fail(k, kind, message, case=None, expected=None, got=None, detail=""):
        if kind in hints:
            message += "\nHint: " + hints[kind]
        if case is not None and kind != "not-implemented":
            own = getattr(student_function, "__name__", name)
            message = (f"Test case {k + 1} ({case.label or 'seeded input'}): {case.signature(name, parameter_names)}\n"
                       f"{message}\nTo reproduce: {name if own == '<lambda>' else own}(*result.case.args, "
                       "**result.case.kwargs) where `result` is what this checker returned.")
        return CheckResult(name, False, k, len(cases), message=message, kind=kind, case=case, expected=expected,
                           got=got, detail=detail)

    inverse = _inverse_failure(student_function) if forbid_inverse else None
    if inverse:
        return fail(0, "style", inverse[0], detail=inverse[1])
    for k, case in enumerate(cases):
        expected = case.expected if case.expected is not None else case.call(reference)
        args, kwargs = copy.deepcopy(case.args), copy.deepcopy(case.kwargs)
        try:
            got = student_function(*args, **kwargs)
        except NotImplementedError:
            return fail(k, "not-implemented", f"`{name}` still raises NotImplementedError: it is the stub. Replace "
                        "the `raise NotImplementedError(...)` line with your implementation, run that cell, then run "
                        "this check again.", case)
        except Exception as exc:  # the student's bug, reported with the inputs that caused it
            return fail(k, "memory" if isinstance(exc, MemoryError) else "exception",
                        f"Your function raised {type(exc).__name__}: {exc}", case, detail=type(exc).__name__)
        if not (_same(args, case.args) and _same(kwargs, case.kwargs)):
            return fail(k, "mutation", "Your function modified one of its input arrays in place. Work on a copy "
                                       "(x = x.copy()) or build new arrays (x = x + ..., not x += ...).",
                        case, expected, got)
        if accept is not None:
            problem = accept(got, expected, case)
            diff = None if problem is None else Diff(*problem)
        else:
            diff = compare(got, expected, rtol=rtol, atol=atol, output_names=output_names)
        if diff is not None:
            if _is_random(student_function, case, got):
                message, detail = _randomness_failure(diff, parameter_names)
                return fail(k, "random", message, case, expected, got, detail=detail)
            for mistake in mistakes:
                try:
                    wrong = case.call(mistake.function)
                except Exception:
                    continue
                if compare(got, wrong, rtol=max(rtol, 1e-9), atol=atol, output_names=output_names) is None:
                    return fail(k, "mistake", mistake.message + "\n(" + diff.message + ")", case, expected, got,
                                detail=mistake.name or _first_sentence(mistake.message))
            return fail(k, diff.kind, diff.message, case, expected, got, detail=diff.short)
        problem = validate(got, case) if validate is not None else None
        if problem:
            return fail(k, "value", problem, case, expected, got)
    return CheckResult(name, True, len(cases), len(cases))
