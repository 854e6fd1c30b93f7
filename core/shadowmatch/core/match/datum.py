"""Which height offset matching uses: from the model's vertical datum to ellipsoidal heights.

Candidate heights are the archive's ground heights plus the antenna height, in the model's vertical datum;
3D-mapping-aided ranging needs ellipsoidal heights (``h_ell = h_model + height_offset_m``). In order:

1. ``MatchConfig.height_offset_m`` when given (the user knows);
2. the archive's metadata ``height_offset_m`` when its build recorded one;
3. otherwise a **prior** from the archive's ``height_datum``: 0 for ``ellipsoidal``; the EGM96 geoid
   undulation at the search position for ``msl`` (KML's absolute altitudes are EGM96 heights by the
   specification; national levelling datums are within a metre of it) and, as the best guess, for any other
   datum (``unknown``, heights above ``ground``), since most models are near mean sea level;

and in case 3 a batch with pseudoranges then **estimates** the offset from the data as part of
self-calibration (:mod:`~shadowmatch.core.match.calibration`), starting from the prior: a model's ground is often
not its datum's zero (the Tsim Sha Tsui KML has flat terrain at 0 m where the streets are ~5 m above sea level;
vector tiles carry heights above ground only). Every run logs which offset it used and why.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shadowmatch.core.geoid import geoid_undulation_m
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.obs.observations import Epoch

__all__ = ["HeightOffset", "archive_metadata", "height_offset_prior", "with_height_offset"]

log = logging.getLogger(__name__)

ELLIPSOIDAL = ("ellipsoidal", "ellipsoid", "wgs84")
"""``height_datum`` values that are already ellipsoidal heights."""


@dataclass(frozen=True)
class HeightOffset:
    """An offset [m] from the model's heights to ellipsoidal ones, where it came from, and whether self-calibration
    may refine it (only a prior may be refined)."""

    offset_m: float
    source: str
    estimable: bool


def archive_metadata(tiles: object) -> Mapping[str, Any]:
    """The metadata of a tile source (an archive's, a client cache's TileJSON), or {} if it has none."""
    m = getattr(tiles, "metadata", None)
    return m if isinstance(m, Mapping) else {}


def height_offset_prior(metadata: Mapping[str, Any], lat_deg: float, lon_deg: float,
                        given_m: float | None = None) -> HeightOffset:
    """The offset to use at (lat, lon) [deg] for an archive with this ``metadata`` (see the module docstring)."""
    if given_m is not None:
        return HeightOffset(float(given_m), "given (height_offset_m)", False)
    rec = metadata.get("height_offset_m")
    if isinstance(rec, int | float) and math.isfinite(float(rec)):
        return HeightOffset(float(rec), "the archive's metadata (height_offset_m)", False)
    datum = str(metadata.get("height_datum") or "unknown").lower()
    if datum in ELLIPSOIDAL:
        return HeightOffset(0.0, f"the archive's heights are {datum}", True)
    n = float(geoid_undulation_m(lat_deg, lon_deg))
    why = "mean sea level" if datum == "msl" else f"'{datum}' heights, taken as mean sea level"
    return HeightOffset(n, f"EGM96 geoid {n:+.1f} m ({why})", True)


def with_height_offset(config: MatchConfig, tiles: object, epochs: list[Epoch]) -> tuple[MatchConfig, HeightOffset]:
    """``config`` with ``height_offset_m`` set (the prior where it was None: :func:`height_offset_prior` at the
    first epoch with an initial fix, else at the archive's centre) and the offset's story."""
    meta = archive_metadata(tiles)
    lat = lon = None
    for e in epochs:
        if e.fix is not None:
            lat, lon = e.fix.lat_deg, e.fix.lon_deg
            break
    if lat is None or lon is None:
        b = meta.get("bounds")
        if isinstance(b, list | tuple) and len(b) == 4:
            lon, lat = 0.5 * (float(b[0]) + float(b[2])), 0.5 * (float(b[1]) + float(b[3]))
        else:
            lat = lon = 0.0
    ho = height_offset_prior(meta, float(lat), float(lon), config.calibration.height_offset_m)
    if config.calibration.height_offset_m is not None:
        return config, ho
    return config.updated(**{"height_offset_m": ho.offset_m}), ho
