"""Shared machinery of the model loaders: the raw (source-CRS) representation, CRS handling, and the
conversion of everything into one local east/north/height frame.

A format parser (:mod:`.kml`, :mod:`.cityjson`, …) reads one file into a :class:`RawFile`: every
coordinate array it finds is registered once (``RawFile.add``, (k, 3) float64 x/y/z in the file's CRS)
and buildings refer to those arrays by index. :func:`convert_files` then transforms each file's arrays
in one vectorised pyproj call to lon/lat, picks the frame origin (default: the centre of the lon/lat
bounding box of all files) and maps lon/lat to local east/north [m] with
:func:`shadowmatch.core.geodesy.geodetic_to_enu` (a tangent plane at the origin, so azimuths are
true-north; meridian convergence of a projected CRS is handled by construction).

The vertical axis of the local frame is the height in the model's vertical datum (``height_datum``),
not the tangent-plane "up": the two differ by d²/(2R) (2 cm at 500 m, 0.8 m at 3.2 km from the
origin). Using datum heights keeps flat roofs flat and makes the earth-curvature error of a skymask
depend on the point-to-edge distance only (the same d²/(2R), ~0.002° of elevation at 500 m), wherever
the point lies in the model.
"""

from __future__ import annotations

import json
import logging
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.crs import to_lonlat
from shadowmatch.core.errors import ModelError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.worker.plausible import (
    MAX_FOOTPRINT_WIDTH_M,
    MAX_REPAIR_CROSSINGS,
    SKIP_COORDINATE,
    SKIP_FOOTPRINT,
    TangledRingError,
    crossings_exceed,
    lonlat_width_m,
)

__all__ = [
    "RawBuilding",
    "RawFile",
    "RawSurface",
    "crs_height_datum",
    "normalise_crs",
    "parse_json",
]

log = logging.getLogger("shadowmatch.worker.loaders")


@dataclass
class RawSurface:
    """One planar polygon of a surface model: ring indices into ``RawFile.arrays`` (exterior first)."""

    rings: list[int]
    semantic: str | None = None  # 'GroundSurface', 'RoofSurface', 'WallSurface', … or None


@dataclass
class RawBuilding:
    """A building before conversion, in the file's CRS.

    ``kind``:
      * ``'prism'``: ``footprints`` is a list of polygons, each a list of ring indices (exterior first);
        heights: ``roof_abs_m``/``base_abs_m`` (absolute, model datum) or ``roof_rel_m``/``base_rel_m``
        (above the terrain under the footprint); ``None`` where not given.
      * ``'surfaces'``: ``surfaces`` (planar polygons with semantics, CityJSON/CityGML); becomes a prism
        when ``try_prism`` and the geometry is an extruded footprint, else a triangulated mesh.
      * ``'mesh'``: ``mesh_array`` (index of a (n, 3) vertex array) and ``mesh_faces`` (m, 3) int64.
    """

    id: str
    kind: str
    footprints: list[list[int]] = field(default_factory=list)
    roof_abs_m: float | None = None
    base_abs_m: float | None = None
    roof_rel_m: float | None = None
    base_rel_m: float = 0.0
    surfaces: list[RawSurface] = field(default_factory=list)
    try_prism: bool = False
    mesh_array: int | None = None
    mesh_faces: I64 | None = None
    attributes: dict[str, Any] = field(default_factory=dict)


