"""CityGML 1.0 / 2.0 buildings, LoD0 (footprint + ``measuredHeight``), LoD1 and LoD2, through lxml.

* ``bldg:Building`` and ``bldg:BuildingPart`` (each one building; a Building's geometry excludes its
  parts', which are read on their own, ``attributes['parent']`` naming the Building);
* geometry properties ``lodNSolid``, ``lodNMultiSurface``, ``lodNCompositeSurface``, ``lodNMultiSolid``,
  ``lodNGeometry`` and those under ``boundedBy/(Wall|Roof|Ground|…)Surface``; ``xlink:href`` references
  to polygons (``#id``) are resolved; polygons are ``gml:Polygon`` (exterior + interior rings) and
  ``gml:Triangle``; coordinates from ``gml:posList`` (with ``srsDimension``), ``gml:pos`` or GML 2
  ``gml:coordinates``;
* the semantic surface a polygon sits in (``GroundSurface``, ``RoofSurface``, …) is kept: ground
  polygons give the footprint and terrain points;
* ``lod0FootPrint`` with ``bldg:measuredHeight`` becomes a prism (base = the footprint's height);
* CRS: ``srsName`` (on the geometry, an ancestor or the ``gml:Envelope``), or ``crs=`` when missing;
  URN/URL forms (``urn:ogc:def:crs:EPSG::4326``) are read in the CRS's axis order (latitude first for
  EPSG:4326), the short ``EPSG:n`` form as x = easting/longitude first, as most software writes it.
* LoD per building: the highest available or the highest not above ``lod``.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.cityjson import pick_lod
from shadowmatch.worker.loaders.common import (
    RawBuilding,
    RawFile,
    RawSurface,
    crs_height_datum,
    normalise_crs,
)

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["READERS", "CityGMLReader", "read_citygml"]

log = logging.getLogger("shadowmatch.worker.loaders")

_GML_ID = "{http://www.opengis.net/gml}id"
_XLINK = "{http://www.w3.org/1999/xlink}href"
_LOD_RE = re.compile(r"^lod([0-4])(Solid|MultiSolid|MultiSurface|CompositeSurface|Geometry|FootPrint|RoofEdge)$")


def _local(tag: Any) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _gml_id(el: Any) -> str | None:
    v = el.get(_GML_ID)
    if v is None:
        for k, val in el.attrib.items():
            if k.endswith("}id") or k == "id":
                return str(val)
        return None
    return str(v)


def _srs_dim(el: Any) -> int | None:
    while el is not None:
        d = el.get("srsDimension")
        if d:
            try:
                return int(d)
            except ValueError:
                return None
        el = el.getparent()
    return None


def _ring_coords(lr: Any, path: Path, feature: str, default_dim: int) -> F64:
    """(k, 3) coordinates of a gml:LinearRing (posList, pos, or GML 2 coordinates)."""
    pos_list = [c for c in lr if _local(c.tag) == "posList"]
    try:
        if pos_list:
            pl = pos_list[0]
            dim = _srs_dim(pl) or default_dim
            vals = np.array((pl.text or "").split(), dtype=np.float64)
            if dim not in (2, 3) or vals.size % dim:
                raise ModelError(
                    f"{path}: {feature}: gml:posList holds {vals.size} numbers, not a multiple of srsDimension {dim}"
                )
            v = vals.reshape(-1, dim)
        else:
            pts = [c for c in lr if _local(c.tag) in ("pos", "coordinates", "pointProperty")]
            rows: list[list[float]] = []
            for c in pts:
                if _local(c.tag) == "coordinates":
                    for tup in (c.text or "").split():
                        rows.append([float(x) for x in tup.split(",")])
                elif _local(c.tag) == "pos":
                    rows.append([float(x) for x in (c.text or "").split()])
                else:
                    for p in c.iter():
                        if _local(p.tag) == "pos":
                            rows.append([float(x) for x in (p.text or "").split()])
            if not rows:
                raise ModelError(f"{path}: {feature}: a gml:LinearRing without gml:posList or gml:pos")
            dims = {len(r) for r in rows}
            if len(dims) != 1 or dims.pop() not in (2, 3):
                raise ModelError(f"{path}: {feature}: gml:pos entries must all have 2 or 3 numbers")
            v = np.asarray(rows, dtype=np.float64)
    except ValueError as exc:
        raise ModelError(f"{path}: {feature}: non-numeric coordinate in a gml ring: {exc}") from None
    if v.shape[1] == 2:
        v = np.column_stack([v, np.zeros(len(v))])
    return v


def _polygon_rings(poly: Any) -> list[Any]:
    """The LinearRing elements of a gml:Polygon / gml:Triangle, exterior first."""
    ext: list[Any] = []
    ints: list[Any] = []
    for c in poly:
        ln = _local(c.tag)
        if ln in ("exterior", "outerBoundaryIs"):
            ext.extend(r for r in c if _local(r.tag) == "LinearRing")
        elif ln in ("interior", "innerBoundaryIs"):
            ints.extend(r for r in c if _local(r.tag) == "LinearRing")
    return ext[:1] + ints


def _is_building(el: Any) -> bool:
    return _local(el.tag) in ("Building", "BuildingPart") and "building" in (el.tag or "").lower()


def _own_iter(b: Any) -> Any:
    """Descendants of building ``b`` that are not inside a nested BuildingPart."""
    stack = list(b)[::-1]
    while stack:
        el = stack.pop()
        if not isinstance(el.tag, str):
            continue
        if _is_building(el):
            continue
        yield el
        stack.extend(list(el)[::-1])


def _semantic(poly: Any, building: Any) -> str | None:
    el = poly.getparent()
    while el is not None and el is not building:
        ln = _local(el.tag)
        if ln.endswith("Surface") and ln not in ("MultiSurface", "CompositeSurface", "Surface", "OrientableSurface"):
            return ln
        el = el.getparent()
    return None


def read_citygml(path: Path, *, crs: str | None = None, lod: str | None = None) -> RawFile:
    """Parse a CityGML file into a :class:`RawFile` (coordinates in its CRS)."""
    root = _parse(path)
    ids: dict[str, Any] = {}
    srs_seen: set[str] = set()
    for el in root.iter():
        if not isinstance(el.tag, str):
            continue
        gid = _gml_id(el)
        if gid:
            ids[gid] = el
        s = el.get("srsName")
        if s:
            srs_seen.add(s)
    use, axis = _file_crs(path, srs_seen, crs)
    datum, note = crs_height_datum(use)
    raw = RawFile(path=path, crs=use, height_datum=datum, axis_order=axis)
    raw.notes.append(f"{path.name}: {note}")

    buildings = [el for el in root.iter() if isinstance(el.tag, str) and _is_building(el)]
    if not buildings:
        raw.ignored["no bldg:Building in file"] += 1
    for index, b in enumerate(buildings):
        _read_building(raw, path, b, _gml_id(b) or f"#{index}", ids, lod)
    return raw


def _parse(path: Path) -> Any:
    """The document's root element, a ``CityModel``."""
    from lxml import etree

    try:
        tree = etree.parse(str(path), parser=etree.XMLParser(resolve_entities=False, huge_tree=True, no_network=True))
    except etree.XMLSyntaxError as exc:
        raise ModelError(f"{path}: not well-formed XML (CityGML): {exc}") from None
    except OSError as exc:
        raise ModelError(f"{path}: cannot read: {exc}") from None
    root = tree.getroot()
    if _local(root.tag) != "CityModel":
        raise ModelError(f"{path}: root element is <{_local(root.tag)}>, expected <CityModel> (CityGML 1.0/2.0)")
    return root


