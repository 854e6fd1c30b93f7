"""Terrain: ground height [m, model datum] at local east/north positions [m].

Three sources, in the order :func:`shadowmatch.worker.loaders.load_model` prefers them:

1. a DEM raster (``dem=``): an ESRI ASCII grid ``.asc`` (read here, no dependency; CRS from a ``.prj``
   beside it or the model's CRS) or any raster rasterio reads (GeoTIFF …; rasterio is optional and a
   clear error says so when it is missing) — :class:`GridTerrain`, bilinear, nearest cell at the edges;
2. a constant (``ground_h_m=``) — :class:`shadowmatch.worker.model.ConstantTerrain`;
3. ground points the model carries (CityJSON/CityGML ``GroundSurface`` vertices, ``TINRelief``,
   building bases of meshes) — :class:`PointTerrain`: a TIN (linear interpolation on the Delaunay
   triangulation, scipy) inside their convex hull, nearest point outside;
4. else flat 0 m, with a logged note.

Every class implements the :class:`shadowmatch.worker.model.Terrain` protocol.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.crs import to_projected
from shadowmatch.core.errors import ModelError
from shadowmatch.core.geodesy import enu_to_geodetic

__all__ = ["GridTerrain", "PointTerrain", "read_ascii_grid", "read_dem"]

log = logging.getLogger("shadowmatch.worker.terrain")



@dataclass
class PointTerrain:
    """TIN over scattered ground points (east, north, h) [m]; nearest point outside their hull.

    ``points_m``: (k, 3) float64. Points closer than 1 cm horizontally are merged (mean height).
    With fewer than 3 non-collinear points the nearest point's height is used everywhere.
    """

    points_m: F64
    _lin: Any = field(init=False, repr=False, default=None)
    _near: Any = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

        p = np.asarray(self.points_m, dtype=np.float64).reshape(-1, 3)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p) == 0:
            raise ModelError("terrain: no finite ground points (need at least one (east, north, h) point)")
        key = np.round(p[:, :2] * 100.0).astype(np.int64)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        h = np.bincount(inv, weights=p[:, 2]) / np.bincount(inv)
        xy = np.zeros((len(uniq), 2))
        np.add.at(xy, inv, p[:, :2])
        xy /= np.bincount(inv)[:, None]
        self.points_m = np.column_stack([xy, h])
        self._near = NearestNDInterpolator(xy, h)
        if len(xy) >= 3:
            try:
                self._lin = LinearNDInterpolator(xy, h)
            except Exception:  # collinear points: qhull cannot triangulate
                self._lin = None

    def __getstate__(self) -> dict[str, Any]:  # pickle the points only; the interpolators are rebuilt
        return {"points_m": self.points_m}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.points_m = state["points_m"]
        self.__post_init__()

    def height_at(self, east_m: F64, north_m: F64) -> F64:
        """Ground height [m] at (east, north) [m]; any matching shapes; returns float64 of that shape."""
        e = np.asarray(east_m, dtype=np.float64)
        n = np.asarray(north_m, dtype=np.float64)
        e, n = np.broadcast_arrays(e, n)
        pts = np.column_stack([e.reshape(-1), n.reshape(-1)])
        out = np.full(len(pts), np.nan)
        if self._lin is not None:
            out = np.asarray(self._lin(pts), dtype=np.float64).reshape(-1)
        miss = ~np.isfinite(out)
        if miss.any():
            out[miss] = np.asarray(self._near(pts[miss]), dtype=np.float64).reshape(-1)
        return out.reshape(e.shape)


@dataclass
class GridTerrain:
    """A regular height grid in some CRS, sampled bilinearly at local east/north positions.

    ``h_m``: (nrows, ncols) float64, row 0 = north edge; NaN = no data (filled with the nearest valid
    cell on load). Cell centres: x = ``x0 + (j + 0.5) * dx``, y = ``y_top - (i + 0.5) * dy`` in ``crs``.
    ``origin_lat_deg``/``origin_lon_deg``: the local frame the queries are in.
    """

    h_m: F64
    x0: float
    y_top: float
    dx: float
    dy: float
    crs: str
    origin_lat_deg: float = 0.0
    origin_lon_deg: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        h = np.asarray(self.h_m, dtype=np.float64)
        bad = ~np.isfinite(h)
        if bad.all():
            raise ModelError(f"{self.source}: DEM holds no valid heights (all cells are no-data)")
        if bad.any():
            from scipy.ndimage import distance_transform_edt

            idx = distance_transform_edt(bad, return_distances=False, return_indices=True)
            h = h[tuple(idx)]
        self.h_m = h

    def with_origin(self, lat0_deg: float, lon0_deg: float) -> GridTerrain:
        return GridTerrain(
            self.h_m, self.x0, self.y_top, self.dx, self.dy, self.crs, lat0_deg, lon0_deg, self.source
        )

    def height_at(self, east_m: F64, north_m: F64) -> F64:
        """Ground height [m] at (east, north) [m] of the local frame (bilinear; clamped at the edges)."""
        e = np.asarray(east_m, dtype=np.float64)
        n = np.asarray(north_m, dtype=np.float64)
        e, n = np.broadcast_arrays(e, n)
        lat, lon, _ = enu_to_geodetic(e.reshape(-1), n.reshape(-1), 0.0, self.origin_lat_deg, self.origin_lon_deg, 0.0)
        if self.crs in ("EPSG:4326", "OGC:CRS84"):
            x, y = lon, lat
        else:
            x, y = to_projected(self.crs, lon, lat)
        nrows, ncols = self.h_m.shape
        fj = (np.asarray(x) - self.x0) / self.dx - 0.5
        fi = (self.y_top - np.asarray(y)) / self.dy - 0.5
        fj = np.clip(fj, 0.0, ncols - 1.0)
        fi = np.clip(fi, 0.0, nrows - 1.0)
        j0 = np.minimum(np.floor(fj).astype(np.int64), max(ncols - 2, 0))
        i0 = np.minimum(np.floor(fi).astype(np.int64), max(nrows - 2, 0))
        j1 = np.minimum(j0 + 1, ncols - 1)
        i1 = np.minimum(i0 + 1, nrows - 1)
        tj = fj - j0
        ti = fi - i0
        h = self.h_m
        top = h[i0, j0] * (1 - tj) + h[i0, j1] * tj
        bot = h[i1, j0] * (1 - tj) + h[i1, j1] * tj
        return np.asarray(top * (1 - ti) + bot * ti, dtype=np.float64).reshape(e.shape)


def read_ascii_grid(path: str | Path, crs: str | None = None) -> GridTerrain:
    """Read an ESRI ASCII grid (``ncols``, ``nrows``, ``xllcorner``/``xllcenter``, ``yllcorner``/
    ``yllcenter``, ``cellsize`` or ``dx``/``dy``, optional ``NODATA_value``, then rows north to south).

    CRS: ``crs`` if given, else a ``.prj`` file beside it (WKT), else :class:`ModelError`.
    """
    from shadowmatch.worker.loaders.common import normalise_crs

    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"{p}: cannot read the ASCII grid: {exc}") from None
    head: dict[str, float] = {}
    i = 0
    keys = {"ncols", "nrows", "xllcorner", "xllcenter", "yllcorner", "yllcenter", "cellsize", "dx", "dy", "nodata_value"}
    while i < len(lines):
        parts = lines[i].split()
        if len(parts) == 2 and parts[0].lower() in keys:
            try:
                head[parts[0].lower()] = float(parts[1])
            except ValueError:
                raise ModelError(f"{p}: line {i + 1}: header value {parts[1]!r} is not a number") from None
            i += 1
        else:
            break
    for k in ("ncols", "nrows"):
        if k not in head:
            raise ModelError(f"{p}: ASCII grid header lacks {k!r} (valid header: ncols, nrows, xllcorner, yllcorner, cellsize)")
    dx = head.get("dx", head.get("cellsize"))
    dy = head.get("dy", head.get("cellsize"))
    if dx is None or dy is None or dx <= 0 or dy <= 0:
        raise ModelError(f"{p}: ASCII grid header needs a positive 'cellsize' (or 'dx' and 'dy')")
    ncols, nrows = int(head["ncols"]), int(head["nrows"])
    try:
        vals = np.array(" ".join(lines[i:]).split(), dtype=np.float64)
    except ValueError as exc:
        raise ModelError(f"{p}: ASCII grid body holds a non-numeric value: {exc}") from None
    if vals.size != ncols * nrows:
        raise ModelError(f"{p}: ASCII grid body has {vals.size} values, the header says {nrows} × {ncols} = {nrows * ncols}")
    h = vals.reshape(nrows, ncols)
    if "nodata_value" in head:
        h[h == head["nodata_value"]] = np.nan
    def lower_left(axis: str, step: float) -> float:
        """The grid's lower-left corner on ``axis`` ('x' or 'y') from its ``*llcorner`` or ``*llcenter``."""
        if f"{axis}llcenter" in head:
            return float(head[f"{axis}llcenter"] - step / 2)
        if f"{axis}llcorner" in head:
            return float(head[f"{axis}llcorner"])
        raise ModelError(f"{p}: ASCII grid header lacks '{axis}llcorner' or '{axis}llcenter'")

    x0, y0 = lower_left("x", dx), lower_left("y", dy)
    if crs is None:
        prj = p.with_suffix(".prj")
        if prj.exists():
            from pyproj import CRS

            try:
                crs = CRS.from_wkt(prj.read_text()).to_string()
            except Exception as exc:
                raise ModelError(f"{prj}: cannot read the CRS (WKT) of the ASCII grid: {exc}") from None
        else:
            raise ModelError(f"{p}: no CRS for the ASCII grid: put a .prj beside it or pass its CRS (e.g. EPSG:28992)")
    crs = normalise_crs(crs, path=p)
    return GridTerrain(h, x0, y0 + nrows * dy, dx, dy, crs, source=str(p))


