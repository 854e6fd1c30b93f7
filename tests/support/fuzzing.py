"""The input fuzzers: seed corpora from ``../shared/data`` and one target per format.

Each ``corpus_*`` function returns the seed files (name → bytes) built from the real data at run time
(small slices of the large recordings, so that one mutant reads in milliseconds); each ``fuzz_*``
function mutates its corpus ``n`` times from a fixed seed (:mod:`tests.support.mutate`), runs the reader
on every mutant in a temporary folder and returns a :class:`~tests.support.mutate.FuzzTally`. The
readers of the core are fuzzed here; those of the tools (RINEX, SPP) in ``tests/tools/fuzz_rinex.py``
and the worker's model loaders in ``tests/worker/fuzz_models.py`` (each part's tests import only that
part). The tests (``test_fuzz_inputs.py`` in each part's folder) run a few hundred mutants per corpus;
``benchmarks/fuzz.py`` (sections ``inputs``) more.

Failure kinds besides raw exceptions and slow calls (``tests.support.mutate.run_case``):

* ``dup_utc`` – observation epochs with the same instant (NMEA, GnssLogger);
* ``km_off`` – an SPP fix that the corruption moved by more than 1 km from the unmutated file's fix at
  that epoch while its covariance claims it is good to a quarter of that (σ_major < d / 4);
* ``implausible`` – a city model loaded with a building outside :data:`PLAUSIBLE` (a roof above
  10 km, taller than 1 km, a footprint over 10 km across).
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable
from datetime import date
from pathlib import Path
from typing import Any

import numpy as np

from tests.conftest import shared_data_dir
from tests.support.mutate import FuzzTally, mutants, run_case

__all__ = [
    "MODEL_MUTATORS",
    "PLAUSIBLE",
    "corpus_android",
    "corpus_citygml",
    "corpus_cityjson",
    "corpus_kml",
    "corpus_nmea",
    "dup_utc",
    "fuzz_android",
    "fuzz_nmea",
    "implausible",
    "km_off",
]

DATA = shared_data_dir()

PLAUSIBLE = {"max_height_m": 10_000.0, "min_height_m": -1_000.0, "max_tall_m": 1_200.0, "max_extent_m": 10_000.0}
"""What a loaded building may be: heights within [min_height_m, max_height_m] of the datum, at most
``max_tall_m`` from base to roof, a footprint at most ``max_extent_m`` across."""


def _read(rel: str) -> bytes | None:
    p = DATA / rel
    return p.read_bytes() if p.is_file() else None


def _head_lines(data: bytes, n: int) -> bytes:
    return b"".join(data.splitlines(keepends=True)[:n])


# ----------------------------------------------------------------------------------------------------
# corpora


def corpus_nmea() -> dict[str, bytes]:
    """Every small NMEA log of the data set, and the first lines of the big ones (F9K, gpsd, Pixel 6)."""
    out: dict[str, bytes] = {}
    for p in sorted((DATA / "nmea" / "pynmeagps").glob("*.log")):
        out[p.name] = p.read_bytes()
    for rel, n in (("nmea/MTV.Local1.ublox-F9K.20200206-181434.nmea", 400), ("nmea/gpsd/ublox-8.log", 300),
                   ("nmea/gpsd/quectel-l76k-nmea.log", 300), ("nmea/gpsd/telit-he910.log", 300),
                   ("android/android/nmea/pixel6.nmea", 200)):
        d = _read(rel)
        if d:
            out[Path(rel).name] = _head_lines(d, n)
    return out


def corpus_android() -> dict[str, bytes]:
    """The Pixel 4 GnssLogger log and the first 400 lines of the Pixel 6 one."""
    out: dict[str, bytes] = {}
    d = _read("android/google_decimeter_2021/Pixel4_GnssLog.txt")
    if d:
        out["Pixel4_GnssLog.txt"] = d
    d = _read("android/android/measurements/pixel6.txt")
    if d:
        out["pixel6.txt"] = _head_lines(d, 400)
    return out


def _rinex3_epochs(data: bytes, n: int) -> bytes:
    """A RINEX 3 observation file cut after ``n`` epochs."""
    lines = data.splitlines(keepends=True)
    k = 0
    for i, ln in enumerate(lines):
        if ln.startswith(b">"):
            k += 1
            if k > n:
                return b"".join(lines[:i])
    return data


RINEX_SETS: dict[str, tuple[str, int, tuple[str, ...]]] = {
    "tst_static.obs": ("hk_tst/static_2020/2020_06_03_TST_03.obs", 25,
                       tuple(f"hk_tst/static_2020/hksc155c.20{s}" for s in "nglb")),
    "tst_drive.obs": ("hk_tst/drive_2019/COM3_190428_124409.obs", 25,
                      ("hk_tst/drive_2019/hksc1180.19n", "hk_tst/drive_2019/hksc1180.19b")),
    "tokyo.obs": ("tokyo_marunouchi/kinematic/rover.obs", 15, ("tokyo_marunouchi/kinematic/rover.nav",)),
    "14601736.18o": ("rinex/georinex/14601736.18o", 0, ("rinex/georinex/14601736.18n",)),
    "demo3.10o": ("rinex/georinex/demo3.10o", 0, ()),
    "demo.10o": ("rinex/georinex/demo.10o", 0, ()),
}
"""Observation seeds: (file, epochs kept (0: all), navigation files)."""


def corpus_rinex_obs() -> dict[str, tuple[bytes, list[Path]]]:
    """RINEX 3.02/3.03 (TST static and drive, Tokyo: their first epochs) and 2.11 observation files, each
    with its navigation files (none for the georinex demos, read without SPP)."""
    out: dict[str, tuple[bytes, list[Path]]] = {}
    for name, (rel, n, navs) in RINEX_SETS.items():
        d = _read(rel)
        if d is None or not all((DATA / x).is_file() for x in navs):
            continue
        out[name] = (_rinex3_epochs(d, n) if n else d, [DATA / x for x in navs])
    return out


NAV_SETS: dict[str, tuple[str, str | None]] = {
    "hksc155c.20n": ("hk_tst/static_2020/hksc155c.20n", "tst_static.obs"),
    "hksc155c.20b": ("hk_tst/static_2020/hksc155c.20b", "tst_static.obs"),
    "hksc155c.20g": ("hk_tst/static_2020/hksc155c.20g", "tst_static.obs"),
    "hksc1180.19n": ("hk_tst/drive_2019/hksc1180.19n", "tst_drive.obs"),
    "rover.nav": ("tokyo_marunouchi/kinematic/rover.nav", "tokyo.obs"),
    "14601736.18n": ("rinex/georinex/14601736.18n", "14601736.18o"),
    "brdc1180.21n": ("rinex/nav/brdc1180.21n", None),
    "BRDM00DLR_S_20230730000_01D_MN.rnx": ("rinex/nav/BRDM00DLR_S_20230730000_01D_MN.rnx", None),
}
"""Navigation seeds: (file, the observation seed it is used with, or None: read alone)."""


def corpus_rinex_nav() -> dict[str, bytes]:
    """RINEX 2 (GPS, GLONASS, BeiDou) and 3 (mixed) navigation files."""
    return {name: d for name, (rel, _) in NAV_SETS.items() if (d := _read(rel)) is not None}


def corpus_kml() -> dict[str, bytes]:
    """The Tsim Sha Tsui and Kowloon Bay KML models."""
    return {n: d for n in ("demo_HK_TST_fix.kml", "Kowloon_bay.kml") if (d := _read(f"hk_tst/model/{n}"))}


CITYJSON_CRS = {"rotterdam_subset.json": "EPSG:28992", "DH_01_subs.city.json": "EPSG:28992",
                "multi_lod.json": "EPSG:7415", "delft_subset.json": None, "zurich_subset.json": None}


def _cityjson_subset(doc: dict[str, Any], n: int) -> dict[str, Any]:
    """The first ``n`` buildings (with their parts) of a CityJSON document and only the vertices they use."""
    objs = doc["CityObjects"]
    keep: list[str] = []
    for oid, o in objs.items():
        if o.get("type") == "Building" and len(keep) < n:
            keep.append(oid)
            keep.extend(c for c in o.get("children", []) if c in objs)
    used: dict[int, int] = {}

    def remap(b: Any) -> Any:
        if isinstance(b, list):
            return [remap(x) for x in b]
        if b not in used:
            used[b] = len(used)
        return used[b]

    new_objs = {}
    for oid in keep:
        o = dict(objs[oid])
        o["geometry"] = [{**g, "boundaries": remap(g["boundaries"])} for g in o.get("geometry", [])]
        if "children" in o:
            o["children"] = [c for c in o["children"] if c in keep]
        new_objs[oid] = o
    verts = doc["vertices"]
    out = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices", "appearance")}
    out["CityObjects"] = new_objs
    out["vertices"] = [verts[i] for i in sorted(used, key=used.__getitem__)]
    return out


def corpus_cityjson() -> dict[str, bytes]:
    """Rotterdam, Den Haag and the multi-LoD sample as they are; Delft (LoD1) and Zurich (LoD2) cut to
    their first buildings (same content, less of it)."""
    out: dict[str, bytes] = {}
    for n in ("rotterdam_subset.json", "DH_01_subs.city.json", "multi_lod.json"):
        d = _read(f"cityjson/{n}")
        if d:
            out[n] = d
    for src, name, k in (("delft.json", "delft_subset.json", 12), ("zurich_subset_lod2.json", "zurich_subset.json", 4)):
        d = _read(f"cityjson/{src}")
        if d:
            out[name] = json.dumps(_cityjson_subset(json.loads(d), k), indent=1).encode()
    return out


def cityjson_to_citygml(doc: dict[str, Any], srs: str = "EPSG:28992") -> bytes:
    """A CityGML 2.0 document of the buildings of a CityJSON document: each Building/BuildingPart a
    ``bldg:Building`` whose surfaces sit under ``boundedBy`` (semantic) or ``lod2MultiSurface``."""
    tr = doc.get("transform")
    v = np.asarray(doc["vertices"], dtype=np.float64)
    if tr:
        v = v * np.asarray(tr["scale"]) + np.asarray(tr["translate"])
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>\n<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" '
        'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml">\n'
        f'<gml:boundedBy><gml:Envelope srsName="{srs}" srsDimension="3"><gml:lowerCorner>{v[:, 0].min():.3f} '
        f"{v[:, 1].min():.3f} {v[:, 2].min():.3f}</gml:lowerCorner><gml:upperCorner>{v[:, 0].max():.3f} "
        f"{v[:, 1].max():.3f} {v[:, 2].max():.3f}</gml:upperCorner></gml:Envelope></gml:boundedBy>\n"
    ]

    def ring(idx: list[int]) -> str:
        pts = [*idx, idx[0]]
        return " ".join(f"{v[i, 0]:.3f} {v[i, 1]:.3f} {v[i, 2]:.3f}" for i in pts)

    def polygon(rings: list[list[int]]) -> str:
        ext = f"<gml:exterior><gml:LinearRing><gml:posList srsDimension=\"3\">{ring(rings[0])}</gml:posList></gml:LinearRing></gml:exterior>"
        ints = "".join(f"<gml:interior><gml:LinearRing><gml:posList srsDimension=\"3\">{ring(r)}</gml:posList></gml:LinearRing></gml:interior>"
                       for r in rings[1:])
        return f"<gml:Polygon>{ext}{ints}</gml:Polygon>"

    for oid, o in doc["CityObjects"].items():
        if o.get("type") not in ("Building", "BuildingPart") or not o.get("geometry"):
            continue
        g = o["geometry"][-1]
        b = g["boundaries"]
        if g.get("type") == "Solid":
            surfs = [s for shell in b for s in shell]
            vals = [x for shell in (g.get("semantics") or {}).get("values") or [[None] * len(surfs)] for x in shell]
        elif g.get("type") in ("MultiSurface", "CompositeSurface"):
            surfs = list(b)
            vals = (g.get("semantics") or {}).get("values") or [None] * len(surfs)
        else:
            continue
        sems = (g.get("semantics") or {}).get("surfaces") or []
        body = []
        plain = []
        for s, val in zip(surfs, vals, strict=False):
            t = sems[val]["type"] if isinstance(val, int) and val < len(sems) else None
            if t in ("RoofSurface", "WallSurface", "GroundSurface"):
                body.append(f"<bldg:boundedBy><bldg:{t}><bldg:lod2MultiSurface><gml:MultiSurface><gml:surfaceMember>"
                            f"{polygon(s)}</gml:surfaceMember></gml:MultiSurface></bldg:lod2MultiSurface>"
                            f"</bldg:{t}></bldg:boundedBy>")
            else:
                plain.append(f"<gml:surfaceMember>{polygon(s)}</gml:surfaceMember>")
        if plain:
            body.append(f"<bldg:lod2MultiSurface><gml:MultiSurface>{''.join(plain)}</gml:MultiSurface></bldg:lod2MultiSurface>")
        parts.append(f'<core:cityObjectMember><bldg:Building gml:id="{oid}">{"".join(body)}</bldg:Building></core:cityObjectMember>\n')
    parts.append("</core:CityModel>\n")
    return "".join(parts).encode()


def corpus_citygml() -> dict[str, bytes]:
    """The Den Haag and Rotterdam CityJSON samples written as CityGML 2.0 (the data set has no CityGML)."""
    out: dict[str, bytes] = {}
    for n in ("DH_01_subs.city.json", "rotterdam_subset.json"):
        d = _read(f"cityjson/{n}")
        if d:
            out[n.split(".")[0] + ".gml"] = cityjson_to_citygml(json.loads(d))
    return out


# ----------------------------------------------------------------------------------------------------
# checks


def dup_utc(epochs: list[Any]) -> str | None:
    t = [e.utc for e in epochs]
    return "dup_utc" if len(set(t)) != len(t) else None


def _sigma_major_m(fix: Any) -> float:
    c = fix.cov_matrix_m2()
    return float(math.sqrt(max(np.linalg.eigvalsh(c))))


def km_off(epochs: list[Any], ref: dict[int, tuple[float, float]], limit_m: float = 1000.0) -> str | None:
    """'km_off' when an epoch's fix is over ``limit_m`` from the reference fix nearest in time (within
    60 s) while its σ_major is under a quarter of that distance."""
    from shadowmatch.core.geodesy import geodetic_to_enu

    if not ref:
        return None
    keys = np.array(sorted(ref))
    for e in epochs:
        if e.fix is None or e.gps_millis is None:
            continue
        k = int(keys[np.argmin(np.abs(keys - e.gps_millis))])
        if abs(k - e.gps_millis) > 60_000:
            continue
        la, lo = ref[k]
        de, dn, _ = geodetic_to_enu(e.fix.lat_deg, e.fix.lon_deg, 0.0, la, lo, 0.0)
        d = math.hypot(float(de), float(dn))
        if d > limit_m and _sigma_major_m(e.fix) < d / 4.0:
            return "km_off"
    return None


def implausible(model: Any) -> str | None:
    lim = PLAUSIBLE
    for b in model.buildings:
        zs = [b.base_h_m] + ([b.roof_h_m] if b.roof_h_m is not None else [])
        if b.mesh_vertices_m is not None:
            zs += [float(np.min(b.mesh_vertices_m[:, 2])), float(np.max(b.mesh_vertices_m[:, 2]))]
        lo, hi = min(zs), max(zs)
        x0, y0, x1, y1 = b.footprint.bounds
        if (not lim["min_height_m"] <= lo <= hi <= lim["max_height_m"] or hi - lo > lim["max_tall_m"]
                or max(x1 - x0, y1 - y0) > lim["max_extent_m"]):
            return "implausible"
    return None


# ----------------------------------------------------------------------------------------------------
# fuzzers


def _fuzz_log(name: str, corpus: dict[str, bytes], filename: str, read: Callable[..., Any], n: int,
              seed: int) -> FuzzTally:
    """Mutants of a log ``corpus`` written to ``filename`` and read by ``read(path, stats=...)``: clean,
    a counted skip (the reader's ``ReadStats``) or the project's error, never two epochs at one instant."""
    from shadowmatch.core.obs.observations import ReadStats

    tally = FuzzTally(name)
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / filename
        for seed_name, data, ops in mutants(corpus, n, seed):
            p.write_bytes(data)
            st = ReadStats()
            r = run_case(lambda st=st: read(p, stats=st), skipped=lambda _v, st=st: st.n_skipped > 0,
                         check=dup_utc)
            tally.add(r, f"{seed_name} {'+'.join(ops)}")
    return tally


def fuzz_nmea(n: int = 300, seed: int = 1) -> FuzzTally:
    """NMEA logs through the core's reader (file → epochs), date given."""
    from shadowmatch.core.obs.nmea import read_nmea

    return _fuzz_log("nmea", corpus_nmea(), "log.nmea",
                     lambda p, stats: read_nmea(p, date=date(2020, 6, 3), stats=stats), n, seed)


def fuzz_android(n: int = 300, seed: int = 2) -> FuzzTally:
    """GnssLogger logs through the core's reader."""
    from shadowmatch.core.obs.android import read_android

    return _fuzz_log("android", corpus_android(), "gnss_log.txt", read_android, n, seed)


MODEL_MUTATORS = (
    "absurd_numbers", "absurd_numbers", "absurd_numbers", "digit_edit", "digit_edit", "repeat_token", "repeat_token",
    "bit_flips", "garbage", "truncate", "line_shuffle", "line_drop", "line_dup", "blank_lines",
)
"""Mutators of the model fuzzers: mostly the ones that keep XML and JSON well-formed (numbers, repeated
tokens), so that most mutants reach the geometry code rather than the parser's error."""


FUZZERS: dict[str, Callable[..., FuzzTally]] = {"nmea": fuzz_nmea, "android": fuzz_android}
"""The core's input fuzzers by name: ``fn(n, seed) -> FuzzTally``."""