@dataclass
class RawFile:
    """Everything read from one file, in the file's CRS (``crs``; x/y in ``axis_order``, z = height)."""

    path: Path
    crs: str
    height_datum: str
    axis_order: str = "xy"  # 'xy' (x = east/lon first) or 'authority' (the CRS's own axis order: GML)
    arrays: list[F64] = field(default_factory=list)
    buildings: list[RawBuilding] = field(default_factory=list)
    ground_arrays: list[int] = field(default_factory=list)  # arrays holding terrain points
    skipped: Counter[str] = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)
    ignored: Counter[str] = field(default_factory=Counter)  # non-building objects, by type
    examples: dict[str, str] = field(default_factory=dict)  # problem -> first feature it hit
    prisms: Any = None  # a prisms.PrismTable: flat footprints with heights, as arrays (or None)

    def add(self, xyz: Any) -> int:
        """Register a (k, 3) (or (k, 2), z = NaN-free 0) coordinate array; return its index."""
        a = np.asarray(xyz, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] not in (2, 3):
            raise ModelError(f"{self.path}: internal: coordinate array of shape {a.shape}, expected (k, 3)")
        if a.shape[1] == 2:
            a = np.column_stack([a, np.zeros(len(a))])
        self.arrays.append(a)
        return len(self.arrays) - 1

    def skip(self, problem: str, feature: str) -> None:
        """Count one skipped polygon/feature under ``problem`` (reported in one warning per file)."""
        self.skipped[problem] += 1
        self.examples.setdefault(problem, feature)

    def error(self, feature: str, problem: str) -> ModelError:
        """A :class:`ModelError` naming this file, the feature and the problem."""
        return ModelError(f"{self.path}: feature {feature}: {problem}")


# --------------------------------------------------------------------------------------------------
# CRS handling

_EPSG_RE = re.compile(r"EPSG(?:/0/|:{1,2}|::|/)(?:[0-9.]*:)?(\d+)\s*$", re.IGNORECASE)


def normalise_crs(text: str, *, path: Path | str = "", what: str = "CRS") -> str:
    """``'EPSG:n'`` for the common spellings (``EPSG:7415``, ``urn:ogc:def:crs:EPSG::7415``,
    ``https://www.opengis.net/def/crs/EPSG/0/7415``, ``EPSG:28992``), else the text as pyproj reads it.

    Raises :class:`ModelError` naming ``path`` when pyproj cannot read it.
    """
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    t = str(text).strip()
    if t.upper() in ("CRS84", "OGC:CRS84") or t.endswith(("CRS84", "crs84")):
        return "OGC:CRS84"
    if "," in t and t.lower().startswith("urn:ogc:def:crs,"):  # compound URN: crs,crs:EPSG::28992,crs:EPSG::5709
        codes = re.findall(r"EPSG:[0-9.]*:(\d+)", t)
        if len(codes) == 2:
            try:
                c = CRS.from_user_input(f"EPSG:{codes[0]}+{codes[1]}")
                return c.to_string()
            except CRSError:
                pass
    m = _EPSG_RE.search(t)
    cand = f"EPSG:{m.group(1)}" if m else t
    try:
        CRS.from_user_input(cand)
    except CRSError as exc:
        raise ModelError(
            f"{path}: {what} {text!r} is not a coordinate reference system pyproj understands "
            f"(valid: e.g. EPSG:28992, EPSG:7415, urn:ogc:def:crs:EPSG::2056): {exc}"
        ) from None
    return cand


def crs_height_datum(crs: str) -> tuple[str, str]:
    """(datum, note) for a CRS's heights: 'msl' for a compound CRS with a gravity-related vertical part
    (e.g. EPSG:7415 = RD New + NAP height), 'ellipsoidal' for a 3D geographic CRS (EPSG:4979), else
    'unknown' (a 2D CRS says nothing about z; national models usually carry orthometric, MSL-like
    heights)."""
    from pyproj import CRS

    c = CRS.from_user_input(crs)
    if c.is_compound:
        vert = [s for s in c.sub_crs_list if s.is_vertical]
        name = vert[0].name if vert else "vertical part"
        return "msl", f"{crs}: heights in {name} (gravity-related, MSL-like)"
    if c.is_geographic and len(c.axis_info) == 3:
        return "ellipsoidal", f"{crs}: 3D geographic CRS, heights above the WGS84-like ellipsoid"
    return "unknown", f"{crs}: a 2D CRS; it does not say which height datum z is in (usually national MSL-like)"