def read_dem(path: str | Path, crs: str | None = None) -> GridTerrain:
    """A DEM raster: ``.asc`` natively, anything else through rasterio (optional dependency)."""
    p = Path(path)
    if not p.exists():
        raise ModelError(f"{p}: DEM file does not exist")
    if p.suffix.lower() == ".asc":
        return read_ascii_grid(p, crs)
    try:
        import rasterio
    except ImportError:
        raise ModelError(
            f"{p}: reading this DEM needs rasterio, which is not installed (pip install rasterio), "
            "or convert it to an ESRI ASCII grid (.asc), which needs nothing"
        ) from None
    from shadowmatch.worker.loaders.common import normalise_crs

    with rasterio.open(p) as ds:  # pragma: no cover - rasterio is optional and not installed here
        h = ds.read(1).astype(np.float64)
        if ds.nodata is not None:
            h[h == ds.nodata] = np.nan
        t = ds.transform
        if abs(t.b) > 1e-12 or abs(t.d) > 1e-12:
            raise ModelError(f"{p}: rotated DEM rasters are not supported (transform {t})")
        src_crs = crs or (ds.crs.to_string() if ds.crs else None)
        if src_crs is None:
            raise ModelError(f"{p}: the DEM declares no CRS; pass it (e.g. EPSG:28992)")
        return GridTerrain(h, t.c, t.f, t.a, -t.e, normalise_crs(src_crs, path=p), source=str(p))
