"""CityJSON 1.0 / 1.1 / 2.0 (and CityJSON Lines, ``.city.jsonl``), LoD1 and LoD2.

* vertices: integers × ``transform.scale`` + ``transform.translate`` (or plain reals without transform);
* CRS: ``metadata.referenceSystem`` (``urn:ogc:def:crs:EPSG::7415``, ``https://www.opengis.net/def/crs/
  EPSG/0/7415``, ``EPSG:7415``); a file without one needs ``crs=`` (``--crs``), else :class:`ModelError`;
  heights as the CRS says (EPSG:7415 = RD New + NAP height: MSL-like; a 2D CRS such as EPSG:2056 does
  not declare the height datum: 'unknown', in practice the national MSL-like heights);
* geometry types Solid, MultiSolid, CompositeSolid, MultiSurface, CompositeSurface and
  GeometryInstance (``geometry-templates``: template vertices × ``transformationMatrix`` + the
  reference point);
* semantics: ``GroundSurface`` polygons become the footprint and terrain points; the others (Roof,
  Wall, …) are kept as mesh surfaces;
* objects of the given ``types`` (default Building and BuildingPart: each object with geometry is one
  building; a part keeps its parent's id in ``attributes['parent']``); ``TINRelief`` objects give terrain
  points; other types are ignored (counted in the log);
* LoD: per object the highest available, or the highest not above ``lod`` (fallback: its lowest);
  LoD < 2 geometry that is an extruded footprint becomes a prism, everything else a triangulated mesh.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.common import (
    RawBuilding,
    RawFile,
    RawSurface,
    crs_height_datum,
    normalise_crs,
    parse_json,
)

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["READERS", "CityJSONReader", "pick_lod", "read_cityjson"]

log = logging.getLogger("shadowmatch.worker.loaders")

_SOLIDS = ("Solid",)
_MULTISOLIDS = ("MultiSolid", "CompositeSolid")
_SURFACES = ("MultiSurface", "CompositeSurface")


def _lod_value(g: dict[str, Any]) -> float:
    try:
        return float(g.get("lod", 0))
    except (TypeError, ValueError):
        return 0.0


def pick_lod(lods: list[float], lod: str | None) -> tuple[int, bool]:
    """Index of the LoD to use among ``lods`` and whether it is a fallback (none ≤ ``lod`` existed)."""
    order = sorted(range(len(lods)), key=lambda i: lods[i])
    if lod is None:
        return order[-1], False
    try:
        want = float(lod)
    except ValueError:
        raise ModelError(f"LoD {lod!r} is not valid (valid: a number such as 1, 1.2, 2, 2.2)") from None
    ok = [i for i in order if lods[i] <= want + 1e-9]
    if ok:
        return ok[-1], False
    return order[0], True


def _load_doc(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The CityJSON document and, for CityJSON Lines, the features that follow it."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"{path}: cannot read: {exc}") from None
    if path.suffix.lower() == ".jsonl":
        lines = [ln for ln in data.splitlines() if ln.strip()]
        docs = []
        for i, ln in enumerate(lines):
            try:
                docs.append(json.loads(ln))
            except json.JSONDecodeError as exc:
                if i == 0 and len(lines) > 1:
                    break  # not JSON Lines after all
                raise ModelError(f"{path}: line {i + 1}: not valid JSON: {exc}") from None
            except RecursionError:
                raise ModelError(f"{path}: line {i + 1}: its JSON nests deeper than it can be read") from None
        else:
            if docs and isinstance(docs[0], dict) and docs[0].get("type") == "CityJSON" and len(docs) > 1:
                return docs[0], docs[1:]
    doc = parse_json(path, data)
    if not isinstance(doc, dict) or doc.get("type") not in ("CityJSON", "CityJSONFeature"):
        t = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise ModelError(f"{path}: not a CityJSON document (type {t!r}, expected 'CityJSON')")
    return doc, []


def _vertices(path: Path, verts: Any, transform: dict[str, Any] | None, what: str) -> F64:
    try:
        v = np.asarray(verts, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError(f"{path}: {what}: vertices are not a list of [x, y, z] numbers") from None
    if v.size == 0:
        return np.zeros((0, 3))
    if v.ndim != 2 or v.shape[1] != 3:
        raise ModelError(f"{path}: {what}: vertices have shape {v.shape}, expected (n, 3)")
    if transform:
        try:
            s = np.asarray(transform["scale"], dtype=np.float64).reshape(3)
            t = np.asarray(transform["translate"], dtype=np.float64).reshape(3)
        except (KeyError, TypeError, ValueError):
            raise ModelError(f"{path}: 'transform' needs 'scale' and 'translate', 3 numbers each") from None
        v = v * s + t
    return v


def _surfaces_of(geom: dict[str, Any]) -> list[tuple[list[list[int]], Any]]:
    """(rings, semantic index) for every surface of a geometry, any type."""
    t = geom.get("type")
    b = geom.get("boundaries")
    sem = geom.get("semantics") or {}
    vals = sem.get("values")
    out: list[tuple[list[list[int]], Any]] = []
    if not isinstance(b, list):
        raise ValueError("'boundaries' is not a list")

    def get(v: Any, *idx: int) -> Any:
        for i in idx:
            if not isinstance(v, list) or i >= len(v):
                return None
            v = v[i]
        return v

    if t in _SURFACES:
        for si, surf in enumerate(b):
            out.append((surf, get(vals, si)))
    elif t in _SOLIDS:
        for shi, shell in enumerate(b):
            for si, surf in enumerate(shell):
                out.append((surf, get(vals, shi, si)))
    elif t in _MULTISOLIDS:
        for so, solid in enumerate(b):
            for shi, shell in enumerate(solid):
                for si, surf in enumerate(shell):
                    out.append((surf, get(vals, so, shi, si)))
    else:
        raise ValueError(f"geometry type {t!r} is not supported (valid: MultiSurface, CompositeSurface, Solid, MultiSolid, CompositeSolid, GeometryInstance)")
    return out


def read_cityjson(
    path: Path, *, crs: str | None = None, lod: str | None = None, types: tuple[str, ...] = ("Building", "BuildingPart")
) -> RawFile:
    """Parse a CityJSON file into a :class:`RawFile` (coordinates in its CRS)."""
    doc, features = _load_doc(path)
    use = _file_crs(path, doc, crs)
    datum, note = crs_height_datum(use)
    raw = RawFile(path=path, crs=use, height_datum=datum)
    raw.notes.append(f"{path.name}: {note}")
    version = str(doc.get("version", "?"))
    if not version.startswith(("1.", "2.")):
        log.warning("%s: CityJSON version %s not known; reading it like 2.0", path, version)

    transform = doc.get("transform")
    templates = doc.get("geometry-templates") or {}
    tverts = _vertices(path, templates.get("vertices-templates", []), None, "geometry-templates") if templates else None
    tgeoms = templates.get("templates", []) if templates else []
    n_fallback = 0
    for objs, verts in _object_chunks(path, doc, features, transform):
        for oid, obj in objs.items():
            n_fallback += _read_object(raw, path, oid, obj, verts, (tverts, tgeoms), lod, types)
    if n_fallback:
        raw.notes.append(f"{path.name}: {n_fallback} objects have no LoD ≤ {lod}: used their lowest")
    return raw


def _file_crs(path: Path, doc: dict[str, Any], crs: str | None) -> str:
    """The CRS to read the file in: ``crs`` (a warning when the file declares another), else its
    ``metadata.referenceSystem``; :class:`ModelError` without either."""
    declared = None
    md: dict[str, Any] = doc["metadata"] if isinstance(doc.get("metadata"), dict) else {}
    if md.get("referenceSystem"):
        declared = normalise_crs(md["referenceSystem"], path=path, what="metadata.referenceSystem")
    if crs is not None:
        use = normalise_crs(crs, path=path, what="--crs")
        if declared and declared != use:
            log.warning("%s: declares CRS %s; using %s as requested", path, declared, use)
        return use
    if declared:
        return declared
    raise ModelError(
        f"{path}: the CityJSON file declares no CRS (metadata.referenceSystem is missing); pass one with "
        "--crs / crs=, e.g. EPSG:28992 (Dutch RD New) or EPSG:7415 (RD New + NAP height)"
    )


def _object_chunks(
    path: Path, doc: dict[str, Any], features: list[dict[str, Any]], transform: Any
) -> list[tuple[dict[str, Any], F64]]:
    """(CityObjects, their vertices) of the document and of every CityJSON Lines feature after it."""
    chunks: list[tuple[dict[str, Any], F64]] = []
    v = _vertices(path, doc.get("vertices", []), transform, "vertices")
    if doc.get("type") == "CityJSONFeature":
        chunks.append((doc.get("CityObjects", {}), v))
    else:
        if not isinstance(doc.get("CityObjects"), dict):
            raise ModelError(f"{path}: 'CityObjects' is missing or not an object")
        chunks.append((doc["CityObjects"], v))
    for k, feat in enumerate(features):
        if not isinstance(feat, dict) or not isinstance(feat.get("CityObjects"), dict):
            raise ModelError(f"{path}: line {k + 2}: not a CityJSONFeature with 'CityObjects'")
        chunks.append((feat["CityObjects"], _vertices(path, feat.get("vertices", []), transform, f"line {k + 2}")))
    return chunks


def _read_object(
    raw: RawFile,
    path: Path,
    oid: str,
    obj: Any,
    verts: F64,
    templates: tuple[F64 | None, list[Any]],
    lod: str | None,
    types: tuple[str, ...],
) -> bool:
    """Add one CityObject to ``raw``: a building of ``types`` (its geometry at the chosen LoD), terrain
    points of a ``TINRelief``, or an ignored object (counted). True if it had no LoD ≤ ``lod`` (its
    lowest was used)."""
    feature = f"CityObject {oid!r}"
    if not isinstance(obj, dict):
        raise ModelError(f"{path}: {feature}: not a JSON object")
    otype = obj.get("type", "?")
    geoms = [g for g in (obj.get("geometry") or []) if isinstance(g, dict)]
    is_relief = otype == "TINRelief"
    if otype not in types and not is_relief:
        raw.ignored[str(otype)] += 1
        return False
    if not geoms:
        return False  # e.g. a Building whose parts carry the geometry
    li, fb = pick_lod([_lod_value(g) for g in geoms], lod)
    geom = geoms[li]
    vv, surfaces, surf_sem, lod_used = _geometry(path, feature, geom, verts, templates)
    rsurfs = _raw_surfaces(raw, path, feature, surfaces, vv, surf_sem)
    if is_relief:
        raw.ground_arrays.extend(i for s in rsurfs for i in s.rings)
        return fb
    attrs: dict[str, Any] = {"type": otype, "lod": geom.get("lod") if geom.get("type") != "GeometryInstance" else lod_used}
    if obj.get("parents"):
        attrs["parent"] = obj["parents"][0]
    a = obj.get("attributes")
    if isinstance(a, dict):
        for key in ("measuredHeight", "roofType", "storeysAboveGround", "yearOfConstruction"):
            if key in a:
                attrs[key] = a[key]
    raw.buildings.append(
        RawBuilding(id=str(oid), kind="surfaces", surfaces=rsurfs, try_prism=lod_used < 2.0, attributes=attrs)
    )
    return fb


def _geometry(
    path: Path, feature: str, geom: dict[str, Any], verts: F64, templates: tuple[F64 | None, list[Any]]
) -> tuple[F64, list[tuple[list[list[int]], Any]], list[Any], float]:
    """(vertices, surfaces, semantic surfaces, LoD) of one geometry; a GeometryInstance is its template's
    vertices × ``transformationMatrix`` + the reference point."""
    tverts, tgeoms = templates
    surf_sem: list[dict[str, Any]] = (geom.get("semantics") or {}).get("surfaces") or []
    try:
        if geom.get("type") == "GeometryInstance":
            ti = int(geom["template"])
            if tverts is None or not (0 <= ti < len(tgeoms)):
                raise ValueError(f"template {ti} does not exist (the file has {len(tgeoms)} geometry templates)")
            m = np.asarray(geom.get("transformationMatrix", np.eye(4).ravel()), dtype=np.float64).reshape(4, 4)
            ref = verts[int(geom["boundaries"][0])]
            tg = tgeoms[ti]
            vv = (np.column_stack([tverts, np.ones(len(tverts))]) @ m.T)[:, :3] + ref
            surfaces = _surfaces_of(tg)
            surf_sem = (tg.get("semantics") or {}).get("surfaces") or []
            lod_used = _lod_value(tg)
        else:
            vv = verts
            surfaces = _surfaces_of(geom)
            lod_used = _lod_value(geom)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ModelError(f"{path}: {feature}: bad geometry: {exc}") from None
    return vv, surfaces, surf_sem, lod_used


def _ring_indices(ring: Any, n_vertices: int, path: Path, feature: str) -> Any:
    """A ring's vertex indices as int64, checked: a list of integers (not booleans, floats or strings)
    each in 0 … ``n_vertices`` − 1; else a :class:`ModelError` naming the file, object and value."""
    if not isinstance(ring, list):
        raise ModelError(f"{path}: {feature}: a ring is not a list of vertex indices: {str(ring)[:60]}")
    for i in ring:
        if type(i) is not int:
            raise ModelError(f"{path}: {feature}: vertex index {str(i)[:40]!r} is not an integer")
    if ring and (min(ring) < 0 or max(ring) >= n_vertices):
        bad = next(i for i in ring if not 0 <= i < n_vertices)
        raise ModelError(
            f"{path}: {feature}: vertex index {str(bad)[:40]} out of range (the file has {n_vertices} vertices)"
        )
    return np.asarray(ring, dtype=np.int64)


def _raw_surfaces(
    raw: RawFile, path: Path, feature: str, surfaces: list[tuple[list[list[int]], Any]], vv: F64, surf_sem: list[Any]
) -> list[RawSurface]:
    """The surfaces' rings registered in ``raw`` (empty surfaces skipped and counted), with their semantic
    type ('RoofSurface', …) when the geometry has one."""
    rsurfs: list[RawSurface] = []
    for rings, si in surfaces:
        if not isinstance(rings, list) or not rings:
            raw.skip("empty surface", feature)
            continue
        idxs = []
        for ring in rings:
            idxs.append(raw.add(vv[_ring_indices(ring, len(vv), path, feature)]))
        semantic = None
        if isinstance(si, int) and 0 <= si < len(surf_sem) and isinstance(surf_sem[si], dict):
            semantic = surf_sem[si].get("type")
        rsurfs.append(RawSurface(rings=idxs, semantic=semantic))
    return rsurfs


class CityJSONReader(ModelReader):
    """CityJSON 1.x/2.0 and CityJSON Lines: ``*.city.json``, ``*.cityjson``, or JSON that says ``"CityJSON"``."""

    name = "cityjson"
    suffixes = (".city.json", ".cityjson")
    description = "CityJSON (.json)"

    def sniff(self, head: bytes) -> bool:
        return head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{") and b'"CityJSON"' in head

    def sniff_json(self, doc: Any) -> bool:
        return isinstance(doc, dict) and doc.get("type") in ("CityJSON", "CityJSONFeature")

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_cityjson(path, crs=options.crs, lod=options.lod, types=options.types)


READERS = (CityJSONReader(),)
"""What this module registers (:mod:`.registry`)."""