def _file_crs(path: Path, srs_seen: set[str], crs: str | None) -> tuple[str, str]:
    """(CRS, axis order) to read the file in: ``crs`` in x/y order (a warning when the file declares
    another), else the file's one ``srsName``, in the CRS's own axis order when given as a URN or URL."""
    declared_text = None
    if srs_seen:
        if len(srs_seen) > 1:
            canon = {normalise_crs(s, path=path, what="srsName") for s in srs_seen}
            if len(canon) > 1:
                raise ModelError(f"{path}: several CRSs in one file ({sorted(srs_seen)}); one srsName per file is supported")
        declared_text = sorted(srs_seen)[0]
    if crs is not None:
        use = normalise_crs(crs, path=path, what="--crs")
        if declared_text and normalise_crs(declared_text, path=path) != use:
            log.warning("%s: declares CRS %s; using %s as requested", path, declared_text, use)
        return use, "xy"
    if declared_text:
        use = normalise_crs(declared_text, path=path, what="srsName")
        return use, "authority" if declared_text.lower().startswith(("urn:", "http")) else "xy"
    raise ModelError(
        f"{path}: the CityGML file declares no CRS (no srsName); pass one with --crs / crs=, e.g. EPSG:25832"
    )


def _polygons_by_lod(path: Path, feature: str, b: Any, ids: dict[str, Any]) -> tuple[dict[int, list[Any]], float | None]:
    """The building's own polygons per LoD (``lodN…`` elements, xlink:href references followed) and its
    measuredHeight."""
    by_lod: dict[int, list[Any]] = {}
    measured = None
    for el in _own_iter(b):
        ln = _local(el.tag)
        if ln == "measuredHeight":
            try:
                measured = float((el.text or "").strip())
            except ValueError:
                raise ModelError(f"{path}: {feature}: measuredHeight {el.text!r} is not a number") from None
            continue
        m = _LOD_RE.match(ln)
        if not m:
            continue
        level = int(m.group(1))
        polys = by_lod.setdefault(level, [])
        for sub in el.iter():
            if not isinstance(sub.tag, str):
                continue
            sl = _local(sub.tag)
            if sl in ("Polygon", "Triangle"):
                polys.append(sub)
            href = sub.get(_XLINK)
            if href:
                target = ids.get(href.lstrip("#"))
                if target is None:
                    raise ModelError(f"{path}: {feature}: xlink:href {href!r} points to no element with that gml:id")
                if _local(target.tag) in ("Polygon", "Triangle"):
                    polys.append(target)
                else:
                    polys.extend(t for t in target.iter() if _local(t.tag) in ("Polygon", "Triangle"))
    return {k: v for k, v in by_lod.items() if v}, measured


