"""Accuracy metrics of fixes against truth: availability, horizontal, along- and cross-street errors.

Errors are computed in the local east/north frame at each truth point (:mod:`shadowmatch.core.geodesy`).
The street direction per epoch comes from (``street=``): ``'given'`` (one azimuth for all), ``'truth'``
(the truth file's ``street_azimuth_deg`` column), ``'heading'`` (the truth trajectory's direction of
travel), ``'skymask'`` (the most open axis of the boundary at the truth point, from an archive, with
:func:`shadowmatch.core.positioning.street_axis_from_skymask`), ``'est'`` (the fix file's
``street_azimuth_deg``), or ``'auto'`` (the first of truth, heading, skymask, est that is available).
Cross-street error is the component perpendicular to the street; success rates are the shares of
fixes with ``|cross| ≤ 1 … 5 m`` (the 2013 paper's "correct side of the street" is ≤ 5 m and
"footpath versus lane" ≤ 2 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.archive import TileSource
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.positioning import street_axis_from_skymask
from shadowmatch.evaluation.tables import WEEK_S, FixTable, Truth

__all__ = ["ErrorSet", "StreetSource", "error_stats", "match_truth", "static_truth", "street_axes"]

F64 = NDArray[np.float64]
StreetSource = Literal["auto", "given", "truth", "heading", "skymask", "est"]


def match_truth(truth: Truth, est: FixTable, max_dt_s: float = 0.5) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pairs (truth index, est index) with times within ``max_dt_s`` [s] (nearest truth per fix)."""
    t_est = est.gps_millis / 1000.0
    if truth.tow_only:
        t_est = np.mod(t_est, WEEK_S)
    order = np.argsort(truth.t_s)
    ts = truth.t_s[order]
    if len(ts) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    k = np.clip(np.searchsorted(ts, t_est), 1, max(1, len(ts) - 1))
    k0 = np.clip(k - 1, 0, len(ts) - 1)
    k1 = np.clip(k, 0, len(ts) - 1)
    pick = np.where(np.abs(ts[k0] - t_est) <= np.abs(ts[k1] - t_est), k0, k1)
    ok = np.abs(ts[pick] - t_est) <= max_dt_s
    ti = order[pick[ok]]
    ei = np.flatnonzero(ok)
    return ti.astype(np.int64), ei.astype(np.int64)


def static_truth(truth: Truth, est: FixTable) -> Truth:
    """A truth with one row per fix at the truth's mean position (a static receiver)."""
    n = len(est.gps_millis)
    t = est.gps_millis / 1000.0
    if truth.tow_only:
        t = np.mod(t, WEEK_S)
    az = truth.street_azimuth_deg[np.isfinite(truth.street_azimuth_deg)]
    return Truth(
        t, np.full(n, float(np.mean(truth.lat_deg))), np.full(n, float(np.mean(truth.lon_deg))),
        np.full(n, float(np.nanmean(truth.h_m)) if np.any(np.isfinite(truth.h_m)) else np.nan),
        np.full(n, float(az[0]) if len(az) else np.nan), np.zeros(n, np.int64), np.zeros(n, np.int64), truth.tow_only,
    )


def _heading(truth: Truth) -> F64:
    out = np.full(len(truth.t_s), np.nan)
    for site in np.unique(truth.site):
        idx = np.flatnonzero(truth.site == site)
        idx = idx[np.argsort(truth.t_s[idx])]
        if len(idx) < 2:
            continue
        e, n, _ = geodetic_to_enu(truth.lat_deg[idx], truth.lon_deg[idx], 0.0, truth.lat_deg[idx[0]],
                                  truth.lon_deg[idx[0]], 0.0)
        de = np.gradient(e)
        dn = np.gradient(n)
        moving = np.hypot(de, dn) > 0.05
        out[idx[moving]] = np.degrees(np.arctan2(de[moving], dn[moving])) % 180.0
    return out


