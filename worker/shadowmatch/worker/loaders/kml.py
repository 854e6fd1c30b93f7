"""KML / KMZ LoD1 blocks: extruded Polygons, closed LineStrings/LinearRings, MultiGeometry.

What is read (namespace-agnostic, KML 2.2 and Google's ``gx:`` extensions):

* every ``Placemark`` (its ``name``, else its ``id``, else ``#index`` names the building);
* geometries ``Polygon`` (outer and inner rings), ``LinearRing``, closed ``LineString`` (first vertex
  = last, within 0.5 m; the TST and Kowloon Bay models are made of these; a LineString whose gap is at
  most a quarter of its length is closed with a warning — Kowloon Bay's ``d2`` has a 8 m gap; a more
  open one is a wall line, skipped and counted) and ``MultiGeometry``
  (recursively: every polygon of one Placemark makes one building with a MultiPolygon footprint when
  they share the same roof, else one building per roof height);
* ``extrude`` must be 1 (a non-extruded polygon has no volume; skipped and counted);
* ``altitudeMode`` (or ``gx:altitudeMode``): ``absolute`` → the coordinates' altitudes are the roof
  height above mean sea level (KML's datum is EGM96 MSL); ``relativeToGround`` → roof = terrain under
  the footprint (mean over its vertices and an inner point) + altitude; ``clampToGround`` (KML's default), ``clampToSeaFloor`` and
  ``relativeToSeaFloor`` carry no roof height and are skipped and counted.

The base of a block is the terrain under it (the file does not carry it): the ``ground_h_m``
argument of :func:`shadowmatch.worker.loaders.load_model` (default 0 m, logged), or a DEM.
Roof altitudes that differ within one polygon (a sloped roof drawn as an extruded polygon) use the
maximum, with a note.
"""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.common import RawBuilding, RawFile

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["READERS", "KmlReader", "read_kml"]

log = logging.getLogger("shadowmatch.worker.loaders")


def _local(tag: Any) -> str:
    if not isinstance(tag, str):
        return ""
    return tag.rsplit("}", 1)[-1]


def _children(el: Any, name: str) -> list[Any]:
    return [c for c in el if _local(c.tag) == name]


def _child_text(el: Any, name: str) -> str | None:
    for c in el:
        if _local(c.tag) == name:
            return (c.text or "").strip()
    return None


def _read_bytes(path: Path) -> bytes:
    if path.suffix.lower() == ".kmz" or zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as z:
                names = [n for n in z.namelist() if n.lower().endswith(".kml")]
                if not names:
                    raise ModelError(f"{path}: KMZ archive holds no .kml document (found {z.namelist()[:5]})")
                name = "doc.kml" if "doc.kml" in names else names[0]
                return z.read(name)
        except zipfile.BadZipFile as exc:
            raise ModelError(f"{path}: not a valid KMZ (zip) archive: {exc}") from None
    return path.read_bytes()


def parse_coordinates(text: str, raw: RawFile, feature: str) -> F64:
    """KML ``coordinates`` text ("lon,lat[,alt] …") to (k, 3) float64 [deg, deg, m]."""
    out = []
    for tok in text.split():
        parts = tok.split(",")
        if len(parts) < 2 or len(parts) > 3:
            raise raw.error(feature, f"bad coordinate tuple {tok!r} (valid: lon,lat or lon,lat,alt)")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise raw.error(feature, f"coordinate tuple {tok!r} is not numeric (valid: lon,lat[,alt])") from None
        if len(vals) == 2:
            vals.append(0.0)
        out.append(vals)
    if not out:
        return np.zeros((0, 3))
    return np.asarray(out, dtype=np.float64)


def _mode(el: Any, inherited: str) -> str:
    m = _child_text(el, "altitudeMode")
    return m if m else inherited


def _extrude(el: Any, inherited: bool) -> bool:
    t = _child_text(el, "extrude")
    return inherited if t is None else t in ("1", "true")


def _rings_of(geom: Any, raw: RawFile, feature: str) -> list[F64] | None:
    """Rings (exterior first) of a Polygon / LinearRing / closed LineString; None if not closed."""
    kind = _local(geom.tag)
    if kind == "Polygon":
        rings = []
        for bname in ("outerBoundaryIs", "innerBoundaryIs"):
            for b in _children(geom, bname):
                for lr in _children(b, "LinearRing"):
                    rings.append(parse_coordinates(_child_text(lr, "coordinates") or "", raw, feature))
        if not rings:
            raise raw.error(feature, "Polygon without outerBoundaryIs/LinearRing/coordinates")
        return rings
    coords = parse_coordinates(_child_text(geom, "coordinates") or "", raw, feature)
    if kind == "LinearRing":
        return [coords]
    # LineString: a footprint if closed, or nearly closed (the gap is at most a quarter of its length:
    # an author who forgot the closing vertex; closed here, with a warning)
    if len(coords) >= 3 and np.all(np.isfinite(coords)):
        kx = 111_320.0 * np.cos(np.radians(float(coords[0, 1])))
        with np.errstate(over="ignore", invalid="ignore"):  # absurd coordinates: checked after conversion
            d = np.diff(coords[:, :2], axis=0) * [kx, 110_574.0]
            length_m = float(np.hypot(d[:, 0], d[:, 1]).sum())
            gap = (coords[-1, :2] - coords[0, :2]) * [kx, 110_574.0]
            gap_m = float(np.hypot(gap[0], gap[1]))
        if gap_m <= 0.5:
            return [coords]
        if gap_m <= 0.25 * length_m:
            raw.notes.append(f"{raw.path.name}: {feature}: open LineString closed (gap {gap_m:.1f} m)")
            log.warning("%s: %s: extruded LineString is not closed (gap %.1f m): closed it", raw.path, feature, gap_m)
            return [np.vstack([coords, coords[:1]])]
    if len(coords) >= 1 and not np.all(np.isfinite(coords)):
        return [coords]  # reported as NaN by the converter
    return None


