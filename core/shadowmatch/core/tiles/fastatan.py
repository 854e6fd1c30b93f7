"""A fast arctangent in degrees for the tile decoder: float32, numpy only, in place.

numpy's float32 ``arctan`` runs element by element through the C library on machines without AVX-512
(about 12 ns an element here, most of a tile's decode). :func:`atan_deg_inplace` evaluates

    atan t = 45° + atan u,   u = (t − 1) / (t + 1) ∈ [−1, 1)   (t ≥ 0)

with ``atan u ≈ u·P(u²)``, P a degree-7 polynomial fitted for the least maximum error on [−1, 1]
(3.7e-8 rad), in float32, over blocks small enough to stay in the CPU cache: about 3.5 ns an element,
3.4× numpy's. The error against the exact arctangent is at most 2e-5° for every t ≥ 0 (float32
rounding around 45° dominates; tested in ``tests/core/test_tileformat.py``), far below the tile
format's 0.25° quantisation bound (docs/tile-format.md §5).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["ATAN_MAX_ERROR_DEG", "atan_deg_inplace"]

ATAN_MAX_ERROR_DEG = 2e-5
"""The largest difference [deg] between :func:`atan_deg_inplace` and the exact arctangent (t ≥ 0)."""

# atan u ≈ u·Σ c_k u^(2k) on [−1, 1] (max error 3.7e-8 rad), coefficients c_0 … c_7 scaled to degrees,
# highest first for Horner's scheme.
_COEF_RAD = (0.99999934, -0.33329861, 0.19946564, -0.13908623, 0.0964218, -0.05591209, 0.0218628, -0.00405452)
_COEF_DEG = np.array(_COEF_RAD[::-1], dtype=np.float64) * (180.0 / np.pi)
_C = [np.float32(c) for c in _COEF_DEG]
_BLOCK = 1 << 15
"""Elements per block (128 KiB of float32: the temporaries stay in the L2 cache)."""
_HUGE = np.float32(1e30)
_ONE = np.float32(1.0)
_FORTY_FIVE = np.float32(45.0)


def atan_deg_inplace(t: NDArray[np.float32]) -> NDArray[np.float32]:
    """``t`` (any shape, float32, C-contiguous, values ≥ 0 or +inf) replaced by ``atan(t)`` in degrees
    (within :data:`ATAN_MAX_ERROR_DEG`); returns ``t``. NaN stays NaN."""
    if t.dtype != np.float32 or not t.flags.c_contiguous:
        raise ValueError("atan_deg_inplace needs a C-contiguous float32 array")
    flat = t.reshape(-1)
    n = flat.size
    m0 = min(_BLOCK, n)
    d_buf = np.empty(m0, dtype=np.float32)
    z_buf = np.empty(m0, dtype=np.float32)
    p_buf = np.empty(m0, dtype=np.float32)
    for s in range(0, n, _BLOCK):
        x = flat[s : s + _BLOCK]
        m = x.size
        d, z, p = d_buf[:m], z_buf[:m], p_buf[:m]
        np.minimum(x, _HUGE, out=x)  # +inf → 1e30 (→ 90°)
        np.add(x, _ONE, out=d)
        x -= _ONE
        x /= d  # u
        np.multiply(x, x, out=z)
        np.multiply(z, _C[0], out=p)
        for c in _C[1:-1]:
            p += c
            p *= z
        p += _C[-1]
        p *= x
        np.add(p, _FORTY_FIVE, out=x)
    return t
