"""Visibility prediction: which satellites each candidate position could see, by its building boundary.

For a candidate with boundary elevation ``b(θ)`` [deg] (the highest building edge at azimuth θ, one
value per azimuth bin, see :mod:`shadowmatch.core.tiles.edges`) a satellite at azimuth θ and elevation ``el``
is predicted (Wang, Groves & Ziebart 2013, §3):

- **visible** (:data:`VISIBLE` = 2) if ``el > b(θ)``;
- **diffracted** (:data:`DIFFRACTED` = 1) if it is inside the diffraction zone: ``el > r(θ)`` but not
  visible, where ``r`` is the boundary of the buildings modelled ``diffraction_el_deg`` lower and
  ``diffraction_az_deg`` narrower on each side, i.e. ``r(θ) = min over |φ − θ| ≤ w of b(φ) − Δel``
  (a sliding minimum over the azimuth window, with wrap-around at 0/360°, then lowered);
- **invisible** (:data:`INVISIBLE` = 0) otherwise, and always when the satellite is below the horizon.

Because ``r ≤ b`` everywhere, the prediction is ``(el > r) + (el > b)`` (0, 1 or 2), which lets scoring
work with two boolean matrices and two matrix-vector products (see :mod:`shadowmatch.core.match.scoring`).
Those matrices are satellite-major, (n_sat, n_cand): boundaries are stored azimuth-major per tile, so
gathering a satellite's bin for many candidates reads one contiguous row.

The reduced boundary is precomputed once per decoded tile and parameter pair and cached
(:func:`tile_sky`), kept on the tile object, so it lives as long as the tile source keeps the tile and counts
in the bytes the tile holds.
Satellites below the elevation mask are not scored at all; that is the scoring module's job
(:func:`usable_satellites`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F32, F64, I64
from shadowmatch.core.errors import InputError
from shadowmatch.core.tiles.tileformat import DecodedTile

__all__ = [
    "DIFFRACTED",
    "INVISIBLE",
    "VISIBLE",
    "TileSky",
    "azimuth_bins",
    "erode_boundary",
    "predict",
    "predict_masks",
    "raised_boundary",
    "tile_sky",
    "usable_satellites",
]

INVISIBLE = 0
"""Prediction code: blocked by a building (or below the horizon)."""
DIFFRACTED = 1
"""Prediction code: inside the diffraction zone (within the modelled edge uncertainty)."""
VISIBLE = 2
"""Prediction code: in line of sight."""



def azimuth_bins(az_deg: NDArray[np.float64], n_az: int) -> I64:
    """Index of the azimuth bin holding each azimuth: bin k covers [k, k+1)·360/n_az [deg].

    ``az_deg``: (n_sat,) any real azimuths (wrapped into [0, 360)). Returns (n_sat,) int64 in [0, n_az).
    """
    a = np.mod(np.asarray(az_deg, dtype=np.float64), 360.0)
    b = np.floor(a * (n_az / 360.0)).astype(np.int64)
    return np.minimum(b, n_az - 1)


def erode_boundary(el_deg: NDArray[np.floating], half_width_bins: int, lower_deg: float) -> F32:
    """The reduced boundary: sliding minimum over ±``half_width_bins`` bins (wrapping around 0/360°),
    then lowered by ``lower_deg`` [deg].

    ``el_deg``: (n_points, n_az). Returns (n_points, n_az) float32. Cost: O(log w) passes
    (doubling of the window), each one ``np.minimum`` over the array.
    """
    e = np.asarray(el_deg, dtype=np.float32)
    if e.ndim != 2:
        raise InputError(f"boundary must be a (n_points, n_az) array, got shape {e.shape}")
    n_az = e.shape[1]
    w = int(half_width_bins)
    if w < 0:
        raise InputError(f"diffraction half-width must be ≥ 0 bins, got {w}")
    if w == 0 or n_az == 0:
        out = e.copy()
    elif 2 * w + 1 >= n_az:
        out = np.repeat(e.min(axis=1, keepdims=True), n_az, axis=1)
    else:
        # m_k(θ) = min over [θ, θ + k) (wrapped), by doubling; then the window [θ − w, θ + w].
        span = 2 * w + 1
        ext = np.concatenate([e, e[:, : span - 1]], axis=1)  # wrap-around padding
        cur = ext
        length = 1
        while 2 * length <= span:
            cur = np.minimum(cur[:, :-length], cur[:, length:])
            length *= 2
        # cur[:, i] = min over ext[i : i + length]; combine two overlapping windows to cover span.
        rest = span - length
        fwd = np.minimum(cur[:, :n_az], cur[:, rest : rest + n_az]) if rest else cur[:, :n_az]
        out = np.roll(fwd, w, axis=1)  # window starting at θ − w
    out = np.ascontiguousarray(out, dtype=np.float32)
    out -= np.float32(lower_deg)
    return out


@dataclass(frozen=True, eq=False)
class TileSky:
    """A tile's boundaries ready for prediction, stored azimuth-major for fast gathers.

    ``full_t`` (n_az, n_outdoor) float32: the boundary [deg], transposed; ``reduced_t`` (n_az,
    n_outdoor) float32: the diffraction zone's lower edge (eroded and lowered) [deg], transposed;
    ``n_az``; the parameters used. ``full_el_deg`` / ``reduced_el_deg`` give the (n_outdoor, n_az)
    views.
    """

    full_t: F32
    reduced_t: F32
    n_az: int
    diffraction_el_deg: float
    diffraction_az_deg: float
    raise_m: float = 0.0

    @property
    def full_el_deg(self) -> F32:
        return self.full_t.T

    @property
    def reduced_el_deg(self) -> F32:
        return self.reduced_t.T

    def gather(self, bins: I64, rows: I64) -> tuple[F32, F32]:
        """Boundary and reduced boundary (n_bins, n_rows) at azimuth ``bins`` for points ``rows``."""
        if len(rows) == 0:
            z = np.zeros((len(bins), 0), dtype=np.float32)
            return z, z
        lo, hi = int(rows.min()), int(rows.max()) + 1
        r = rows - lo
        # slice first so that only the columns between the first and last row are copied
        return np.take(self.full_t[:, lo:hi][bins], r, axis=1), np.take(self.reduced_t[:, lo:hi][bins], r, axis=1)


_SKY_LOCK = threading.Lock()


def raised_boundary(el_deg: NDArray[np.floating], dist_m: NDArray[np.floating], raise_m: float) -> F32:
    """The boundary seen from ``raise_m`` [m] above the grid points (below: negative), from the same
    winning edges: ``tan el' = tan el − raise/d`` with ``d`` the edge's horizontal distance (open sky stays
    open). Exact for each stored edge; where another edge would win at the new height (a far edge hidden
    behind a near one when the antenna rises) it is not seen, since tiles keep only each bin's winner.

    ``el_deg``, ``dist_m``: (n_points, n_az). Returns (n_points, n_az) float32 [deg] in [0, 90).
    """
    el = np.asarray(el_deg, dtype=np.float64)
    if raise_m == 0.0:
        return np.ascontiguousarray(el, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.isfinite(dist_m) & (np.asarray(dist_m) > 0), 1.0 / np.asarray(dist_m, dtype=np.float64), 0.0)
    t = np.maximum(np.tan(np.radians(el)) - raise_m * inv, 0.0)
    return np.ascontiguousarray(np.degrees(np.arctan(t)), dtype=np.float32)


def tile_sky(tile: DecodedTile, diffraction_el_deg: float = 3.0, diffraction_az_deg: float = 3.0,
             raise_m: float = 0.0) -> TileSky:
    """The tile's :class:`TileSky` for these diffraction widths and an antenna ``raise_m`` [m] above the
    grid height (:func:`raised_boundary`), computed once and cached per tile.

    ``diffraction_az_deg`` is rounded to whole azimuth bins of the tile.
    """
    key = (float(diffraction_el_deg), float(diffraction_az_deg), float(raise_m))
    with _SKY_LOCK:  # the skies live on the tile (its __dict__): they go when the tile goes, and count in its bytes
        skies: dict[tuple[float, float, float], TileSky] = tile.__dict__.setdefault("_skies", {})
        hit = skies.get(key)
    if hit is not None:
        return hit
    n_az = tile.n_az
    full = np.ascontiguousarray(tile.el_deg_raised(raise_m), dtype=np.float32)
    w_bins = round(diffraction_az_deg * n_az / 360.0)
    reduced = erode_boundary(full, w_bins, diffraction_el_deg)
    sky = TileSky(np.ascontiguousarray(full.T), np.ascontiguousarray(reduced.T), n_az, key[0], key[1], key[2])
    with _SKY_LOCK:
        skies[key] = sky
    return sky


def usable_satellites(el_deg: F64, elevation_mask_deg: float) -> NDArray[np.bool_]:
    """Satellites that are scored: above the horizon and at or above the elevation mask [deg]."""
    el = np.asarray(el_deg, dtype=np.float64)
    return np.isfinite(el) & (el > 0.0) & (el >= elevation_mask_deg)


def predict_masks(
    full_el_deg: NDArray[np.floating],
    reduced_el_deg: NDArray[np.floating],
    sat_el_deg: F64,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The two boolean matrices behind the prediction: ``above_reduced`` and ``above_full``.

    Satellite-major layout: ``full_el_deg``, ``reduced_el_deg`` are (n_sat, n_cand) boundary values at
    each satellite's azimuth bin; ``sat_el_deg`` (n_sat,). Returns two (n_sat, n_cand) bool arrays;
    satellites at or below the horizon are False in both.
    """
    el = np.asarray(sat_el_deg, dtype=np.float32)[:, None]
    up = el > 0.0
    above_full = (el > full_el_deg) & up
    above_red = (el > reduced_el_deg) & up
    return above_red, above_full


def predict(
    sky: TileSky,
    point_rows: I64,
    sat_az_deg: F64,
    sat_el_deg: F64,
) -> NDArray[np.int8]:
    """Prediction codes (n_cand, n_sat) int8: :data:`INVISIBLE`, :data:`DIFFRACTED` or :data:`VISIBLE`.

    ``sky``: a tile's :class:`TileSky`; ``point_rows``: (n_cand,) rows into the tile's outdoor points;
    ``sat_az_deg``, ``sat_el_deg``: (n_sat,) [deg].
    """
    rows = np.asarray(point_rows, dtype=np.int64)
    bins = azimuth_bins(np.asarray(sat_az_deg, dtype=np.float64), sky.n_az)
    b_full, b_red = sky.gather(bins, rows)
    above_red, above_full = predict_masks(b_full, b_red, np.asarray(sat_el_deg, dtype=np.float64))
    return np.ascontiguousarray((above_red.astype(np.int8) + above_full.astype(np.int8)).T)