def parse_json(path: Path, data: bytes) -> Any:
    """The JSON document ``data`` read from ``path``; :class:`ModelError` naming the file when it is not
    JSON."""
    try:
        return json.loads(data)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not valid JSON (truncated or corrupt?): {exc}") from None
    except UnicodeDecodeError as exc:
        raise ModelError(f"{path}: not UTF-8 text: {exc}") from None
    except RecursionError:
        raise ModelError(f"{path}: its JSON nests deeper than it can be read (arrays or objects nested some 1,000 "
                         "levels deep; a city model nests a few)") from None


def is_geographic(crs: str) -> bool:
    from pyproj import CRS

    return bool(CRS.from_user_input(crs).is_geographic)


# --------------------------------------------------------------------------------------------------
# conversion to the local frame


def _map_vertices(raw: RawFile, fn: Callable[[F64], F64]) -> None:
    """Replace every array of ``raw`` by ``fn`` of it, applied to all of the file's vertices at once
    ((n, 3) → (n, 3): one vectorised call per file)."""
    if raw.prisms is not None and len(raw.prisms):
        import shapely

        def fn2(xy: F64) -> F64:
            return fn(np.column_stack([xy, np.zeros(len(xy))]))[:, :2]

        raw.prisms.geoms = shapely.transform(raw.prisms.geoms, fn2)  # one call for all the table's vertices
    if not raw.arrays:
        return
    lens = [len(a) for a in raw.arrays]
    allp = fn(np.concatenate(raw.arrays, axis=0))
    raw.arrays = list(np.split(allp, np.cumsum(lens)[:-1]))


def file_to_lonlat(raw: RawFile) -> None:
    """Replace every array's x/y by lon/lat [deg] in place (z untouched), one pyproj call per file."""

    def convert(allp: F64) -> F64:
        if raw.crs in ("EPSG:4326", "OGC:CRS84") and raw.axis_order == "xy":
            lon, lat = allp[:, 0], allp[:, 1]
        else:
            with np.errstate(invalid="ignore"):
                lon, lat = to_lonlat(raw.crs, allp[:, 0], allp[:, 1], axis_order=raw.axis_order, strict=False)
        bad = ~(np.isfinite(lon) & np.isfinite(lat))
        lon = np.where(bad, np.nan, lon)
        lat = np.where(bad, np.nan, lat)
        return np.column_stack([lon, lat, allp[:, 2]])

    _map_vertices(raw, convert)


def building_arrays(rb: RawBuilding) -> list[int]:
    """Indices (into ``RawFile.arrays``) of every coordinate array a raw building uses."""
    out = [i for poly in rb.footprints for i in poly]
    out += [i for s in rb.surfaces for i in s.rings]
    if rb.mesh_array is not None:
        out.append(rb.mesh_array)
    return out


