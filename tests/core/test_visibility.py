"""Visibility prediction on hand-made skymasks: the diffraction zone, wrap-around, horizon, mask."""

from __future__ import annotations

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.match.visibility import (
    DIFFRACTED,
    INVISIBLE,
    VISIBLE,
    TileSky,
    azimuth_bins,
    erode_boundary,
    predict,
    predict_masks,
    tile_sky,
    usable_satellites,
)


def _block(lo: int, hi: int, el: float = 60.0, n_az: int = 360) -> np.ndarray:
    """A boundary with one building covering bins lo..hi (inclusive, wrapping), open elsewhere."""
    b = np.zeros(n_az, dtype=np.float32)
    idx = np.arange(lo, hi + 1) % n_az if hi >= lo else np.r_[np.arange(lo, n_az), np.arange(0, hi + 1)]
    b[idx] = el
    return b


def test_azimuth_bins_edges_and_wrap() -> None:
    az = np.array([0.0, 0.999, 1.0, 359.999, 360.0, -0.5, 720.25])
    assert azimuth_bins(az, 360).tolist() == [0, 0, 1, 359, 0, 359, 0]
    assert azimuth_bins(np.array([359.9, 5.0]), 72).tolist() == [71, 1]


def test_erosion_narrows_by_three_bins_each_side_and_lowers() -> None:
    b = _block(100, 129)[None, :]
    r = erode_boundary(b, 3, 3.0)[0]
    inside = np.flatnonzero(r > 0)
    assert inside.min() == 103 and inside.max() == 126  # 3 bins narrower on each side
    assert np.allclose(r[103:127], 57.0)  # 3 deg lower
    assert np.allclose(r[:103], -3.0) and np.allclose(r[127:], -3.0)


def test_erosion_wraps_around_north() -> None:
    b = _block(350, 9)[None, :]  # 350..359 and 0..9
    r = erode_boundary(b, 3, 0.0)[0]
    high = set(np.flatnonzero(r > 0).tolist())
    assert high == set(range(353, 360)) | set(range(0, 7))


def test_erosion_matches_brute_force_sliding_min() -> None:
    rng = np.random.default_rng(3)
    b = rng.uniform(0, 80, (7, 72)).astype(np.float32)
    for w in (0, 1, 2, 3, 5, 9):
        r = erode_boundary(b, w, 1.5)
        ref = np.min(np.stack([np.roll(b, k, axis=1) for k in range(-w, w + 1)]), axis=0) - 1.5
        assert np.allclose(r, ref), w
    assert np.allclose(erode_boundary(b, 40, 0.0), b.min(axis=1, keepdims=True))  # window wider than the sky
    with pytest.raises(InputError):
        erode_boundary(b[0], 3, 3.0)
    with pytest.raises(InputError):
        erode_boundary(b, -1, 3.0)


def _sky(b: np.ndarray, w: int = 3, lower: float = 3.0) -> TileSky:
    full = np.atleast_2d(b).astype(np.float32)
    red = erode_boundary(full, w, lower)
    return TileSky(np.ascontiguousarray(full.T), np.ascontiguousarray(red.T), full.shape[1], lower, float(w))


def test_predict_visible_diffracted_invisible() -> None:
    sky = _sky(_block(100, 129, 60.0))
    az = np.array([115.5, 115.5, 115.5, 101.5, 101.5, 200.0, 128.5, 99.5])
    el = np.array([61.0, 58.0, 50.0, 50.0, 61.0, 5.0, 30.0, 10.0])
    codes = predict(sky, np.array([0]), az, el)[0]
    # above the building; within 3 deg below its top; well below; near its side (eroded away: diffracted);
    # above near the side; open sky; inside the eroded side strip; just outside the building
    assert codes.tolist() == [VISIBLE, DIFFRACTED, INVISIBLE, DIFFRACTED, VISIBLE, VISIBLE, DIFFRACTED, VISIBLE]


def test_predict_below_horizon_is_invisible_even_in_open_sky() -> None:
    sky = _sky(np.zeros(360, dtype=np.float32))
    codes = predict(sky, np.array([0]), np.array([10.0, 20.0, 30.0]), np.array([-2.0, 0.0, 0.5]))[0]
    assert codes.tolist() == [INVISIBLE, INVISIBLE, VISIBLE]


def test_predict_masks_shape_and_consistency() -> None:
    rng = np.random.default_rng(0)
    full = rng.uniform(0, 70, (4, 5)).astype(np.float32)  # (n_sat, n_cand)
    red = full - 3.0
    el = rng.uniform(-5, 90, 4)
    a_red, a_full = predict_masks(full, red, el)
    assert a_red.shape == (4, 5) and a_full.dtype == bool
    assert np.all(a_red | ~a_full)  # visible implies above the reduced boundary
    assert not np.any(a_red[el <= 0])


def test_elevation_mask_and_horizon() -> None:
    el = np.array([-3.0, 0.0, 4.9, 5.0, 45.0, np.nan])
    assert usable_satellites(el, 5.0).tolist() == [False, False, False, True, True, False]
    assert usable_satellites(el, 0.0).tolist() == [False, False, True, True, True, False]


def test_tile_sky_is_cached_per_tile_and_parameters(canyon) -> None:
    t = canyon.get_decoded(canyon.tile_ids()[0])
    a = tile_sky(t, 3.0, 3.0)
    assert tile_sky(t, 3.0, 3.0) is a
    b = tile_sky(t, 2.0, 5.0)
    assert b is not a and b.diffraction_el_deg == 2.0
    assert a.full_t.shape == (t.n_az, len(t.point_index))
    assert np.array_equal(a.full_el_deg, t.el_deg)
    assert np.all(a.reduced_el_deg <= a.full_el_deg - 3.0 + 1e-5)


def test_predict_on_decoded_tile_matches_direct_comparison(canyon) -> None:
    t = canyon.get_decoded(canyon.tile_ids()[len(canyon.tile_ids()) // 2])
    sky = tile_sky(t)
    rng = np.random.default_rng(1)
    rows = np.sort(rng.choice(len(t.point_index), 50, replace=False))
    az = rng.uniform(0, 360, 12)
    el = rng.uniform(1, 89, 12)
    codes = predict(sky, rows, az, el)
    bins = azimuth_bins(az, t.n_az)
    b = t.el_deg[rows][:, bins]
    r = erode_boundary(t.el_deg, 3, 3.0)[rows][:, bins]
    expect = (el[None, :] > r).astype(int) + (el[None, :] > b)
    assert np.array_equal(codes, expect)
