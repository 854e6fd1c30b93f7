"""The one observation model: what a receiver saw in one epoch.

Used by matching, the CLI and the server's ``/match``. Every reader (NMEA, Android GnssLogger,
RINEX + navigation, JSON Lines) produces :class:`Epoch` objects.

Fields carry units in their names. Azimuth is clockwise from true north in [0, 360) [deg];
elevation in [-90, 90] [deg]; C/N0 in [0, 70] [dB-Hz]; heights of fixes are ellipsoidal [m].
The JSON Lines form (one ``Epoch`` as JSON per line) is documented in ``docs/observations.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from enum import StrEnum
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = [
    "GPS_EPOCH",
    "SECONDS_PER_WEEK",
    "Constellation",
    "Epoch",
    "InitialFix",
    "ReadStats",
    "SatelliteObs",
    "gps_millis_to_utc",
    "utc_to_gps_millis",
]

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
"""Start of GPS time."""
SECONDS_PER_WEEK = 604800.0
"""Length of a GPS week [s]: time of week = GPS seconds mod this."""

# (UTC instant from which it applies, GPS − UTC [s]).
_LEAP_SECONDS: tuple[tuple[datetime, int], ...] = tuple(
    (datetime(*d, tzinfo=UTC), s)
    for d, s in [
        ((1981, 7, 1), 1), ((1982, 7, 1), 2), ((1983, 7, 1), 3), ((1985, 7, 1), 4), ((1988, 1, 1), 5),
        ((1990, 1, 1), 6), ((1991, 1, 1), 7), ((1992, 7, 1), 8), ((1993, 7, 1), 9), ((1994, 7, 1), 10),
        ((1996, 1, 1), 11), ((1997, 7, 1), 12), ((1999, 1, 1), 13), ((2006, 1, 1), 14), ((2009, 1, 1), 15),
        ((2012, 7, 1), 16), ((2015, 7, 1), 17), ((2017, 1, 1), 18),
    ]
)


def _leap_at_utc(utc: datetime) -> int:
    s = 0
    for start, n in _LEAP_SECONDS:
        if utc >= start:
            s = n
    return s


def utc_to_gps_millis(utc: datetime) -> float:
    """Milliseconds of GPS time since 1980-01-06 for a UTC instant (naive datetimes are taken as UTC)."""
    if utc.tzinfo is None:
        utc = utc.replace(tzinfo=UTC)
    return ((utc - GPS_EPOCH).total_seconds() + _leap_at_utc(utc)) * 1000.0


def gps_millis_to_utc(gps_millis: float) -> datetime:
    """The UTC instant of a GPS time in milliseconds since 1980-01-06."""
    approx = GPS_EPOCH + timedelta(milliseconds=gps_millis)
    leap = _leap_at_utc(approx - timedelta(seconds=_leap_at_utc(approx)))
    return approx - timedelta(seconds=leap)


class Constellation(StrEnum):
    """GNSS constellations, by their RINEX system letter."""

    GPS = "G"
    GLONASS = "R"
    GALILEO = "E"
    BEIDOU = "C"
    QZSS = "J"
    SBAS = "S"
    NAVIC = "I"


def _finite(v: float | None, name: str) -> float | None:
    if v is not None and not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v}")
    return v


class SatelliteObs(BaseModel):
    """One satellite (one signal) in one epoch."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    constellation: Constellation
    prn: Annotated[int, Field(ge=1, le=400, description="PRN / svid within its constellation")]
    signal: Annotated[str | None, Field(max_length=8, description="band or signal, e.g. 'L1C', '1C', 'B1I'")] = None
    az_deg: Annotated[float, Field(ge=0.0, lt=360.0, description="azimuth, clockwise from true north [deg]")]
    el_deg: Annotated[float, Field(ge=-90.0, le=90.0, description="elevation [deg]")]
    cn0_dbhz: Annotated[float | None, Field(ge=0.0, le=70.0, description="carrier-to-noise density [dB-Hz]")] = None
    tracked: bool = Field(description="the receiver tracks this signal (has a C/N0)")
    pseudorange_m: Annotated[float | None, Field(gt=0.0, lt=1.0e8, description="pseudorange [m]")] = None
    # What 3D-mapping-aided ranging needs (RINEX + navigation data give it; see docs/observations.md)
    pr_corrected_m: Annotated[float | None, Field(gt=0.0, lt=1.0e8, description=(
        "pseudorange corrected for the satellite clock and group delay, the ionosphere, the troposphere and "
        "Earth rotation: the geometric range to sat_ecef_m plus the receiver clock, multipath/NLOS delay and "
        "noise [m]"))] = None
    sat_ecef_m: tuple[float, float, float] | None = Field(
        default=None, description="satellite position at signal transmission, ECEF [m]")
    range_rate_mps: Annotated[float | None, Field(ge=-1.0e4, le=1.0e4, description=(
        "pseudorange rate from the Doppler shift, corrected for the satellite clock drift [m/s]"))] = None
    sat_vel_ecef_mps: tuple[float, float, float] | None = Field(
        default=None, description="satellite velocity, ECEF [m/s]")

    @field_validator("az_deg", "el_deg", "cn0_dbhz", "pseudorange_m", "pr_corrected_m", "range_rate_mps")
    @classmethod
    def _check_finite(cls, v: float | None, info: Any) -> float | None:
        return _finite(v, info.field_name)

    @field_validator("sat_ecef_m", "sat_vel_ecef_mps")
    @classmethod
    def _check_vector(cls, v: tuple[float, float, float] | None, info: Any) -> tuple[float, float, float] | None:
        if v is not None:
            if not all(math.isfinite(x) for x in v):
                raise ValueError(f"{info.field_name} must hold finite numbers, got {v}")
            if info.field_name == "sat_ecef_m" and not 1.0e7 < math.hypot(*v) < 1.0e8:
                raise ValueError(f"sat_ecef_m must be a satellite position 10,000–100,000 km from the Earth's centre, "
                                 f"got {math.hypot(*v) / 1000:.0f} km")
            if info.field_name == "sat_vel_ecef_mps" and math.hypot(*v) > 1.0e4:
                raise ValueError(f"sat_vel_ecef_mps must be below 10 km/s, got {math.hypot(*v):.0f} m/s")
        return v

    @property
    def sat_id(self) -> str:
        """'G05', 'E11', …"""
        return f"{self.constellation.value}{self.prn:02d}"


