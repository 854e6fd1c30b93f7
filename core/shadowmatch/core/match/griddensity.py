"""A probability density over the archive's global grid, in a bounded window: the state of the grid
filter and the smoother.

The grid is the tile scheme's pixels (shared by every tile, so windows move by whole cells): cell
``(gx, gy)``, x growing east and y growing south. The density is kept as log values on a window
``[gx0, gx0 + W) × [gy0, gy0 + H)``. The motion step moves and blurs it (one FFT convolution); the window then keeps only cells within ``CROP_NATS`` of the peak, so the state stays as small
as the density is wide, and :attr:`GridDensity.too_wide` tells the caller when it has spread beyond what
a search area could use (then the filter starts again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.arrays import F64, I64

__all__ = ["CROP_NATS", "MAX_CELLS", "GridDensity"]

CROP_NATS = 30.0
"""Cells more than this far below the peak (log density, nats) are dropped from the window."""
MAX_CELLS = 400
"""A window wider or taller than this many cells holds no information a search area can use."""


def _fft_size(n: int) -> int:
    """The smallest 2^a·3^b·5^c ≥ n (sizes numpy's FFT is fast at)."""
    best = 1 << (n - 1).bit_length()
    f5 = 1
    while f5 < best:
        f3 = f5
        while f3 < best:
            m = f3
            while m < n:
                m *= 2
            best = min(best, m)
            f3 *= 3
        f5 *= 5
    return best


@dataclass
class GridDensity:
    """Log density ``lp`` (H, W) on the global cells ``[gx0, gx0 + W) × [gy0, gy0 + H)`` (normalised so that
    its largest value is 0; cells outside the window have density 0)."""

    lp: F64
    gx0: int
    gy0: int

    @classmethod
    def from_cells(cls, gx: I64, gy: I64, lp: F64) -> GridDensity:
        """The density with log values ``lp`` (n,) at cells (gx, gy) (n,) and 0 elsewhere."""
        gx0, gy0 = int(gx.min()), int(gy.min())
        raster = np.full((int(gy.max()) - gy0 + 1, int(gx.max()) - gx0 + 1), -np.inf)
        raster[gy - gy0, gx - gx0] = lp - float(np.max(lp))
        return cls(raster, gx0, gy0)

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.lp.shape
        return int(h), int(w)

    @property
    def too_wide(self) -> bool:
        """The window has grown beyond :data:`MAX_CELLS` on a side."""
        return max(self.shape) > MAX_CELLS

    def at(self, gx: I64, gy: I64) -> F64:
        """Log density at cells (gx, gy) (n,); −inf outside the window."""
        h, w = self.shape
        ix = gx - self.gx0
        iy = gy - self.gy0
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        out = np.full(len(gx), -np.inf)
        out[inside] = self.lp[iy[inside], ix[inside]]
        return out

    def moved(self, shift_cells: tuple[float, float], sigma_cells: float,
              alt: tuple[tuple[float, float], float, float] | None = None) -> GridDensity:
        """The density after a motion step: moved by ``shift_cells`` (x east, y south) and blurred with a
        Gaussian of ``sigma_cells``; ``alt = (shift, sigma, weight)`` mixes in a second step with that weight
        (a heavy-tailed motion model: e.g. a plain random walk beside a measured-velocity step).

        One FFT convolution with the steps' exact Gaussian transfer functions, on a window padded by
        4σ + |shift| so that nothing wraps around."""
        steps = [(shift_cells, max(float(sigma_cells), 0.05), 1.0 if alt is None else 1.0 - alt[2])]
        if alt is not None:
            steps.append((alt[0], max(float(alt[1]), 0.05), alt[2]))
        p = np.exp(self.lp - self.lp.max())
        h, w = p.shape
        pad = max(math.ceil(4.0 * s + max(abs(sh[0]), abs(sh[1]))) + 1 for sh, s, _ in steps)
        hh, ww = _fft_size(h + 2 * pad), _fft_size(w + 2 * pad)
        fy = np.fft.fftfreq(hh)
        fx = np.fft.rfftfreq(ww)
        transfer = np.zeros((hh, ww // 2 + 1), dtype=np.complex128)
        for (sx, sy), s, wt in steps:  # a Gaussian's transfer function is separable: an outer product
            a = -2.0 * (math.pi * s) ** 2
            ty = np.exp(a * fy * fy - 2j * math.pi * fy * sy)
            tx = np.exp(a * fx * fx - 2j * math.pi * fx * sx)
            transfer += np.multiply.outer(wt * ty, tx)
        grid = np.zeros((hh, ww))
        grid[pad : pad + h, pad : pad + w] = p
        out = np.fft.irfft2(np.fft.rfft2(grid) * transfer, s=(hh, ww))[: h + 2 * pad, : w + 2 * pad]
        with np.errstate(divide="ignore", invalid="ignore"):
            lp = np.log(np.where(out > 1e-13, out, 0.0))
        return GridDensity(lp - lp.max(), self.gx0 - pad, self.gy0 - pad).cropped()

    def cropped(self, nats: float = CROP_NATS) -> GridDensity:
        """The same density in the smallest window holding every cell within ``nats`` of the peak."""
        keep = self.lp >= self.lp.max() - nats
        rows = np.flatnonzero(keep.any(axis=1))
        cols = np.flatnonzero(keep.any(axis=0))
        if len(rows) == 0:
            return self
        r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        lp = np.where(keep[r0:r1, c0:c1], self.lp[r0:r1, c0:c1], -np.inf)
        return GridDensity(np.ascontiguousarray(lp), self.gx0 + c0, self.gy0 + r0)
