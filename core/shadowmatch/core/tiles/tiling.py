"""Tile math: which tiles cover an area, and where each tile's grid points are.

Addressing is Web Mercator z/x/y at one fixed zoom per archive (the XYZ scheme of web maps, y = 0 at
the north edge). Each tile is an N × N grid of candidate points at the pixel centres of an N-pixel
tile: point (row, col) sits at the centre of pixel (col, row), row 0 at the north edge, col 0 at the
west edge. Points are numbered row-major: ``index = row * N + col``.

Each tile has its own local frame, used by the tile format: east, north, up [m] about the tile's
centre (lat_c, lon_c) at height 0 of the model's vertical datum. Grid north is true north.
Web Mercator is conformal on the sphere but not on the ellipsoid, so east-west and north-south spacing
differ slightly (0.6 % at 22° N); both are given.

A client computes the tiles of a bounding box from these functions alone, without asking a server.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shadowmatch.core.errors import GeodesyError, InputError
from shadowmatch.core.geodesy import geodetic_to_enu

__all__ = [
    "MAX_LAT_DEG",
    "TileId",
    "TileScheme",
]

MAX_LAT_DEG = 85.05112877980659
"""Web Mercator's latitude limit [deg]: tiles cannot reach the poles."""
_WORLD_M = 2.0 * math.pi * 6378137.0


class TileId(NamedTuple):
    """A Web Mercator tile: zoom ``z``, column ``x`` (from the west), row ``y`` (from the north)."""

    z: int
    x: int
    y: int

    def __str__(self) -> str:
        return f"{self.z}/{self.x}/{self.y}"

    @classmethod
    def parse(cls, text: str) -> TileId:
        """Parse ``"z/x/y"``; raises :class:`InputError` with the valid form."""
        try:
            z, x, y = (int(p) for p in text.strip().split("/"))
        except ValueError:
            raise InputError(f"tile id must look like 'z/x/y' with integers, got {text!r}") from None
        return cls.checked(z, x, y)

    @classmethod
    def checked(cls, z: int, x: int, y: int) -> TileId:
        """A tile id after checking 0 ≤ z ≤ 30 and 0 ≤ x, y < 2**z."""
        if not 0 <= z <= 30:
            raise InputError(f"zoom must be in [0, 30], got {z}")
        n = 1 << z
        if not (0 <= x < n and 0 <= y < n):
            raise InputError(f"tile x and y must be in [0, {n - 1}] at zoom {z}, got x={x}, y={y}")
        return cls(z, x, y)


def _check_lat(lat: NDArray[np.float64]) -> None:
    if not np.all(np.isfinite(lat)):
        raise GeodesyError("latitude must be a finite number")
    if np.any(np.abs(lat) >= MAX_LAT_DEG):
        raise GeodesyError(
            f"latitude must be within ±{MAX_LAT_DEG:.4f} deg (Web Mercator tiles do not reach the poles)"
        )


def _check_lon(lon: NDArray[np.float64]) -> None:
    if not np.all(np.isfinite(lon)):
        raise GeodesyError("longitude must be a finite number")
    if np.any((lon < -180.0) | (lon > 180.0)):
        raise GeodesyError("longitude must be in [-180, 180] deg")