class InitialFix(BaseModel):
    """A conventional position fix: the starting point of shadow matching."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lat_deg: Annotated[float, Field(ge=-90.0, le=90.0)]
    lon_deg: Annotated[float, Field(ge=-180.0, le=180.0)]
    h_m: Annotated[float | None, Field(ge=-1000.0, le=20000.0, description="ellipsoidal height [m]")] = None
    accuracy_m: Annotated[float | None, Field(gt=0.0, le=10000.0, description="1-σ horizontal [m]")] = None
    cov_en_m2: Annotated[
        list[list[float]] | None,
        Field(description="2×2 east/north covariance [m²], row-major [[ee, en], [ne, nn]]"),
    ] = None
    source: Annotated[str, Field(max_length=32, description="'nmea', 'android', 'spp', 'user', …")] = "user"

    @field_validator("lat_deg", "lon_deg", "h_m", "accuracy_m")
    @classmethod
    def _check_finite(cls, v: float | None, info: Any) -> float | None:
        return _finite(v, info.field_name)

    @field_validator("cov_en_m2")
    @classmethod
    def _check_cov(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is None:
            return v
        if len(v) != 2 or any(len(r) != 2 for r in v):
            raise ValueError("cov_en_m2 must be a 2×2 matrix [[ee, en], [ne, nn]]")
        a = np.asarray(v, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError("cov_en_m2 must hold finite numbers")
        if a[0, 0] <= 0 or a[1, 1] <= 0 or a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0] <= 0:
            raise ValueError("cov_en_m2 must be positive definite")
        return v

    def cov_matrix_m2(self) -> NDArray[np.float64]:
        """The 2×2 east/north covariance [m²]: ``cov_en_m2``, else ``accuracy_m``² · I, else 10² m² · I."""
        if self.cov_en_m2 is not None:
            return np.asarray(self.cov_en_m2, dtype=np.float64)
        s = self.accuracy_m if self.accuracy_m is not None else 10.0
        return np.eye(2) * s * s


class Epoch(BaseModel):
    """One epoch: time, satellites and an optional initial fix."""

    model_config = ConfigDict(extra="forbid")

    utc: datetime = Field(description="UTC instant, ISO 8601")
    gps_millis: float | None = Field(default=None, description="GPS time [ms since 1980-01-06]")
    satellites: list[SatelliteObs] = Field(default_factory=list)
    fix: InitialFix | None = None
    velocity_enu_mps: tuple[float, float, float] | None = Field(
        default=None, description="receiver velocity east/north/up [m/s] (Doppler solution, NMEA RMC, Android Fix)")
    velocity_sigma_mps: Annotated[float | None, Field(gt=0.0, le=100.0, description=(
        "1-σ of each horizontal velocity component [m/s]"))] = None
    source: str | None = Field(default=None, max_length=64, description="reader and file it came from")

    @field_validator("utc")
    @classmethod
    def _utc_aware(cls, v: datetime) -> datetime:
        if v.tzinfo is None:
            return v.replace(tzinfo=UTC)
        try:
            return v.astimezone(UTC)
        except OverflowError:  # 0001-01-01T00:00:00+01:00: a ValueError, so that pydantic names the field
            raise ValueError(f"{v.isoformat()} is outside the years 1 to 9999 in UTC") from None

    @field_validator("velocity_enu_mps")
    @classmethod
    def _check_velocity(cls, v: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if v is not None and not (all(math.isfinite(x) for x in v) and math.hypot(*v) <= 200.0):
            raise ValueError(f"velocity_enu_mps must be finite and below 200 m/s, got {v}")
        return v

    @model_validator(mode="after")
    def _fill_gps_millis(self) -> Epoch:
        if self.gps_millis is None:
            self.gps_millis = utc_to_gps_millis(self.utc)
        elif not math.isfinite(self.gps_millis):
            raise ValueError("gps_millis must be a finite number")
        return self

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The satellites as arrays: ``az_deg``, ``el_deg``, ``cn0_dbhz`` (NaN where unknown) float64
        (n,), ``tracked`` bool (n,), and ``sat_id`` str (n,)."""
        s = self.satellites
        return {
            "az_deg": np.array([o.az_deg for o in s], dtype=np.float64),
            "el_deg": np.array([o.el_deg for o in s], dtype=np.float64),
            "cn0_dbhz": np.array([np.nan if o.cn0_dbhz is None else o.cn0_dbhz for o in s], dtype=np.float64),
            "tracked": np.array([o.tracked for o in s], dtype=bool),
            "sat_id": np.array([o.sat_id for o in s], dtype=str),
        }