def drop_implausible_lonlat(raw: RawFile) -> None:
    """After :func:`file_to_lonlat`: buildings with a vertex outside the valid lon/lat range, or wider
    than :data:`~shadowmatch.worker.plausible.MAX_FOOTPRINT_WIDTH_M`, are skipped and counted (a wrong
    digit in one vertex), and their vertices blanked so that they do not move the frame's origin. When
    most of the file's vertices are out of range, the file is in another CRS: a :class:`ModelError`."""
    _drop_implausible_table(raw)
    if not raw.arrays:
        return
    allp = np.concatenate(raw.arrays, axis=0)
    fin = np.isfinite(allp[:, 0]) & np.isfinite(allp[:, 1])
    out = fin & ((np.abs(allp[:, 1]) > 90.0) | (np.abs(allp[:, 0]) > 180.0))
    n_out, n_fin = int(out.sum()), int(fin.sum())
    if n_out and 2 * n_out > n_fin:
        raise ModelError(
            f"{raw.path}: {n_out} of {n_fin} vertices are outside the valid lon/lat range after converting "
            f"from {raw.crs}: the file's coordinates are probably not in that CRS (pass the right one with --crs)"
        )
    keep: list[RawBuilding] = []
    for rb in raw.buildings:
        idx = building_arrays(rb)
        pts = np.concatenate([raw.arrays[i] for i in idx], axis=0) if idx else np.zeros((0, 3))
        if not np.isfinite(pts[:, :2]).all():
            keep.append(rb)  # reported as "NaN or infinite coordinate" after conversion
            continue
        problem = None
        if len(pts) and ((np.abs(pts[:, 1]) > 90.0).any() or (np.abs(pts[:, 0]) > 180.0).any()):
            problem = SKIP_COORDINATE
        elif lonlat_width_m(pts) > MAX_FOOTPRINT_WIDTH_M:
            problem = SKIP_FOOTPRINT
        if problem is None:
            keep.append(rb)
            continue
        raw.skip(problem, f"{rb.id!r}")
        for i in idx:
            raw.arrays[i] = np.full_like(raw.arrays[i], np.nan)
    raw.buildings = keep


def _drop_implausible_table(raw: RawFile) -> None:
    """:func:`drop_implausible_lonlat` for the rows of ``raw.prisms`` (by their bounds, vectorised)."""
    t = raw.prisms
    if t is None or not len(t):
        return
    import shapely

    b = np.full((len(t), 4), np.nan)
    has = ~shapely.is_missing(t.geoms)
    b[has] = shapely.bounds(t.geoms[has])
    fin = np.isfinite(b).all(axis=1)
    out = fin & ((np.abs(b[:, [1, 3]]) > 90.0).any(axis=1) | (np.abs(b[:, [0, 2]]) > 180.0).any(axis=1))
    n_out, n_fin = int(out.sum()), int(fin.sum())
    if n_out and 2 * n_out > n_fin:
        raise ModelError(
            f"{raw.path}: {n_out} of {n_fin} footprints are outside the valid lon/lat range after converting "
            f"from {raw.crs}: the file's coordinates are probably not in that CRS (pass the right one with --crs)"
        )
    lat_m = 111_195.0 * (b[:, 3] - b[:, 1])
    with np.errstate(invalid="ignore"):
        cos_lat = np.maximum(np.cos(np.radians(np.minimum(np.abs(b[:, 1]), np.abs(b[:, 3])))), 1e-6)
    wide = fin & ~out & (np.maximum(lat_m, 111_195.0 * (b[:, 2] - b[:, 0]) * cos_lat) > MAX_FOOTPRINT_WIDTH_M)
    drop = out | wide
    for why, mask in ((SKIP_COORDINATE, out), (SKIP_FOOTPRINT, wide)):
        if mask.any():
            raw.skipped[why] += int(mask.sum())
            raw.examples.setdefault(why, f"feature {t.names[int(np.argmax(mask))]}")
    if drop.any():
        raw.prisms = t.take(~drop)


