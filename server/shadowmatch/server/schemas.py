"""Request and response models of the HTTP API (shapes in docs/api.md).

The observation model (:class:`~shadowmatch.core.obs.observations.Epoch`) and the result
(:class:`~shadowmatch.core.match.fix.Fix`) are the core's own; these models only wrap them.
"""

from __future__ import annotations

import re
from datetime import UTC, date, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, model_validator

from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.matching import MatchConfig
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.obs.rawgnss import RawEpoch

__all__ = [
    "BatchRequest",
    "BatchResponse",
    "DatasetList",
    "DatasetStatus",
    "DatasetSummary",
    "Health",
    "IsoDate",
    "IsoDatetime",
    "Manifest",
    "ManifestTile",
    "MatchRequest",
    "NavFileInfo",
    "NavList",
    "Readiness",
    "TileJSON",
    "nmea_example",
]

_ISO_DT_RE = re.compile(r"^\d{4}-\d{2}-\d{2}([T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?)?(Z|z|[+-]\d{2}:?\d{2})?$")
_ISO_D_RE = re.compile(r"^\d{4}-\d{2}-\d{2}$")


def _iso_datetime(v: Any) -> Any:
    if not isinstance(v, datetime) and not (isinstance(v, str) and _ISO_DT_RE.match(v)):
        raise ValueError(f"must be an ISO 8601 date-time such as 2021-05-19T02:30:00Z, got {str(v)[:40]!r}")
    return v


def _as_utc(v: datetime) -> datetime:
    """The instant in UTC (a naive time is taken as UTC); ValueError, not OverflowError, for one whose UTC
    date falls outside years 1–9999 (``0001-01-01T00:00:00+01:00``)."""
    if v.tzinfo is None:
        return v.replace(tzinfo=UTC)
    try:
        return v.astimezone(UTC)
    except OverflowError:
        raise ValueError(f"{v.isoformat()} is outside the years 1 to 9999 in UTC") from None


def _iso_date(v: Any) -> Any:
    if not isinstance(v, date) and not (isinstance(v, str) and _ISO_D_RE.match(v)):
        raise ValueError(f"must be an ISO 8601 date such as 2021-05-19, got {str(v)[:40]!r}")
    return v


IsoDatetime = Annotated[datetime, BeforeValidator(_iso_datetime), AfterValidator(_as_utc)]
"""A date-time given as an ISO 8601 string (no Unix-time numbers, which pydantic would take), in UTC."""
IsoDate = Annotated[date, BeforeValidator(_iso_date)]
"""A date given as ``YYYY-MM-DD``."""

_DATASET = Field(None, max_length=64, description="dataset id; may be left out when the server serves one")
_CONFIG = Field(
    None,
    description="matching settings (shadowmatch.core.match.matching.MatchConfig): give only the fields to change from "
    "the defaults; unknown keys or bad values are a 422 naming config.KEY",
)


class DatasetSummary(BaseModel):
    id: str
    name: str
    build_id: str
    n_tiles: int
    bounds: list[float] = Field(description="[min_lon, min_lat, max_lon, max_lat] [deg]")
    zoom: int
    tilejson_url: str


class DatasetList(BaseModel):
    datasets: list[DatasetSummary]


class TileJSON(BaseModel):
    """TileJSON 3.0.0, plus shadowmatch's keys (TileJSON allows extra keys).

    ``vector_layers`` is always ``[]``: the tiles are not vector tiles and have no layers. The spec's text
    does not require the key for tiles without a layer concept, but its ``schema.json`` requires it for
    every TileJSON, so it is sent empty: validators pass, and a map library finds no layer to style.
    ``attribution`` is left out when the archive has none (the schema wants a string when it is there).
    """

    model_config = ConfigDict(extra="allow", protected_namespaces=())  # model_crs is a field (pydantic < 2.10 warned)

    tilejson: Literal["3.0.0"] = "3.0.0"
    name: str
    attribution: str | None = None
    scheme: Literal["xyz"] = "xyz"
    tiles: list[str]
    vector_layers: list[dict[str, Any]] = Field(
        default_factory=list,
        description="always empty: skymask tiles are not vector tiles (the key is required by TileJSON's schema)",
    )
    minzoom: int
    maxzoom: int
    bounds: list[float]
    center: list[int | float] = Field(description="[lon, lat, zoom]")  # int first: pydantic < 2.8 made 19 19.0
    id: str
    n_tiles: int
    tile_media_type: str
    points_per_side: int
    grid_spacing_m: float
    n_az: int
    quantisation: Any = Field(description="the archive's quantisation metadata, as stored")
    format_version: int
    build_id: str
    build_time: str | None = None
    height_datum: str | None = Field(default=None, description=(
        "the model's vertical datum ('msl', 'ellipsoidal', 'unknown'): where matching's automatic height offset "
        "starts"))
    height_offset_m: float | None = Field(default=None, description=(
        "an offset from the model's heights to ellipsoidal ones recorded at build time [m], if any"))
    model_crs: str | None = None
    manifest_url: str


class ManifestTile(BaseModel):
    z: int
    x: int
    y: int
    size_bytes: int
    etag: str = Field(description='strong ETag, quoted: "<32 hex>"')
    url: str


