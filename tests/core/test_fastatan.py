"""The decoder's fast arctangent: within its stated error of the exact one, for every t ≥ 0."""

from __future__ import annotations

import numpy as np
import pytest

from shadowmatch.core.tiles.fastatan import ATAN_MAX_ERROR_DEG, atan_deg_inplace


def test_within_stated_error_over_the_whole_range() -> None:
    rng = np.random.default_rng(0)
    t = np.concatenate([
        np.array([0.0, 1e-30, 1e-8, 1e-4, 0.4142135, 0.5, 1.0, 2.0, 2.4142135, 1e3, 1e8, 1e30, 3e38, np.inf]),
        rng.uniform(0, 1, 200_000), rng.uniform(1, 50, 200_000), 10.0 ** rng.uniform(-12, 12, 200_000),
        np.linspace(0.999, 1.001, 10_001),
    ]).astype(np.float32)
    t32 = t.copy()
    got = atan_deg_inplace(t32)
    assert got is t32 and got.dtype == np.float32
    exact = np.degrees(np.arctan(t.astype(np.float64)))
    err = np.abs(got.astype(np.float64) - exact)
    assert err.max() <= ATAN_MAX_ERROR_DEG
    assert got[0] == 0.0 and got[13] == 90.0  # t = 0 and t = +inf
    assert np.all((got >= 0.0) & (got <= 90.0))
    # as good as monotonic: never falls by more than the error bound (float32 steps near 90° are 7.6e-6°)
    order = np.argsort(t, kind="stable")
    assert np.diff(got[order]).min() >= -ATAN_MAX_ERROR_DEG


def test_blocks_and_shapes() -> None:
    """Arrays longer than one block and of any shape give the same values as element by element."""
    rng = np.random.default_rng(1)
    t = (rng.standard_normal((300, 360)) ** 2).astype(np.float32)
    flat = atan_deg_inplace(t.reshape(-1).copy())
    assert np.array_equal(atan_deg_inplace(t.copy()).reshape(-1), flat)
    assert np.isnan(atan_deg_inplace(np.array([np.nan], dtype=np.float32))[0])
    with pytest.raises(ValueError, match="float32"):
        atan_deg_inplace(np.zeros(3))
    with pytest.raises(ValueError, match="C-contiguous"):
        atan_deg_inplace(np.zeros((4, 4), dtype=np.float32)[:, ::2])
