"""The result of matching one epoch: a position with its uncertainty and quality.

Used by the core's matching, the CLI's CSV output, the server's ``/match`` and the client SDK.
"""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["Fix", "Quality"]

Quality = Literal["good", "fair", "poor", "conventional", "none"]
"""What a fix promises (:mod:`shadowmatch.core.match.integrity`, measured in docs/matching.md): ``good`` and ``fair``
passed every consistency test (95 % radius ≤ 5 m and ≥ 6 satellites, ≤ 15 m); ``poor`` failed one (its
covariance is widened to hold the other estimate) or is wider; ``conventional`` is the conventional fix where
shadow matching had no evidence (outside the archive's coverage); ``none``: no fix."""


class Fix(BaseModel):
    """A shadow-matching fix for one epoch.

    When ``ok`` is false the coordinates are None and ``reason`` says why (no satellites above the mask, no
    initial fix, …). A ``conventional`` fix is the initial fix itself, with ``reason`` saying why shadow matching
    had none; a ``poor`` fix's ``reason`` names the consistency test it failed.
    """

    model_config = ConfigDict(extra="forbid")

    utc: datetime
    gps_millis: float | None = None
    ok: bool
    reason: str | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    h_m: float | None = Field(
        default=None,
        description="height [m]: the candidate's height in the archive's vertical datum plus the height offset "
        "matching used (MatchConfig.height_offset_m, automatic by default: shadowmatch.core.match.datum), i.e. ellipsoidal; "
        "a conventional fix's own height",
    )
    cov_en_m2: list[list[float]] | None = Field(default=None, description="2×2 east/north covariance [m²]")
    sigma_east_m: float | None = None
    sigma_north_m: float | None = None
    ellipse_semi_major_m: float | None = Field(default=None, description="1-σ error ellipse semi-major axis [m]")
    ellipse_semi_minor_m: float | None = Field(default=None, description="1-σ error ellipse semi-minor axis [m]")
    ellipse_azimuth_deg: float | None = Field(default=None, description="azimuth of the semi-major axis [deg]")
    radius95_m: float | None = Field(default=None, description="radius holding the fix with 95 % probability [m]")
    n_candidates: int = 0
    n_top: int = Field(default=0, description="candidates sharing the top score")
    n_satellites: int = Field(default=0, description="satellites above the elevation mask that were scored")
    score: float | None = None
    quality: Quality = "none"
    scheme: str = ""
    filter: str = "none"
    init_lat_deg: float | None = None
    init_lon_deg: float | None = None
    street_azimuth_deg: float | None = Field(
        default=None, description="street axis used by matching [deg, clockwise from north, in [0, 180)]"
    )
    search_radius_m: float | None = Field(
        default=None, description="radius of the search circle about the initial fix [m] (sized from its covariance)"
    )