class Manifest(BaseModel):
    dataset: str
    build_id: str
    bbox: list[float] = Field(description="[min_lon, min_lat, max_lon, max_lat] [deg], as asked")
    zoom: int
    n_covered: int = Field(description="tile ids the bbox covers (whether or not the archive holds them)")
    n_tiles: int = Field(description="tiles listed: those the archive holds")
    total_bytes: int
    tiles: list[ManifestTile]


_NAV_RINEX = Field(None, description=(
    "broadcast navigation data for raw measurements, as the text of a RINEX 2/3 navigation file (merged with "
    "the server's own, SHADOWMATCH_NAV; at most SHADOWMATCH_MAX_NAV_REQUEST_BYTES)"))


class MatchRequest(BaseModel):
    """One epoch to match: observations (``epoch``) or Android raw measurements (``raw``), not both."""

    model_config = ConfigDict(extra="forbid")

    epoch: Epoch | None = Field(None, description="satellites seen (azimuth, elevation, C/N0, …) and an initial fix")
    raw: RawEpoch | None = Field(None, description=(
        "Android raw measurements (GnssClock + GnssMeasurement, names as Android spells them): the server forms "
        "pseudoranges, satellite positions and our SPP fix from broadcast navigation data"))
    nav_rinex: str | None = _NAV_RINEX
    dataset: str | None = _DATASET
    config: MatchConfig | None = _CONFIG

    @model_validator(mode="after")
    def _one_input(self) -> MatchRequest:
        if (self.epoch is None) == (self.raw is None):
            raise ValueError("give exactly one of 'epoch' (observations) and 'raw' (Android raw measurements)")
        if self.nav_rinex is not None and self.raw is None:
            raise ValueError("'nav_rinex' goes with 'raw' (raw measurements need it; observations do not)")
        return self


class BatchRequest(BaseModel):
    """Epochs to match, in time order, optionally restricted to a time window: observations (``epochs``) or
    Android raw measurements (``raw_epochs``), not both."""

    model_config = ConfigDict(extra="forbid")

    epochs: list[Epoch] | None = Field(None, description="at most SHADOWMATCH_MAX_BATCH_EPOCHS after the window is applied")
    raw_epochs: list[RawEpoch] | None = Field(None, description=(
        "Android raw measurements, one item per epoch (at most SHADOWMATCH_MAX_BATCH_EPOCHS after the window)"))
    nav_rinex: str | None = _NAV_RINEX
    dataset: str | None = _DATASET
    config: MatchConfig | None = _CONFIG
    start_utc: IsoDatetime | None = Field(None, description="keep epochs at or after this instant")
    end_utc: IsoDatetime | None = Field(None, description="keep epochs at or before this instant")

    @model_validator(mode="after")
    def _one_input(self) -> BatchRequest:
        if (self.epochs is None) == (self.raw_epochs is None):
            raise ValueError("give exactly one of 'epochs' (observations) and 'raw_epochs' (Android raw measurements)")
        if self.nav_rinex is not None and self.raw_epochs is None:
            raise ValueError("'nav_rinex' goes with 'raw_epochs' (raw measurements need it; observations do not)")
        return self


class NavFileInfo(BaseModel):
    name: str
    size_bytes: int
    systems: str = Field(description="RINEX letters of the systems with ephemerides, e.g. 'GRECJ'")
    first_toe_utc: str = Field(description="earliest time of ephemeris, ISO 8601")
    last_toe_utc: str = Field(description="latest time of ephemeris, ISO 8601")
    url: str


class NavList(BaseModel):
    """The broadcast navigation files the server matches raw measurements with."""

    files: list[NavFileInfo]
    coverage: str = Field(description="what they hold, e.g. 'GPS, BeiDou ephemerides from … to … UTC'")


class BatchResponse(BaseModel):
    dataset: str
    n_epochs: int
    n_ok: int
    fixes: list[Fix]
    nmea_stats: dict[str, Any] | None = Field(None, description="for an NMEA body: lines, records, epochs, skipped")


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class DatasetStatus(BaseModel):
    id: str
    n_tiles: int
    verified: bool
    n_corrupt: int
    problems: list[str]


class Readiness(BaseModel):
    status: Literal["ready", "not_ready"]
    datasets: list[DatasetStatus]
    message: str | None = None


def _nmea_sentence(body: str) -> str:
    """``$body*hh`` with its checksum (XOR of the characters between ``$`` and ``*``)."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"${body}*{c:02X}"


def nmea_example() -> str:
    """A small NMEA log that ``POST /v1/match/batch`` reads as one epoch (the OpenAPI example of the
    ``text/plain`` body): checksums computed, never typed by hand."""
    return "\r\n".join(_nmea_sentence(s) for s in (
        "GPGGA,023000.00,2217.8500,N,11410.3200,E,1,08,0.9,5.0,M,2.0,M,,",
        "GPRMC,023000.00,A,2217.8500,N,11410.3200,E,0.0,0.0,190521,,,A",
        "GPGSV,2,1,08,01,45,120,42,05,30,200,35,09,60,300,40,12,20,030,",
        "GPGSV,2,2,08,15,70,090,45,17,15,250,28,20,40,010,38,23,25,160,",
    )) + "\r\n"