def lonlat_bbox(files: list[RawFile]) -> tuple[float, float, float, float] | None:
    """(lon_min, lat_min, lon_max, lat_max) over every finite vertex, or None."""
    import shapely

    arrs = [a[:, :2] for raw in files for a in raw.arrays]
    for raw in files:
        if raw.prisms is not None and len(raw.prisms):
            g = raw.prisms.geoms[~shapely.is_missing(raw.prisms.geoms)]
            b = shapely.bounds(g)
            b = b[np.isfinite(b).all(axis=1)]
            if len(b):
                arrs.append(np.concatenate([b[:, :2], b[:, 2:]]))
    if not arrs:
        return None
    allp = np.concatenate(arrs, axis=0)
    allp = allp[np.isfinite(allp).all(axis=1)]
    if len(allp) == 0:
        return None
    lo = allp.min(axis=0)
    hi = allp.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def file_to_local(raw: RawFile, lat0_deg: float, lon0_deg: float) -> None:
    """Replace lon/lat by local east/north [m] about (lat0, lon0) in place; z stays the datum height."""

    def convert(allp: F64) -> F64:
        ok = np.isfinite(allp[:, 0]) & np.isfinite(allp[:, 1])
        if np.any(ok & (np.abs(allp[:, 1]) > 90.0)):
            raise ModelError(
                f"{raw.path}: latitudes outside [-90, 90] after converting from {raw.crs}: the file's coordinates "
                "are probably not in that CRS (pass the right one with --crs)"
            )
        e = np.full(len(allp), np.nan)
        n = np.full(len(allp), np.nan)
        if ok.any():
            ee, nn, _ = geodetic_to_enu(allp[ok, 1], allp[ok, 0], 0.0, lat0_deg, lon0_deg, 0.0)
            e[ok] = ee
            n[ok] = nn
        return np.column_stack([e, n, allp[:, 2]])

    _map_vertices(raw, convert)


# --------------------------------------------------------------------------------------------------
# small geometry helpers used after conversion


def ring_problem(ring: F64) -> str | None:
    """Why a ring (k, 3) [m] (closing vertex dropped) cannot bound a polygon, or None."""
    if not np.isfinite(ring).all():
        return "NaN or infinite coordinate"
    if len(ring) < 3:
        return "fewer than 3 distinct vertices"
    return None


def newell_normal(ring: F64) -> F64:
    """Newell's (unnormalised) normal of a (k, 3) ring; its length is twice the polygon's area."""
    if len(ring) < 3:
        return np.zeros(3)
    c = ring - ring[0]
    a, b = c[:-1], c[1:]
    with np.errstate(over="ignore", invalid="ignore"):  # absurd coordinates give a non-finite normal
        return _newell(a, b)


def _newell(a: F64, b: F64) -> F64:
    return np.array(
        [
            float(np.dot(a[:, 1], b[:, 2]) - np.dot(a[:, 2], b[:, 1])),
            float(np.dot(a[:, 2], b[:, 0]) - np.dot(a[:, 0], b[:, 2])),
            float(np.dot(a[:, 0], b[:, 1]) - np.dot(a[:, 1], b[:, 0])),
        ]
    )


def drop_closing(ring: F64) -> F64:
    """The ring without a repeated closing vertex and without consecutive duplicate vertices."""
    if len(ring) > 1:
        keep = np.empty(len(ring), dtype=bool)
        keep[0] = True
        with np.errstate(invalid="ignore"):  # inf - inf: NaN, which counts as different (the ring is refused later)
            keep[1:] = ~(np.abs(ring[1:] - ring[:-1]).max(axis=1) <= 1e-9)
            ring = ring[keep]
            if len(ring) > 1 and np.abs(ring[0] - ring[-1]).max() <= 1e-9:
                ring = ring[:-1]
    return ring


def polygon2d(rings: list[F64]) -> Any:
    """A shapely polygon (or the polygonal part of its repair) from (k, ≥2) rings [m]; None if empty.
    :class:`~shadowmatch.worker.plausible.TangledRingError` when an invalid ring crosses itself too often
    to repair at a bounded cost."""
    import shapely
    from shapely.geometry import MultiPolygon, Polygon

    ext = rings[0][:, :2]
    holes = [r[:, :2] for r in rings[1:] if len(r) >= 3]
    poly = Polygon(ext, holes)
    if not poly.is_valid:
        if any(crossings_exceed(r) for r in rings):
            raise TangledRingError(f"a ring crosses itself more than {MAX_REPAIR_CROSSINGS} times")
        poly = shapely.make_valid(poly)
        parts = [g for g in getattr(poly, "geoms", [poly]) if isinstance(g, Polygon | MultiPolygon)]
        if not parts:
            return None
        poly = shapely.union_all(parts)
    if poly.is_empty or poly.area <= 1e-6:
        return None
    return poly
