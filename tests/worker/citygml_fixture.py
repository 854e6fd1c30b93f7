"""A tiny CityGML 2.0 document generated for the loader tests (no outside data).

Building ``B1``: an LoD2 box 20 m × 10 m × 12 m with a gabled roof to 16 m, whose ``lod2Solid``
references its boundary surfaces by ``xlink:href``; its BuildingPart ``B1P``: an LoD1 block
10 m × 10 m, 0 → 30 m (``lod1Solid`` with ``gml:pos`` coordinates); building ``B2``: LoD1 and LoD2
both present (the LoD2 one is used by default). Coordinates in EPSG:28992 (RD New) near Delft, z in
NAP metres starting at ``Z0`` = 1 m.
"""

from __future__ import annotations

X0, Y0, Z0 = 85000.0, 447000.0, 1.0


def _ring(pts: list[tuple[float, float, float]]) -> str:
    pts = [*pts, pts[0]]
    return " ".join(f"{X0 + x:.3f} {Y0 + y:.3f} {Z0 + z:.3f}" for x, y, z in pts)


def _poly(pid: str, pts: list[tuple[float, float, float]], holes: tuple[list[tuple[float, float, float]], ...] = ()) -> str:
    inner = "".join(
        f"<gml:interior><gml:LinearRing><gml:posList>{_ring(h)}</gml:posList></gml:LinearRing></gml:interior>" for h in holes
    )
    return (
        f'<gml:Polygon gml:id="{pid}"><gml:exterior><gml:LinearRing><gml:posList srsDimension="3">{_ring(pts)}'
        f"</gml:posList></gml:LinearRing></gml:exterior>{inner}</gml:Polygon>"
    )


def _box_polys(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float) -> list[list[tuple[float, float, float]]]:
    return [
        [(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)],  # ground (facing down)
        [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],  # roof
        [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],
        [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)],
        [(x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)],
        [(x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)],
    ]


def _pos_poly(pts: list[tuple[float, float, float]]) -> str:
    pts = [*pts, pts[0]]
    pos = "".join(f"<gml:pos>{X0 + x:.3f} {Y0 + y:.3f} {Z0 + z:.3f}</gml:pos>" for x, y, z in pts)
    return f"<gml:Polygon><gml:exterior><gml:LinearRing>{pos}</gml:LinearRing></gml:exterior></gml:Polygon>"


def lod1_solid(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float, with_pos: bool = False) -> str:
    polys = _box_polys(x0, y0, x1, y1, z0, z1)
    members = "".join(
        f"<gml:surfaceMember>{_pos_poly(p) if with_pos else _poly(f'p{abs(hash((x0, y0, k))) % 10**8}', p)}</gml:surfaceMember>"
        for k, p in enumerate(polys)
    )
    return f"<gml:Solid><gml:exterior><gml:CompositeSurface>{members}</gml:CompositeSurface></gml:exterior></gml:Solid>"


def gabled_building() -> str:
    """Boundary surfaces of B1 (20 × 10, walls to 12 m, ridge along x at 16 m) and the xlinked lod2Solid."""
    w, d, h, r = 20.0, 10.0, 12.0, 16.0
    ground = [(0, 0, 0), (0, d, 0), (w, d, 0), (w, 0, 0)]
    roof_s = [(0, 0, h), (w, 0, h), (w, d / 2, r), (0, d / 2, r)]
    roof_n = [(0, d, h), (0, d / 2, r), (w, d / 2, r), (w, d, h)]
    wall_s = [(0, 0, 0), (w, 0, 0), (w, 0, h), (0, 0, h)]
    wall_n = [(w, d, 0), (0, d, 0), (0, d, h), (w, d, h)]
    wall_e = [(w, 0, 0), (w, d, 0), (w, d, h), (w, d / 2, r), (w, 0, h)]
    wall_w = [(0, d, 0), (0, 0, 0), (0, 0, h), (0, d / 2, r), (0, d, h)]
    surfs = [
        ("GroundSurface", "g1", ground),
        ("RoofSurface", "r1", roof_s),
        ("RoofSurface", "r2", roof_n),
        ("WallSurface", "w1", wall_s),
        ("WallSurface", "w2", wall_n),
        ("WallSurface", "w3", wall_e),
        ("WallSurface", "w4", wall_w),
    ]
    bounded = "".join(
        f"<bldg:boundedBy><bldg:{t}><bldg:lod2MultiSurface><gml:MultiSurface><gml:surfaceMember>{_poly(pid, pts)}"
        f"</gml:surfaceMember></gml:MultiSurface></bldg:lod2MultiSurface></bldg:{t}></bldg:boundedBy>"
        for t, pid, pts in surfs
    )
    refs = "".join(f'<gml:surfaceMember xlink:href="#{pid}"/>' for _, pid, _ in surfs)
    solid = f"<bldg:lod2Solid><gml:Solid><gml:exterior><gml:CompositeSurface>{refs}</gml:CompositeSurface></gml:exterior></gml:Solid></bldg:lod2Solid>"
    return solid + bounded


def citygml_document(srs: str | None = "EPSG:28992", body_extra: str = "") -> str:
    """The whole document as a string."""
    env = (
        f'<gml:boundedBy><gml:Envelope srsName="{srs}" srsDimension="3"><gml:lowerCorner>{X0} {Y0} {Z0}</gml:lowerCorner>'
        f"<gml:upperCorner>{X0 + 100} {Y0 + 100} {Z0 + 30}</gml:upperCorner></gml:Envelope></gml:boundedBy>"
        if srs
        else ""
    )
    b1 = (
        '<cityObjectMember><bldg:Building gml:id="B1"><bldg:measuredHeight uom="m">16</bldg:measuredHeight>'
        + gabled_building()
        + '<bldg:consistsOfBuildingPart><bldg:BuildingPart gml:id="B1P"><bldg:lod1Solid>'
        + lod1_solid(20.0, 0.0, 30.0, 10.0, 0.0, 30.0, with_pos=True)
        + "</bldg:lod1Solid></bldg:BuildingPart></bldg:consistsOfBuildingPart></bldg:Building></cityObjectMember>"
    )
    b2 = (
        '<cityObjectMember><bldg:Building gml:id="B2"><bldg:lod1Solid>'
        + lod1_solid(50.0, 50.0, 70.0, 65.0, 0.0, 20.0)
        + "</bldg:lod1Solid><bldg:lod2MultiSurface><gml:MultiSurface>"
        + "".join(f"<gml:surfaceMember>{_poly(f'q{k}', p)}</gml:surfaceMember>" for k, p in enumerate(_box_polys(50.0, 50.0, 70.0, 65.0, 0.0, 22.0)))
        + "</gml:MultiSurface></bldg:lod2MultiSurface></bldg:Building></cityObjectMember>"
    )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<CityModel xmlns="http://www.opengis.net/citygml/2.0" xmlns:gml="http://www.opengis.net/gml" '
        'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:xlink="http://www.w3.org/1999/xlink">'
        + env + b1 + b2 + body_extra + "</CityModel>\n"
    )
