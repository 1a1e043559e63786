"""The numba kernels' branch-free sincos: within 1 ulp of the true values and of numpy's (skipped without numba)."""

import numpy as np
import pytest

pytest.importorskip("numba")

import numba  # noqa: E402

from kincal.model import _fast_trig  # noqa: E402


@numba.njit
def _fast_only(x, c, s):
    for i in range(x.shape[0]):
        c[i], s[i] = _fast_trig.sincos(x[i])


def _sincos(x):
    c, s = np.empty_like(x), np.empty_like(x)
    _fast_only(x, c, s)
    return c, s


def _max_ulps(values, reference):
    """Largest ‖values − reference‖ in units of the last place of reference rounded to float64."""
    ulp = np.spacing(np.abs(np.asarray(reference, dtype=np.float64))).astype(reference.dtype)
    return float(np.max(np.abs((values.astype(reference.dtype) - reference) / ulp)))


def _cases():
    rng = np.random.default_rng(2026)
    cases = {f"uniform ±{b:g}": rng.uniform(-b, b, 200_000) for b in (np.pi / 4, np.pi, 10.0, 1e3, _fast_trig.BOUND)}
    k = np.arange(-63_600, 63_600, dtype=float)  # every multiple of pi/2 up to the bound, and its neighbours
    multiples = k * (np.pi / 2)
    cases["k pi/2 ± 1 ulp"] = np.concatenate([multiples, np.nextafter(multiples, np.inf),
                                             np.nextafter(multiples, -np.inf)])
    cases["tiny"] = np.concatenate([rng.uniform(-1e-8, 1e-8, 10_000), 2.0 ** -np.arange(20.0, 1075.0),
                                    -(2.0 ** -np.arange(20.0, 1075.0))])
    cases["near the bound"] = np.concatenate([_fast_trig.BOUND - rng.uniform(0, 10, 20_000), [_fast_trig.BOUND],
                                              -_fast_trig.BOUND + rng.uniform(0, 10, 20_000), [-_fast_trig.BOUND]])
    return cases


@pytest.mark.parametrize("name, x", list(_cases().items()), ids=list(_cases()))
def test_sincos_within_one_ulp_of_numpy(name, x):
    c, s = _sincos(x)
    assert _max_ulps(c, np.cos(x)) <= 1.0
    assert _max_ulps(s, np.sin(x)) <= 1.0


@pytest.mark.skipif(np.finfo(np.longdouble).nmant < 60, reason="needs an extended long double as the reference")
@pytest.mark.parametrize("name, x", list(_cases().items()), ids=list(_cases()))
def test_sincos_within_one_ulp_of_the_true_value(name, x):
    """Against the 80-bit sinl/cosl (64-bit mantissa: their own error is ~1/2000 of a float64 ulp)."""
    c, s = _sincos(x)
    extended = x.astype(np.longdouble)
    assert _max_ulps(c, np.cos(extended)) < 1.0  # measured: 0.77 ulp
    assert _max_ulps(s, np.sin(extended)) < 1.0  # measured: 0.78 ulp


def test_sincos_special_values():
    c, s = _sincos(np.array([0.0, -0.0]))
    np.testing.assert_array_equal(c, [1.0, 1.0])
    np.testing.assert_array_equal(s, [0.0, -0.0])
    np.testing.assert_array_equal(np.signbit(s), [False, True])
    c, s = _sincos(np.array([np.nan, np.inf, -np.inf]))
    assert np.isnan(c).all() and np.isnan(s).all()