def street_axes(
    truth: Truth,
    ti: NDArray[np.int64],
    est: FixTable,
    ei: NDArray[np.int64],
    street: StreetSource = "auto",
    *,
    azimuth_deg: float | None = None,
    tiles: TileSource | None = None,
) -> F64:
    """Street azimuth [deg, in [0, 180)] for each matched pair (NaN where unknown)."""
    n = len(ti)
    if street == "given" or azimuth_deg is not None:
        if azimuth_deg is None:
            raise InputError("street='given' needs a street azimuth")
        return np.full(n, azimuth_deg % 180.0)
    cands: list[tuple[str, F64]] = []
    if street in ("auto", "truth"):
        cands.append(("truth", truth.street_azimuth_deg[ti]))
    if street in ("auto", "heading"):
        cands.append(("heading", _heading(truth)[ti]))
    if street in ("auto", "skymask") and tiles is not None:
        from shadowmatch.evaluation.simulate import boundary_at

        sk = np.full(n, np.nan)
        cache: dict[tuple[float, float], float] = {}
        for j, t in enumerate(ti):
            key = (round(float(truth.lat_deg[t]), 7), round(float(truth.lon_deg[t]), 7))
            if key not in cache:
                b = boundary_at(tiles, key[0], key[1])
                cache[key] = math.nan if b is None else street_axis_from_skymask(b[0])
            sk[j] = cache[key]
        cands.append(("skymask", sk))
    elif street == "skymask":
        raise InputError("street='skymask' needs an archive (--archive)")
    if street in ("auto", "est"):
        cands.append(("est", est.street_azimuth_deg[ei]))
    out = np.full(n, np.nan)
    for _, v in cands:
        fill = ~np.isfinite(out) & np.isfinite(v)
        out[fill] = v[fill]
    return out


@dataclass
class ErrorSet:
    """Errors of one estimate series against the truth: ``horizontal_m``, ``along_m``, ``cross_m``
    (signed), each (n_matched,) with NaN where the estimate has no fix; ``n_epochs``."""

    horizontal_m: F64
    along_m: F64
    cross_m: F64
    n_epochs: int

    @classmethod
    def compute(cls, truth: Truth, ti: NDArray[np.int64], lat: F64, lon: F64, axis_deg: F64) -> ErrorSet:
        n = len(ti)
        hz = np.full(n, np.nan)
        al = np.full(n, np.nan)
        cr = np.full(n, np.nan)
        ok = np.isfinite(lat) & np.isfinite(lon)
        for j in np.flatnonzero(ok):
            t = ti[j]
            de, dn, _ = geodetic_to_enu(lat[j], lon[j], 0.0, truth.lat_deg[t], truth.lon_deg[t], 0.0)
            hz[j] = math.hypot(float(de), float(dn))
            if math.isfinite(axis_deg[j]):
                th = math.radians(axis_deg[j])
                al[j] = float(de) * math.sin(th) + float(dn) * math.cos(th)
                cr[j] = float(de) * math.cos(th) - float(dn) * math.sin(th)
        return cls(hz, al, cr, n)


def _stats(v: F64) -> dict[str, float | None]:
    a = np.abs(v[np.isfinite(v)])
    if len(a) == 0:
        return {"mean_abs_m": None, "rms_m": None, "p50_m": None, "p95_m": None}
    return {
        "mean_abs_m": float(a.mean()),
        "rms_m": float(np.sqrt(np.mean(a * a))),
        "p50_m": float(np.percentile(a, 50)),
        "p95_m": float(np.percentile(a, 95)),
    }


def error_stats(es: ErrorSet) -> dict[str, Any]:
    """Availability, horizontal/along/cross statistics and success rates |cross| ≤ 1…5 m."""
    ok = np.isfinite(es.horizontal_m)
    cr = np.abs(es.cross_m[np.isfinite(es.cross_m)])
    return {
        "n_epochs": es.n_epochs,
        "n_fixes": int(ok.sum()),
        "availability": float(ok.mean()) if es.n_epochs else 0.0,
        "horizontal": _stats(es.horizontal_m),
        "along": _stats(es.along_m),
        "cross": _stats(es.cross_m),
        "success_cross": {f"le_{k}m": (float(np.mean(cr <= k)) if len(cr) else None) for k in range(1, 6)},
    }