@dataclass
class ReadStats:
    """What a reader did with its input: counts of lines, records used, epochs, and skips by reason.

    Readers never crash on a bad line: they skip it and count it here under a short reason
    (``'bad_checksum'``, ``'truncated'``, ``'garbage'``, ``'unknown_sentence'``, ``'bad_field'``, …).
    """

    lines: int = 0
    records: int = 0
    epochs: int = 0
    skipped: dict[str, int] = field(default_factory=dict)

    def skip(self, reason: str, n: int = 1) -> None:
        """Count ``n`` skipped lines or records under ``reason``."""
        self.skipped[reason] = self.skipped.get(reason, 0) + n

    @property
    def n_skipped(self) -> int:
        """All skipped lines or records."""
        return sum(self.skipped.values())

    def merge(self, other: ReadStats) -> None:
        """Add another reader's counts to these."""
        self.lines += other.lines
        self.records += other.records
        self.epochs += other.epochs
        for k, v in other.skipped.items():
            self.skip(k, v)

    def summary(self) -> str:
        """One line: ``'1234 lines, 1200 records, 60 epochs; skipped: bad_checksum 3, garbage 1'``."""
        s = f"{self.lines} lines, {self.records} records, {self.epochs} epochs"
        if self.skipped:
            s += "; skipped: " + ", ".join(f"{k} {v}" for k, v in sorted(self.skipped.items()))
        return s