@dataclass(frozen=True)
class TileScheme:
    """The grid of one archive: Web Mercator ``zoom`` and ``points_per_side`` points per tile side."""

    zoom: int
    points_per_side: int

    def __post_init__(self) -> None:
        if not 1 <= self.zoom <= 26:
            raise InputError(f"zoom must be in [1, 26], got {self.zoom}")
        if not 2 <= self.points_per_side <= 1024:
            raise InputError(f"points_per_side must be in [2, 1024], got {self.points_per_side}")

    # --- construction -----------------------------------------------------------------------
    @classmethod
    def for_spacing(cls, spacing_m: float, lat_deg: float, target_points: int = 64) -> TileScheme:
        """The scheme whose grid spacing at ``lat_deg`` is closest to ``spacing_m`` [m], with
        tiles of about ``target_points`` points per side."""
        if not (math.isfinite(spacing_m) and 0.05 <= spacing_m <= 1000.0):
            raise InputError(f"grid spacing must be in [0.05, 1000] m, got {spacing_m!r}")
        _check_lat(np.asarray(lat_deg, dtype=np.float64))
        ground_world_m = _WORLD_M * math.cos(math.radians(lat_deg))
        zoom = round(math.log2(ground_world_m / (target_points * spacing_m)))
        zoom = min(26, max(1, zoom))
        n = max(2, min(1024, round(ground_world_m / (1 << zoom) / spacing_m)))
        return cls(zoom, n)

    # --- global pixel coordinates (one pixel = one grid point) ---------------------------------
    @property
    def world_pixels(self) -> int:
        """Grid points along the equator at this zoom."""
        return (1 << self.zoom) * self.points_per_side

    def lonlat_to_pixel(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Fractional global pixel coordinates (px from the west, py from the north)."""
        lon = np.asarray(lon_deg, dtype=np.float64)
        lat = np.asarray(lat_deg, dtype=np.float64)
        _check_lon(lon)
        _check_lat(lat)
        w = float(self.world_pixels)
        px = (lon + 180.0) / 360.0 * w
        lat_r = np.radians(lat)
        py = (1.0 - np.log(np.tan(lat_r) + 1.0 / np.cos(lat_r)) / math.pi) / 2.0 * w
        return px, py

    def pixel_to_lonlat(self, px: ArrayLike, py: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Longitude and latitude [deg] of fractional global pixel coordinates."""
        w = float(self.world_pixels)
        lon = np.asarray(px, dtype=np.float64) / w * 360.0 - 180.0
        t = math.pi * (1.0 - 2.0 * np.asarray(py, dtype=np.float64) / w)
        lat = np.degrees(np.arctan(np.sinh(t)))
        return lon, lat

    # --- tiles ---------------------------------------------------------------------------------
    def check_tile(self, tile: TileId) -> TileId:
        """``tile`` as a TileId after checking it belongs to this scheme's zoom and range."""
        t = TileId.checked(int(tile[0]), int(tile[1]), int(tile[2]))
        if t.z != self.zoom:
            raise InputError(f"tile {t} has zoom {t.z}, but this archive's tiles are at zoom {self.zoom}")
        return t

    def tile_bounds(self, tile: TileId) -> tuple[float, float, float, float]:
        """(min_lon, min_lat, max_lon, max_lat) [deg] of the tile's edges."""
        t = self.check_tile(tile)
        n = self.points_per_side
        lon0, lat1 = self.pixel_to_lonlat(t.x * n, t.y * n)
        lon1, lat0 = self.pixel_to_lonlat((t.x + 1) * n, (t.y + 1) * n)
        return float(lon0), float(lat0), float(lon1), float(lat1)

    def tile_center(self, tile: TileId) -> tuple[float, float]:
        """(lon, lat) [deg] of the tile's centre: the origin of its local frame."""
        t = self.check_tile(tile)
        n = self.points_per_side
        lon, lat = self.pixel_to_lonlat((t.x + 0.5) * n, (t.y + 0.5) * n)
        return float(lon), float(lat)

    def tiles_for_bbox(
        self, min_lon: float, min_lat: float, max_lon: float, max_lat: float, *, max_tiles: int | None = None
    ) -> list[TileId]:
        """Every tile whose area intersects the bounding box, sorted by (y, x).

        A box that crosses the antimeridian (``min_lon > max_lon``) is rejected: split it in two.
        """
        lo = np.array([min_lon, max_lon], dtype=np.float64)
        la = np.array([min_lat, max_lat], dtype=np.float64)
        _check_lon(lo)
        _check_lat(la)
        if min_lon > max_lon:
            raise GeodesyError(
                f"bbox min_lon {min_lon} > max_lon {max_lon}: boxes across the antimeridian are not "
                "supported; split the box at ±180°"
            )
        if min_lat > max_lat:
            raise GeodesyError(f"bbox min_lat {min_lat} > max_lat {max_lat}")
        n = self.points_per_side
        px, py = self.lonlat_to_pixel(lo, la[::-1])
        last = (1 << self.zoom) - 1
        x0, x1 = (min(last, math.floor(v / n)) for v in px)
        y0, y1 = (min(last, math.floor(v / n)) for v in py)
        count = (x1 - x0 + 1) * (y1 - y0 + 1)
        if max_tiles is not None and count > max_tiles:
            raise InputError(f"the bbox covers {count} tiles, more than the limit of {max_tiles}")
        return [TileId(self.zoom, x, y) for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]

    # --- grid points ---------------------------------------------------------------------------
    def point_lonlat(self, tile: TileId) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(lon, lat) [deg] of the tile's grid points, each of shape (N*N,), row-major from the NW."""
        t = self.check_tile(tile)
        n = self.points_per_side
        cols = np.arange(n, dtype=np.float64) + 0.5
        px = t.x * n + np.tile(cols, n)
        py = t.y * n + np.repeat(cols, n)
        return self.pixel_to_lonlat(px, py)

    def point_positions(
        self, tile: TileId
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(lon, lat, east, north) of the tile's grid points, each (N*N,), row-major from the NW:
        lon/lat [deg] and east/north [m] in the tile's local frame.

        This is the one definition of where a grid point is; the worker and the tile decoder both
        use it.
        """
        # Separable: longitude depends on the column only, latitude on the row only, so the
        # transcendental functions run on N values each and broadcast (the same operations on the same
        # numbers as over all N² points: bit-identical, tested, and 3-4x faster).
        t = self.check_tile(tile)
        k = self.points_per_side
        cells = np.arange(k, dtype=np.float64) + 0.5
        lon_col, lat_row = self.pixel_to_lonlat(t.x * k + cells, t.y * k + cells)
        lon_c, lat_c = self.tile_center(t)
        e, n, _ = geodetic_to_enu(lat_row[:, None], lon_col[None, :], 0.0, lat_c, lon_c, 0.0)
        return np.tile(lon_col, k), np.repeat(lat_row, k), e.reshape(-1), n.reshape(-1)

    def point_enu(self, tile: TileId) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(east, north) [m] of the tile's grid points in the tile's local frame, shapes (N*N,)."""
        _, _, e, n = self.point_positions(tile)
        return e, n

    def spacing_m(self, tile: TileId) -> tuple[float, float]:
        """(east-west, north-south) spacing [m] between neighbouring grid points at the tile centre."""
        e, n = self.point_enu(tile)
        k = self.points_per_side
        c = (k // 2) * k + k // 2
        return float(e[c] - e[c - 1]), float(n[c - k] - n[c])

    def nearest_point(self, lon_deg: float, lat_deg: float) -> tuple[TileId, int]:
        """The tile and the row-major point index of the grid point nearest to (lon, lat)."""
        px, py = self.lonlat_to_pixel(lon_deg, lat_deg)
        n = self.points_per_side
        last = self.world_pixels - 1
        gx = min(last, math.floor(float(px)))
        gy = min(last, math.floor(float(py)))
        tile = TileId(self.zoom, gx // n, gy // n)
        return tile, (gy % n) * n + (gx % n)