MAX_NESTING = 32
"""Deepest MultiGeometry nesting read; deeper is a corrupt (or hostile) file, skipped and counted."""


def _walk(geom: Any, mode: str, extrude: bool, out: list[tuple[Any, str, bool]], depth: int = 0) -> bool:
    """Collect (geometry, altitude mode, extrude) of ``geom`` and what it nests; False (nothing
    collected below) where MultiGeometry nests deeper than :data:`MAX_NESTING`."""
    kind = _local(geom.tag)
    mode = _mode(geom, mode)
    extrude = _extrude(geom, extrude)
    if kind == "MultiGeometry":
        if depth >= MAX_NESTING:
            return False
        ok = True
        for g in geom:
            if _local(g.tag) in ("Polygon", "LineString", "LinearRing", "MultiGeometry", "Point", "Model"):
                ok = _walk(g, mode, extrude, out, depth + 1) and ok
        return ok
    out.append((geom, mode, extrude))
    return True


def read_kml(path: Path) -> RawFile:
    """Parse a KML/KMZ file into a :class:`RawFile` (lon/lat WGS84, altitudes above MSL)."""
    from lxml import etree

    raw = RawFile(path=path, crs="EPSG:4326", height_datum="msl")
    raw.notes.append(f"{path.name}: KML altitudes are above mean sea level (EGM96)")
    data = _read_bytes(path)
    try:
        root = etree.fromstring(data, parser=etree.XMLParser(resolve_entities=False, huge_tree=True))
    except etree.XMLSyntaxError as exc:
        raise ModelError(f"{path}: not well-formed KML/XML: {exc}") from None
    if _local(root.tag) != "kml":
        raise ModelError(f"{path}: root element is <{_local(root.tag)}>, expected <kml> (a KML 2.2 document)")
    used_ids: dict[str, int] = {}
    n_sloped = 0
    for index, pm in enumerate(el for el in root.iter() if _local(el.tag) == "Placemark"):
        name = _child_text(pm, "name") or pm.get("id") or f"#{index}"
        feature = f"Placemark {name!r} (#{index})"
        geoms: list[tuple[Any, str, bool]] = []
        too_deep = False
        for g in pm:
            if _local(g.tag) in ("Polygon", "LineString", "LinearRing", "MultiGeometry", "Point", "Model"):
                too_deep = not _walk(g, "clampToGround", False, geoms) or too_deep
        if too_deep:
            raw.skip(f"MultiGeometry nested more than {MAX_NESTING} deep", feature)
            continue
        if not geoms:
            raw.ignored["Placemark without geometry"] += 1
        # group polygons by (mode, roof) so that a MultiGeometry of equal-height parts stays one building
        groups: dict[tuple[str, float], list[list[int]]] = {}
        for geom, mode, extrude in geoms:
            kind = _local(geom.tag)
            if kind in ("Point", "Model"):
                raw.skip(f"non-polygon geometry ({kind})", feature)
                continue
            rings = _rings_of(geom, raw, feature)
            if rings is None:
                raw.skip("open LineString (not a closed footprint)", feature)
                continue
            if not extrude:
                raw.skip("polygon not extruded (extrude=0: no volume)", feature)
                continue
            if mode not in ("absolute", "relativeToGround"):
                raw.skip(f"altitudeMode {mode} carries no roof height", feature)
                continue
            alts = rings[0][:, 2]
            finite = alts[np.isfinite(alts)]
            roof = float(finite.max()) if len(finite) else float("nan")
            if len(finite) and float(finite.max() - finite.min()) > 0.5:
                n_sloped += 1
            groups.setdefault((mode, roof), []).append([raw.add(r) for r in rings])
        for gi, ((mode, roof), polys) in enumerate(groups.items()):
            bid = name if gi == 0 else f"{name}/{gi}"
            k = used_ids.get(bid, 0)
            used_ids[bid] = k + 1
            if k:
                bid = f"{bid}#{k + 1}"
            b = RawBuilding(id=bid, kind="prism", footprints=polys, attributes={"kml_altitude_mode": mode})
            if mode == "absolute":
                b.roof_abs_m = roof
            else:
                b.roof_rel_m = roof
            raw.buildings.append(b)
    if n_sloped:
        raw.notes.append(f"{path.name}: {n_sloped} polygons have roof altitudes differing by > 0.5 m: used the maximum")
    return raw


class KmlReader(ModelReader):
    """KML and KMZ (zipped KML), always WGS84; also a KMZ without its extension (a zip file)."""

    name = "kml"
    suffixes = (".kml", ".kmz")
    description = "KML/KMZ"

    def sniff(self, head: bytes) -> bool:
        text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
        return (text.startswith(b"<") and b"<kml" in head.lower()) or head[:2] == b"PK"

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_kml(path)


READERS = (KmlReader(),)
"""What this module registers (:mod:`.registry`)."""
