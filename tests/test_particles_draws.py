"""The counter-based normal stream of the bootstrap filter's random walk (``kincal.particles.draws``): bits, kernels, statistics."""

import numpy as np
import pytest
from scipy import stats

from kincal.particles import draws as D

MASK = 2**64 - 1


def _splitmix64_vigna(seed, n):
    """Vigna's splitmix64.c, transcribed with Python integers."""
    out, x = [], seed
    for _ in range(n):
        x = (x + 0x9E3779B97F4A7C15) & MASK
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        out.append(z ^ (z >> 31))
    return out


def test_words_are_splitmix64_bit_for_bit():
    # The published first outputs for seed 1234567.
    assert [int(w) for w in D.splitmix64(1234567, np.arange(3))] == [
        6457827717110365317, 3203168211198807973, 9817491932198370423]
    for seed in (0, 1, 2**63 + 12345, MASK):
        expected = _splitmix64_vigna(seed, 1000)
        assert [int(w) for w in D.splitmix64(seed, np.arange(1000))] == expected
        # Counter-based: any element directly, without the ones before it.
        assert int(D.splitmix64(seed, [999])[0]) == expected[999]


def test_ziggurat_tables_are_marsaglia_tsang_256_layers():
    # numpy's own table (ziggurat_constants.h) starts with ki[0] = 0x000EF33D8025EF6A; ours is built
    # from r and v to double precision: equal to ~1e-14.
    assert abs(int(D._KI[0]) - 0x000EF33D8025EF6A) < 2**52 * 1e-14
    assert D._KI[1] == 0 and np.all(np.diff(D._FI[1:]) < 0) and D._FI[0] == 1.0
    # Every layer above the base has area v: x_i (f(x_{i-1}) − f(x_i)) = v, x_i = wi[i] 2^52.
    x = D._WI[1:] * 2.0**52
    areas = x * (D._FI[:-1] - D._FI[1:])
    np.testing.assert_allclose(areas, D._V, rtol=1e-9)


@pytest.mark.skipif(not D.AVAILABLE, reason="numba not installed")
def test_compiled_kernels_equal_the_numpy_reference():
    """To 1e-14 relative: the same IEEE operations, but the rare wedge and tail tests call the
    C library's exp/log1p in the kernel and numpy's in the reference (a unit in the last place)."""
    key, start, size = 2**64 - 17, 10**9 + 3, 300_000
    reference = D.normals_reference(key, start, size)
    assert np.count_nonzero(np.abs(reference) > D._R) > 10  # the tail branch is exercised
    np.testing.assert_allclose(D.normals(key, start, size), reference, rtol=1e-14, atol=0)
    x = np.random.default_rng(0).standard_normal((size // 30, 30))
    expected = x + np.linspace(0.1, 3.0, 30) * reference.reshape(-1, 30)
    D.add_scaled_normals(x, np.linspace(0.1, 3.0, 30), key, start)
    np.testing.assert_allclose(x, expected, rtol=1e-14, atol=1e-14)


def test_any_block_of_the_stream_is_the_same_numbers():
    whole = D.normals(99, 500, 20_000)
    parts = np.concatenate([D.normals(99, 500, 7_001), D.normals(99, 7_501, 12_998), D.normals(99, 20_499, 1)])
    np.testing.assert_array_equal(whole, parts)
    np.testing.assert_allclose(D.normals_reference(99, 500, 20_000), whole, rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match="exceed the stream"):
        D.normals(1, D.MAX_ELEMENTS - 5, 10)


@pytest.fixture(scope="module")
def sample():
    """4·10⁶ draws of each of three keys (the filter's step: 2.4·10⁵)."""
    return {key: D.normals(key, 0, 4_000_000) for key in (0, 12345, 2**64 - 1)}


def test_moments_are_standard_normal(sample):
    for key, z in sample.items():
        n = z.size
        m, v = z.mean(), z.var()
        assert abs(m) < 5 / np.sqrt(n), (key, m)
        assert abs(v - 1) < 5 * np.sqrt(2 / n), (key, v)
        assert abs(stats.skew(z)) < 5 * np.sqrt(6 / n), key
        assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / n), key


def test_kolmogorov_smirnov_against_the_normal(sample):
    for key, z in sample.items():
        assert stats.kstest(z, "norm").pvalue > 1e-3, key
        assert stats.kstest(z[:50_000], "norm").pvalue > 1e-3, key  # also a small block


def test_histogram_matches_the_normal_density(sample):
    """A chi-square over 362 cells 0.025 wide (±4.5, plus both tails): wedge or layer errors would show."""
    edges = np.concatenate([[-np.inf], np.linspace(-4.5, 4.5, 361), [np.inf]])
    p = np.diff(stats.norm.cdf(edges))
    for key, z in sample.items():
        assert stats.chisquare(np.histogram(z, edges)[0], p * z.size).pvalue > 1e-3, key


def test_tails_have_normal_frequencies(sample):
    """Beyond 2, 3, r (the ziggurat's tail), 4 and 4.5 σ: binomial counts within 5 standard deviations."""
    for key, z in sample.items():
        for c in (2.0, 3.0, D._R, 4.0, 4.5):
            p = 2 * stats.norm.sf(c)
            expected, sd = z.size * p, np.sqrt(z.size * p * (1 - p))
            count = np.count_nonzero(np.abs(z) > c)
            assert abs(count - expected) < 5 * sd + 1, (key, c, count, expected)
        # The two signs are equally likely, in the tail too.
        tail = z[np.abs(z) > D._R]
        assert abs(np.count_nonzero(tail > 0) - tail.size / 2) < 5 * np.sqrt(tail.size / 4) + 1


def test_no_correlation_between_neighbours_steps_particles_or_keys(sample):
    """The filter's layout: element (k N + i) d + j; N = 10⁴ particles, d = 24, so 16 steps per key here."""
    n, d = 10_000, 24
    limit = 5 / np.sqrt(sample[0].size)
    for key, z in sample.items():
        steps = z[: 16 * n * d].reshape(16, n, d)
        pairs = {
            "neighbours": (z[:-1], z[1:]),
            "next coordinate": (steps[:, :, :-1], steps[:, :, 1:]),
            "next particle": (steps[:, :-1], steps[:, 1:]),
            "next step": (steps[:-1], steps[1:]),
            "squares, next step": (steps[:-1] ** 2, steps[1:] ** 2),
        }
        for name, (a, b) in pairs.items():
            r = np.corrcoef(a.ravel(), b.ravel())[0, 1]
            assert abs(r) < 5 / np.sqrt(a.size), (key, name, r)
    r = np.corrcoef(sample[0], sample[12345])[0, 1]
    assert abs(r) < limit, r
    # Layers (the 8 low bits of each word) are uniform: a chi-square over 256 cells.
    words = D.splitmix64(7, np.arange(1_000_000))
    counts = np.bincount((words & np.uint64(0xFF)).astype(np.intp), minlength=256)
    assert stats.chisquare(counts).pvalue > 1e-3


def test_importing_the_particle_package_does_not_import_numba():
    """numba (about 0.15 s to import) is loaded at the first compiled call only."""
    import subprocess
    import sys

    code = "import sys, kincal.particles, kincal.particles.draws; assert 'numba' not in sys.modules, 'numba imported'"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