def _read_building(raw: RawFile, path: Path, b: Any, bid: str, ids: dict[str, Any], lod: str | None) -> None:
    """Add one bldg:Building or BuildingPart to ``raw``, at the chosen LoD: an LoD0 footprint with its
    measuredHeight as a prism, higher LoDs as surfaces (skipped and counted without geometry)."""
    feature = f"{_local(b.tag)} {bid!r}"
    by_lod, measured = _polygons_by_lod(path, feature, b, ids)
    if not by_lod:
        raw.skip("building without geometry", feature)
        return
    levels = sorted(by_lod)
    if levels == [0] and measured is None:
        raw.skip("LoD0 footprint without measuredHeight", feature)
        return
    cand = [lv for lv in levels if lv > 0 or measured is not None]
    li, _fb = pick_lod([float(x) for x in cand], lod)
    level = cand[li]
    seen: set[int] = set()
    dim_default = _srs_dim(b) or 3
    surfaces: list[RawSurface] = []
    for poly in by_lod[level]:
        if id(poly) in seen:
            continue
        seen.add(id(poly))
        rings = [_ring_coords(lr, path, feature, dim_default) for lr in _polygon_rings(poly)]
        if not rings:
            raw.skip("polygon without exterior ring", feature)
            continue
        surfaces.append(RawSurface(rings=[raw.add(r) for r in rings], semantic=_semantic(poly, b)))
    attrs: dict[str, Any] = {"type": _local(b.tag), "lod": str(level)}
    parent = b.getparent()
    while parent is not None and not _is_building(parent):
        parent = parent.getparent()
    if parent is not None:
        attrs["parent"] = _gml_id(parent) or "?"
    if measured is not None:
        attrs["measuredHeight"] = measured
    if level == 0:
        fps = [s.rings for s in surfaces]
        base = min(float(np.nanmin(raw.arrays[s.rings[0]][:, 2])) for s in surfaces)
        rb = RawBuilding(id=bid, kind="prism", footprints=fps, attributes=attrs)
        rb.base_abs_m = base
        rb.roof_abs_m = base + float(measured or 0.0)
        raw.buildings.append(rb)
    else:
        raw.buildings.append(RawBuilding(id=bid, kind="surfaces", surfaces=surfaces, try_prism=level < 2, attributes=attrs))


class CityGMLReader(ModelReader):
    """CityGML 1.0/2.0: ``*.gml``, ``*.citygml``, or any XML that is not KML."""

    name = "citygml"
    suffixes = (".gml", ".citygml")
    description = "CityGML (.gml/.xml)"

    def sniff(self, head: bytes) -> bool:
        return head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"<") and b"<kml" not in head.lower()

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_citygml(path, crs=options.crs, lod=options.lod)


READERS = (CityGMLReader(),)
"""What this module registers (:mod:`.registry`)."""
