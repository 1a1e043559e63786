"""Branch-free double-precision sine and cosine for the numba kernels (numba only).

numpy's ``sin``/``cos`` call the C library one value at a time (no SIMD here), the larger half
of the compiled kinematics' time.  :func:`sincos` has no branch, call or table, so LLVM
vectorises a loop calling it: a Cody–Waite three-part reduction by π/2 with exact error terms,
fdlibm's polynomials on [−π/4, π/4], the quadrant picked by arithmetic selects.

Accuracy (``tests/test_fast_trig.py``): within 1 ulp of the exact value for ‖x‖ ≤ :data:`BOUND`
(0.78 ulp measured against ``long double``), 1 ulp of numpy's.  The products ``n × (π/2 part)``
stay exact for n < 2^21; the kernels check ‖x‖ ≤ :data:`BOUND` (false for nan) per block and use
the C library otherwise.  No ``fastmath``: the two-sums rely on IEEE rounding and on no
contraction into fused multiply-adds.

Constants ``invpio2``, ``pio2_1``–``pio2_3t`` from fdlibm's ``e_rem_pio2.c``, ``S1``–``S6`` and
``C1``–``C6`` from FreeBSD msun's ``k_sin.c`` / ``k_cos.c`` (Bruce D. Evans' branch-free forms).
Copyright (C) 1993 by Sun Microsystems, Inc.  All rights reserved.  Developed at SunPro, a Sun
Microsystems, Inc. business.  Permission to use, copy, modify, and distribute this software is
freely granted, provided that this notice is preserved.
"""

from __future__ import annotations

import numpy as np

try:  # optional dependency
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None

#: Largest ‖x‖ [rad] :func:`sincos` is used for; beyond it (or for nan/inf) the C library is used.
BOUND = 1.0e5

_INVPIO2 = 6.36619772367581382433e-01  # 0x3FE45F30 6DC9C883
_PIO2_1 = 1.57079632673412561417e+00  # 0x3FF921FB 54400000, first 31 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # 0x3DD0B461 1A600000, next 32 bits
_PIO2_3 = 2.02226624871116645580e-21  # 0x3BA3198A 2E000000, next 28 bits
_PIO2_3T = 8.47842766036889956997e-32  # 0x397B839A 252049C1, pi/2 - (pio2_1 + pio2_2 + pio2_3)
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


def sincos(x):
    """(cos x, sin x) for one float64 ‖x‖ ≤ :data:`BOUND` [rad]; no branch, so loops calling it vectorise.

    Reduction ``x = n π/2 + (y0 + y1)``: ``n = rint(2x/π)``, ``x − n·pio2_1``
    exact, then ``n·pio2_2`` and ``n·pio2_3`` subtracted with their rounding
    errors kept (two-sums) and ``n·pio2_3t`` folded into the tail ``y1``.
    """
    fn = np.rint(x * _INVPIO2)
    r = x - fn * _PIO2_1  # exact (Sterbenz; fn * pio2_1 is exact)
    b = fn * _PIO2_2  # exact
    s1 = r - b
    v = s1 - r
    e1 = (r - (s1 - v)) - (b + v)  # two-sum error of r - b
    c = fn * _PIO2_3  # exact
    s2 = s1 - c
    v = s2 - s1
    e2 = (s1 - (s2 - v)) - (c + v)
    lo = (e1 + e2) - fn * _PIO2_3T
    y0 = s2 + lo
    y1 = (s2 - y0) + lo
    # x = ±0 (and ‖x‖ < π/4 in general) needs no reduction; keeps sin(−0) = −0.
    small = fn == 0.0
    y0 = x if small else y0
    y1 = 0.0 if small else y1
    # fdlibm __kernel_sin(y0, y1, 1) and __kernel_cos(y0, y1), FreeBSD's branch-free forms.
    z = y0 * y0
    w = z * z
    rs = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    vs = z * y0
    sin_r = y0 - ((z * (0.5 * y1 - vs * rs) - y1) - vs * _S1)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    wc = 1.0 - hz
    cos_r = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1))
    # Quadrant n mod 4: (cos, sin) = (C, S), (−S, C), (−C, −S), (S, −C).
    quadrant = np.int64(fn) & 3
    odd = (quadrant & 1) == 1
    cos_v = sin_r if odd else cos_r
    sin_v = cos_r if odd else sin_r
    cos_sign = 1.0 - 2.0 * np.float64(((quadrant + 1) >> 1) & 1)
    sin_sign = 1.0 - 2.0 * np.float64(quadrant >> 1)
    return cos_sign * cos_v, sin_sign * sin_v


if AVAILABLE:
    _jit = numba.njit(cache=True, fastmath=False, inline="always")
    sincos = _jit(sincos)
