"""Counter-based standard normal draws: the random walk of the bootstrap filter (:func:`kincal.particles.bootstrap_filter`).

Element ``e`` of the stream with key ``s`` (64 bits) is a standard normal computed
from ``e`` and ``s`` alone, so any block can be computed by any thread in any order:

* **bits** — word ``e`` of SplitMix64 seeded with ``s`` (Steele, Lea & Flood
  2014): ``mix(s + (e + 1) γ)``, γ = 0x9E3779B97F4A7C15, modulo 2⁶⁴;
* **normal** — the 256-layer ziggurat of Marsaglia & Tsang (2000) in the layout
  of numpy's ``Generator.standard_normal``: 8 low bits choose the layer, the next
  the sign, the next 52 the abscissa.  The ~1.5 % of words outside their
  layer's rectangle take more words from a second SplitMix64 stream keyed
  ``mix(s ^ 0xD1B54A32D192ED03)`` at counter ``e · 2¹⁶ + a`` (attempt a = 1, 2, …).

:func:`normals_reference` is the numpy implementation (the reference, and the
fallback without numba); :func:`normals`, :func:`add_scaled_normals` (adds the
scaled draws to the particles in place) and :func:`gather_add_scaled_normals`
(also gathers a resampled cloud) run compiled kernels on one thread: 0.75 ms for
2.4·10⁵ normals added in place, against 2.5–3.6 ms for numpy's generators
(``environment.md``).  Both agree bit for bit on the words and, in the tests, on
the normals.
"""

from __future__ import annotations

import importlib.util

import numpy as np

__all__ = ["AVAILABLE", "MAX_ELEMENTS", "add_scaled_normals", "check_range", "gather_add_scaled_normals", "normals",
           "normals_reference", "splitmix64"]

#: numba is installed (an optional dependency, imported and compiled at the first compiled call only).
AVAILABLE = importlib.util.find_spec("numba") is not None

#: Elements per stream: the retry counter ``e · 2¹⁶ + a`` must fit 64 bits.
MAX_ELEMENTS = 1 << 47

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_RETRY_SALT = np.uint64(0xD1B54A32D192ED03)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_S1, _S8, _S11, _S16 = np.uint64(1), np.uint64(8), np.uint64(11), np.uint64(16)
_ONE = np.uint64(1)
_LOW8 = np.uint64(0xFF)
_MASK52 = np.uint64(0x000FFFFFFFFFFFFF)
_TWO_M53 = 1.0 / 9007199254740992.0  # 2⁻⁵³

#: Ziggurat edge r (the base layer's abscissa) and area v of each of the 256 layers.
_R = 3.6541528853610087963519472518
_V = 4.928673233974658e-3  # r f(r) + ∫_r^∞ f, f(x) = exp(−x²/2): every layer has this area
_INV_R = 1.0 / _R


