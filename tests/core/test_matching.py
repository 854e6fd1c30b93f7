"""match_epoch on a generated canyon with hand-made observations, and the config's validation.

Matching on simulated observations is tested with the simulator, in tests/tools/test_matching_simulated.py.
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest
from pydantic import ValidationError

from shadowmatch.core.match.candidates import SearchArea, gather_candidates
from shadowmatch.core.match.matching import MatchConfig, match_epoch
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
from tests.support.canyon import canyon_cross_m, canyon_latlon

T0 = datetime(2024, 5, 1, 3, 0, tzinfo=UTC)


_ll = canyon_latlon
_cross = canyon_cross_m


def test_config_validation() -> None:
    with pytest.raises(ValidationError):
        MatchConfig(radius_m=0.5)
    with pytest.raises(ValidationError):
        MatchConfig(scheme="ss44")  # type: ignore[arg-type]
    with pytest.raises(ValidationError):
        MatchConfig(scheme="prob", score_matrix=[[1, 0], [0, 1]])
    with pytest.raises(ValidationError):
        MatchConfig(score_matrix=[[1, 0, 0, 0]])
    with pytest.raises(ValidationError):
        MatchConfig(cn0_threshold_dbhz=99.0)
    with pytest.raises(ValidationError):
        MatchConfig(p_min=0.4, p_max=0.55, p_diffracted=2.0)
    assert MatchConfig(cn0_threshold_dbhz="auto").scoring.cn0_threshold_dbhz == "auto"
    assert MatchConfig(scheme="ss33").scoring.resolved_estimator() == "top_mean"
    assert MatchConfig().scoring.scheme == "prob" and MatchConfig().scoring.p_untracked == 0.1
    assert MatchConfig(scheme="prob").scoring.resolved_estimator() == "weighted"


def test_hand_made_epoch_finds_the_right_side(canyon) -> None:
    """Satellites low in the east and west: tracked only where the truth (west footpath) sees them."""
    lat, lon = _ll(-8.5, 0.0)
    c = gather_candidates(canyon, lat, lon, SearchArea.circle(3.0))
    j = c.nearest(0.0, 0.0)
    az = np.arange(5.0, 360.0, 10.0)
    el = np.full(len(az), 40.0)
    b = c.boundary_at(az)[j]
    sats = [SatelliteObs(constellation=Constellation.GPS, prn=k + 1, az_deg=float(a), el_deg=float(e),
                         cn0_dbhz=45.0 if e > bb + 1 else None, tracked=bool(e > bb + 1))
            for k, (a, e, bb) in enumerate(zip(az, el, b, strict=True))]
    init = _ll(3.0, 2.0)  # initial fix on the wrong side of the centre line
    ep = Epoch(utc=T0, satellites=sats, fix=InitialFix(lat_deg=init[0], lon_deg=init[1], accuracy_m=10.0))
    for scheme in ("ss22", "ss23", "ss32", "ss33", "prob"):
        cfg = MatchConfig(scheme=scheme, elevation_mask_deg=5.0)
        if scheme == "prob":  # with untracked satellites: without them only tracked ones tell the sides apart
            cfg = cfg.updated(p_untracked=0.1)
        fix = match_epoch(ep, canyon, cfg)
        assert fix.ok
        assert abs(_cross(fix, lat, lon)) < 2.5, scheme
