"""An optional compiled evaluation of a decoded tile's elevations and distances: numba, when it is installed.

The numpy decoder (:mod:`shadowmatch.core.tiles.tileformat`) evaluates a tile in whole-array passes: the run
coefficients (about 15 passes over the runs), then per bin a repeat, a multiply, a clamp and the arctangent
polynomial of :mod:`shadowmatch.core.tiles.fastatan`. On dense real tiles (Shinjuku: about 100 runs per boundary)
that is 150,000–200,000 boundaries/s on one core. This module does the same arithmetic compiled. Per boundary:

1. per run, the coefficients α, β (one division);
2. per bin, ``tan el = α sin θ + β cos θ`` of the bin's run in float64 (the two terms can cancel), rounded to
   float32. Each bin finds its run from a running sum of marks set at the runs' first bins, so this loop has no
   branch at a run's end. Most runs of real LoD2 tiles are one or two bins long, and a loop per run mispredicted
   its exit at almost every run: the marks made the elevations 1.18× as fast on TST's archive and 1.30× on
   Shinjuku's sample tiles, with the same values to the bit;
3. per bin, the arctangent in a loop with no branch (selects only) and in float32, which the compiler runs on
   vector lanes (AVX2: eight bins at a time). It takes ``atan t`` for t ≤ 1 and ``90° − atan(1/t)`` above, with
   the polynomial of :mod:`shadowmatch.core.tiles.fastatan` (2.4e-6° from the exact arctangent in exact
   arithmetic; float32 rounding adds up to about 1e-5°, so within the vectors' 1e-4°).

On Shinjuku's whole archive, step 3 alone was 1.5× one loop that branches per bin and evaluates in float64
(``benchmarks/build_speed.py`` prints each real archive's decode speed).

The distances take the same steps: ``1 / d = γ sin θ + δ cos θ`` per bin in float64, rounded to float32, then
``d = 1 / (1 / d)`` per bin with selects (+inf where ``1 / d`` ≤ 0: open sky, an edge behind), 1.4–1.7× the numpy
path's ``dist_m`` on the real archives here and closer to the exact distance (the numpy path forms ``1 / d`` in
float32).
Elevations seen from ``raise_m`` above the grid points (``DecodedTile.el_deg_raised``) subtract ``raise_m / d`` in
step 2, from the same runs.

numba is not a dependency of the core: it comes with the worker (and so with the full install and the server
image). Without it, or with ``SHADOWMATCH_DECODER=numpy`` in the environment, :func:`el_deg` returns None and
the numpy path is used; both are tested against the shared vectors.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64

__all__ = ["available", "dist_m", "el_deg"]

_KERNEL: Any = None
_DIST_KERNEL: Any = None
_TRIED = False

def _compile() -> Any:
    from shadowmatch.core.tiles import _fastdecode_kernels as k  # ImportError without numba

    return k.kernel, k.dist_kernel


def available() -> bool:
    """Whether the compiled path is on (numba importable, not turned off by ``SHADOWMATCH_DECODER=numpy``)."""
    global _KERNEL, _DIST_KERNEL, _TRIED
    if os.environ.get("SHADOWMATCH_DECODER", "").lower() == "numpy":
        return False
    if not _TRIED:
        _TRIED = True
        try:
            _KERNEL, _DIST_KERNEL = _compile()
        except ImportError:
            _KERNEL = _DIST_KERNEL = None
    return _KERNEL is not None


def el_deg(east_m: F64, north_m: F64, pz_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64,
           run_edges: I64, sin_c: F64, cos_c: F64, raise_m: float = 0.0) -> NDArray[np.float32] | None:
    """Elevations [deg] (n_points, n_az) float32 of a tile's runs (arguments as in
    :class:`shadowmatch.core.tiles.tileformat.TileBoundaries`, positions of its outdoor points in the tile frame,
    ``sin_c``/``cos_c`` of the bin centres), seen from ``raise_m`` [m] above ``pz_m`` by the same winning edges
    (``tan el' = tan el − raise_m / d``, as :meth:`DecodedTile.el_deg_raised`); or None when the compiled path is
    off."""
    return _evaluate(False, east_m, north_m, pz_m, edges_m, run_counts, run_lengths, run_edges, sin_c, cos_c, raise_m)


def dist_m(east_m: F64, north_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64, run_edges: I64,
           sin_c: F64, cos_c: F64) -> NDArray[np.float32] | None:
    """Horizontal distances [m] (n_points, n_az) float32 to each bin's boundary edge (+inf for open sky and where
    the edge's line lies behind), arguments as for :func:`el_deg`; or None when the compiled path is off."""
    return _evaluate(True, east_m, north_m, east_m, edges_m, run_counts, run_lengths, run_edges, sin_c, cos_c,
                     0.0)  # (heights do not matter here: any array of the points' length)


def _evaluate(dist: bool, east_m: F64, north_m: F64, pz_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64,
              run_edges: I64, sin_c: F64, cos_c: F64, raise_m: float) -> NDArray[np.float32] | None:
    """The compiled distance (``dist``) or elevation kernel over a tile's runs, into a new (n_points, n_az) float32
    array; None when the compiled path is off."""
    if not available():
        return None
    kernel = _DIST_KERNEL if dist else _KERNEL
    out = np.empty((len(east_m), len(sin_c)), dtype=np.float32)
    e = np.ascontiguousarray(edges_m, dtype=np.float64).reshape(-1, 6)
    result: NDArray[np.float32] = kernel(
        np.ascontiguousarray(east_m, dtype=np.float64), np.ascontiguousarray(north_m, dtype=np.float64),
        np.ascontiguousarray(pz_m, dtype=np.float64), e if len(e) else np.zeros((1, 6)),
        np.ascontiguousarray(run_counts, dtype=np.int64), np.ascontiguousarray(run_lengths, dtype=np.int64),
        np.ascontiguousarray(run_edges, dtype=np.int64), sin_c, cos_c, float(raise_m), out)
    return result