def _ziggurat_tables():
    """Marsaglia & Tsang's (2000) tables for 256 layers and 52-bit abscissas: ki (uint64), wi, fi."""
    m1 = 2.0**52
    ki = np.zeros(256, dtype=np.uint64)
    wi = np.zeros(256)
    fi = np.zeros(256)
    dn = tn = _R
    q = _V / np.exp(-0.5 * dn * dn)
    ki[0] = np.uint64((dn / q) * m1)
    ki[1] = 0
    wi[0], wi[255] = q / m1, dn / m1
    fi[0], fi[255] = 1.0, np.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = np.sqrt(-2.0 * np.log(_V / dn + np.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64((dn / tn) * m1)
        tn = dn
        fi[i] = np.exp(-0.5 * dn * dn)
        wi[i] = dn / m1
    return ki, wi, fi


_KI, _WI, _FI = _ziggurat_tables()


# --------------------------------------------------------------------------- numpy reference


def _mix(z):
    """SplitMix64's finaliser, on a uint64 array or (compiled) scalar."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


_mix_np = _mix  # the numpy reference keeps this one when _kernel() compiles _mix


def splitmix64(key: int, counters) -> np.ndarray:
    """Words ``counters`` (uint64 array) of SplitMix64 seeded with ``key``: ``mix(key + (c + 1) γ)``."""
    c = np.asarray(counters, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return _mix_np(np.uint64(key) + (c + _ONE) * _GAMMA)


def _retry_key(key: int) -> np.uint64:
    """Key of the retry stream: ``mix(key ^ 0xD1B54A32D192ED03)``."""
    return _mix_np(np.array([key], dtype=np.uint64) ^ _RETRY_SALT)[0]


def normals_reference(key: int, start: int, size: int) -> np.ndarray:
    """Elements ``start … start + size − 1`` of the normal stream with ``key``, shape (size,) (numpy)."""
    key, start, size = int(key), int(start), int(size)
    check_range(start, size)
    e = np.arange(size, dtype=np.uint64) + np.uint64(start)
    key2 = _retry_key(key)
    out = np.empty(size)
    attempt = np.zeros(size, dtype=np.uint64)
    pending = np.arange(size)
    words = splitmix64(key, e)
    with np.errstate(over="ignore"):
        while pending.size:
            r = words >> _S8
            idx = (words & _LOW8).astype(np.intp)
            rabs = (r >> _S1) & _MASK52
            x = rabs * _WI[idx]
            x = np.where((r & _ONE) == _ONE, -x, x)
            accept = rabs < _KI[idx]
            out[pending[accept]] = x[accept]
            tail = ~accept & (idx == 0)
            wedge = ~accept & (idx != 0)
            # Tail (layer 0 beyond r): Marsaglia's exponential test, until accepted.
            t_el, t_sign = pending[tail], ((rabs[tail] >> _S8) & _ONE) == _ONE
            while t_el.size:
                attempt[t_el] += _ONE
                u1 = _uniform_np(splitmix64(int(key2), (e[t_el] << _S16) + attempt[t_el]))
                attempt[t_el] += _ONE
                u2 = _uniform_np(splitmix64(int(key2), (e[t_el] << _S16) + attempt[t_el]))
                xx = -_INV_R * np.log1p(-u1)
                yy = -np.log1p(-u2)
                ok = yy + yy > xx * xx
                out[t_el[ok]] = np.where(t_sign[ok], -(_R + xx[ok]), _R + xx[ok])
                t_el, t_sign = t_el[~ok], t_sign[~ok]
            # Wedge: accept under the density, else start again with a fresh word.
            w_el, xw, iw = pending[wedge], x[wedge], idx[wedge]
            attempt[w_el] += _ONE
            u = _uniform_np(splitmix64(int(key2), (e[w_el] << _S16) + attempt[w_el]))
            ok = (_FI[iw - 1] - _FI[iw]) * u + _FI[iw] < np.exp(-0.5 * xw * xw)
            out[w_el[ok]] = xw[ok]
            pending = w_el[~ok]
            attempt[pending] += _ONE
            words = splitmix64(int(key2), (e[pending] << _S16) + attempt[pending])
    return out


def _uniform_np(words: np.ndarray) -> np.ndarray:
    return (words >> _S11).astype(float) * _TWO_M53


def check_range(start: int, size: int) -> None:
    """Refuse elements outside ``[0, MAX_ELEMENTS)`` (the retry counters would overflow)."""
    if start < 0 or size < 0 or start + size > MAX_ELEMENTS:
        raise ValueError(f"counter-based normals: elements {start}…{start + size} exceed the stream (at most 2^47)")


# --------------------------------------------------------------------------- numba kernel


def _word(key, counter):
    return _mix(key + (counter + _ONE) * _GAMMA)


def _uniform(word):
    return np.float64(word >> _S11) * _TWO_M53


def _decode(words):
    """Layer, abscissa bits and signed abscissa bits of a word (the rectangle step of the ziggurat).

    Scalars only: a compiled helper taking arrays would pay two atomic
    reference-count updates per call.  Branch-free sign (a random bit
    mispredicts half the time) and a signed conversion (``rabs < 2⁵²``;
    uint64 → float is slow); ``(−a)·w = −(a·w)`` exactly, as in the reference.
    """
    idx = np.intp(words & _LOW8)
    r = words >> _S8
    rabs = (r >> _S1) & _MASK52
    minus = -np.int64(r & _ONE)
    return idx, rabs, np.float64((np.int64(rabs) ^ minus) - minus)


def _normal(key, key2, e, ki, wi, fi):
    """Element e of the stream (the steps of :func:`normals_reference` for one element)."""
    words = _word(key, e)
    base = e << _S16
    attempt = np.uint64(0)
    while True:
        idx, rabs, signed = _decode(words)
        x = signed * wi[idx]
        if rabs < ki[idx]:
            return x
        if idx == 0:
            negative = ((rabs >> _S8) & _ONE) == _ONE
            while True:
                attempt += _ONE
                u1 = _uniform(_word(key2, base + attempt))
                attempt += _ONE
                u2 = _uniform(_word(key2, base + attempt))
                xx = -_INV_R * np.log1p(-u1)
                yy = -np.log1p(-u2)
                if yy + yy > xx * xx:
                    return -(_R + xx) if negative else _R + xx
        attempt += _ONE
        u = _uniform(_word(key2, base + attempt))
        if (fi[idx - 1] - fi[idx]) * u + fi[idx] < np.exp(-0.5 * x * x):
            return x
        attempt += _ONE
        words = _word(key2, base + attempt)


def _add_scaled_kernel(x, scale, key, key2, start, ki, wi, fi):
    n, d = x.shape
    for i in range(n):
        row = start + np.uint64(i) * np.uint64(d)
        for j in range(d):
            e = row + np.uint64(j)
            idx, rabs, signed = _decode(_word(key, e))  # the 98.5 % case inline, the rest out of line
            z = signed * wi[idx] if rabs < ki[idx] else _normal(key, key2, e, ki, wi, fi)
            x[i, j] += scale[j] * z


def _gather_add_kernel(x, rows, out, scale, key, key2, start, ki, wi, fi):
    n, d = out.shape
    for i in range(n):
        src = rows[i]
        row = start + np.uint64(i) * np.uint64(d)
        for j in range(d):
            e = row + np.uint64(j)
            idx, rabs, signed = _decode(_word(key, e))
            z = signed * wi[idx] if rabs < ki[idx] else _normal(key, key2, e, ki, wi, fi)
            out[i, j] = x[src, j] + scale[j] * z


def _fill_kernel(out, key, key2, start, ki, wi, fi):
    for i in range(out.size):
        e = start + np.uint64(i)
        idx, rabs, signed = _decode(_word(key, e))
        out[i] = signed * wi[idx] if rabs < ki[idx] else _normal(key, key2, e, ki, wi, fi)


_COMPILED = {}


def _kernel(name: str):
    """The compiled kernel ``name``; the first call imports numba (deferred: 0.15 s) and compiles all of them,
    the helpers first, replaced by their compiled versions in this module's namespace."""
    if not _COMPILED:
        import numba

        jit = numba.njit(cache=True, fastmath=False)
        space = globals()
        for helper in ("_mix", "_word", "_uniform", "_decode", "_normal"):
            space[helper] = jit(space[helper])
        for kernel in ("_add_scaled_kernel", "_fill_kernel", "_gather_add_kernel"):
            _COMPILED[kernel] = jit(space[kernel])
    return _COMPILED[name]


def normals(key: int, start: int, size: int) -> np.ndarray:
    """Elements ``start … start + size − 1`` of the stream, shape (size,): numba when installed, else numpy."""
    key, start, size = int(key), int(start), int(size)
    check_range(start, size)
    if not AVAILABLE:
        return normals_reference(key, start, size)
    out = np.empty(size)
    _kernel("_fill_kernel")(out, np.uint64(key), _retry_key(key), np.uint64(start), _KI, _WI, _FI)
    return out


def add_scaled_normals(x: np.ndarray, scale: np.ndarray, key: int, start: int) -> None:
    """``x[i, j] += scale[j] · z[start + i·d + j]`` in place, z the normal stream with ``key`` in [0, 2⁶⁴).

    ``x`` (N, d) float64 particles, ``scale`` (d,) the σ of each coordinate's step [units of x], ``start`` the
    first element used (the filter advances it by N·d per step).
    """
    n, d = x.shape
    check_range(int(start), n * d)
    if not AVAILABLE or not x.flags.c_contiguous:
        x += scale * normals_reference(key, start, n * d).reshape(n, d)
        return
    _kernel("_add_scaled_kernel")(x, np.ascontiguousarray(scale, dtype=float), np.uint64(key), _retry_key(key),
                                  np.uint64(start), _KI, _WI, _FI)


def gather_add_scaled_normals(x: np.ndarray, rows: np.ndarray, out: np.ndarray, scale: np.ndarray, key: int,
                              start: int) -> None:
    """``out[i, j] = x[rows[i], j] + scale[j] · z[start + i·d + j]``: a resampled cloud, already propagated.

    The numbers of ``out = x[rows]`` then :func:`add_scaled_normals` on ``out`` (N, d), in one pass;
    ``rows`` (N,) are ancestor indexes in [0, N), ``out`` is not ``x``.
    """
    n, d = out.shape
    check_range(int(start), n * d)
    if not AVAILABLE or not out.flags.c_contiguous:
        np.take(x, rows, axis=0, out=out, mode="clip")
        out += scale * normals_reference(key, start, n * d).reshape(n, d)
        return
    rows = np.ascontiguousarray(rows, dtype=np.intp)
    _kernel("_gather_add_kernel")(x, rows, out, np.ascontiguousarray(scale, dtype=float), np.uint64(key),
                                  _retry_key(key), np.uint64(start), _KI, _WI, _FI)
