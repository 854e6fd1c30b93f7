"""Accuracy metrics of fixes against truth: availability, horizontal, along- and cross-street errors.

Errors are computed in the local east/north frame at each truth point (:mod:`shadowmatch.core.geodesy`).
The street direction per epoch comes from (``street=``): ``'given'`` (one azimuth for all), ``'truth'``
(the truth file's ``street_azimuth_deg`` column), ``'heading'`` (the truth trajectory's direction of
travel), ``'skymask'`` (the most open axis of the boundary at the truth point, from an archive, with
:func:`shadowmatch.core.match.street.street_axis_from_skymask`), ``'est'`` (the fix file's
``street_azimuth_deg``), or ``'auto'`` (the first of truth, heading, skymask, est that is available).
Cross-street error is the component perpendicular to the street; success rates are the shares of
fixes with ``|cross| ≤ 1 … 5 m`` (the 2013 paper's "correct side of the street" is ≤ 5 m and
"footpath versus lane" ≤ 2 m).

Epochs without a fix: by default they only lower the availability and the errors cover the epochs
with a fix. With a fallback (``ErrorSet.compute(..., fallback_lat=…, fallback_lon=…)``, or
``compare(..., fallback=True)``: the epoch's own conventional fix) an epoch without a shadow-matching
fix counts with the fallback's error, as a device that reports its conventional position would;
``availability`` stays the share of epochs with a fix of their own and ``n_fallback`` says how many
fell back. :func:`compare` scores several fix tables and the conventional fix on one truth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.street import StreetFrame, street_axis_from_skymask
from shadowmatch.core.obs.observations import SECONDS_PER_WEEK
from shadowmatch.core.tiles.archive import TileSource
from shadowmatch.evaluation.tables import FixTable, Truth

__all__ = [
    "ErrorSet", "StreetSource", "compare", "error_stats", "match_truth", "nearest_truth", "static_truth", "street_axes",
]

StreetSource = Literal["auto", "given", "truth", "heading", "skymask", "est"]


def nearest_truth(truth: Truth, gps_millis: Any) -> tuple[NDArray[np.int64], F64]:
    """For each time (n,) [ms of GPS time]: the index of the nearest truth row (n,) and |Δt| (n,) [s].

    Times are reduced to the time of week when the truth has only that. The truth must not be empty."""
    t_est = np.asarray(gps_millis, dtype=np.float64) / 1000.0
    if truth.tow_only:
        t_est = np.mod(t_est, SECONDS_PER_WEEK)
    order = np.argsort(truth.t_s)
    ts = truth.t_s[order]
    if len(ts) == 0:
        raise InputError("the truth has no rows")
    k = np.clip(np.searchsorted(ts, t_est), 1, max(1, len(ts) - 1))
    k0 = np.clip(k - 1, 0, len(ts) - 1)
    k1 = np.clip(k, 0, len(ts) - 1)
    pick = np.where(np.abs(ts[k0] - t_est) <= np.abs(ts[k1] - t_est), k0, k1)
    return order[pick].astype(np.int64), np.abs(ts[pick] - t_est)


def match_truth(truth: Truth, est: FixTable, max_dt_s: float = 0.5) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pairs (truth index, est index) with times within ``max_dt_s`` [s] (nearest truth per fix)."""
    if len(truth.t_s) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ti, dt_s = nearest_truth(truth, est.gps_millis)
    ok = dt_s <= max_dt_s
    return ti[ok], np.flatnonzero(ok).astype(np.int64)


def static_truth(truth: Truth, est: FixTable) -> Truth:
    """A truth with one row per fix at the truth's mean position (a static receiver)."""
    n = len(est.gps_millis)
    t = est.gps_millis / 1000.0
    if truth.tow_only:
        t = np.mod(t, SECONDS_PER_WEEK)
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
        from shadowmatch.evaluation.simulation import boundary_at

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
    (signed), each (n_matched,) with NaN where the estimate has no fix (and no fallback);
    ``n_epochs``; ``fallback`` (n_matched,) bool, True where the error is the fallback position's
    because the estimate had no fix (None: no fallback was given). From :meth:`compute` also, per pair, the
    positions compared: ``t_s`` (the truth's time [s]), ``lat_deg``/``lon_deg`` (the estimate, or its fallback;
    NaN without either) and ``truth_lat_deg``/``truth_lon_deg``, for :mod:`shadowmatch.evaluation.frames`
    (DataFrames, GeoJSON)."""

    horizontal_m: F64
    along_m: F64
    cross_m: F64
    n_epochs: int
    fallback: NDArray[np.bool_] | None = None
    t_s: F64 | None = None
    lat_deg: F64 | None = None
    lon_deg: F64 | None = None
    truth_lat_deg: F64 | None = None
    truth_lon_deg: F64 | None = None

    @classmethod
    def compute(cls, truth: Truth, ti: NDArray[np.int64], lat: F64, lon: F64, axis_deg: F64, *,
                fallback_lat: F64 | None = None, fallback_lon: F64 | None = None) -> ErrorSet:
        """Errors of (lat, lon) [deg] (n_matched,) against truth rows ``ti`` with the street axes
        ``axis_deg`` [deg]; where lat/lon are NaN and ``fallback_lat``/``fallback_lon`` (n_matched,)
        are given and finite, the fallback position is used instead (and flagged in ``fallback``)."""
        lat = np.asarray(lat, dtype=np.float64)
        lon = np.asarray(lon, dtype=np.float64)
        fb: NDArray[np.bool_] | None = None
        if fallback_lat is not None or fallback_lon is not None:
            if fallback_lat is None or fallback_lon is None:
                raise InputError("a fallback needs both fallback_lat and fallback_lon")
            flat = np.asarray(fallback_lat, dtype=np.float64)
            flon = np.asarray(fallback_lon, dtype=np.float64)
            if flat.shape != lat.shape or flon.shape != lon.shape:
                raise InputError(f"fallback positions have shape {flat.shape}, the estimates {lat.shape}")
            fb = ~(np.isfinite(lat) & np.isfinite(lon)) & np.isfinite(flat) & np.isfinite(flon)
            lat = np.where(fb, flat, lat)
            lon = np.where(fb, flon, lon)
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
                a_m, c_m = StreetFrame(float(axis_deg[j])).to_along_across(float(de), float(dn))
                al[j], cr[j] = float(a_m), float(c_m)
        ti = np.asarray(ti, dtype=np.int64)
        return cls(hz, al, cr, n, fb, truth.t_s[ti].astype(np.float64), lat, lon,
                   truth.lat_deg[ti].astype(np.float64), truth.lon_deg[ti].astype(np.float64))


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
    """Availability, horizontal/along/cross statistics and success rates |cross| ≤ 1…5 m.

    ``availability``/``n_fixes`` count the estimate's own fixes; with a fallback, ``n_fallback``
    epochs used the fallback position and the statistics include them (``with_fallback`` True).
    """
    has = np.isfinite(es.horizontal_m)
    fb = es.fallback if es.fallback is not None else np.zeros(len(has), dtype=bool)
    own = has & ~fb
    cr = np.abs(es.cross_m[np.isfinite(es.cross_m)])
    return {
        "n_epochs": es.n_epochs,
        "n_fixes": int(own.sum()),
        "availability": float(own.mean()) if es.n_epochs else 0.0,
        "with_fallback": es.fallback is not None,
        "n_fallback": int(fb.sum()),
        "horizontal": _stats(es.horizontal_m),
        "along": _stats(es.along_m),
        "cross": _stats(es.cross_m),
        "success_cross": {f"le_{k}m": (float(np.mean(cr <= k)) if len(cr) else None) for k in range(1, 6)},
    }


def compare(
    truth: Truth,
    ests: Mapping[str, FixTable],
    *,
    street: StreetSource = "auto",
    azimuth_deg: float | None = None,
    tiles: TileSource | None = None,
    max_dt_s: float = 0.5,
    static: bool = False,
    fallback: bool = False,
    conventional: str | None = "conventional",
) -> dict[str, ErrorSet]:
    """Errors of each fix table in ``ests`` ({label: table}) against ``truth``, paired by time
    (:func:`match_truth`, within ``max_dt_s`` [s]), with street axes from ``street``
    (:func:`street_axes`). ``static``: the truth's mean position applies to every fix
    (:func:`static_truth`). ``fallback``: an epoch without a fix counts with its initial
    (conventional) fix. ``conventional``: the label under which the first table's initial fixes are
    scored too, first in the result (None: not scored). Raises :class:`InputError` if a table has
    no fix near a truth time.
    """
    out: dict[str, ErrorSet] = {}
    for k, (label, est) in enumerate(ests.items()):
        tr = static_truth(truth, est) if static else truth
        ti, ei = match_truth(tr, est, max_dt_s)
        if len(ti) == 0:
            raise InputError(f"{label}: no fix is within {max_dt_s} s of a truth time")
        axis = street_axes(tr, ti, est, ei, street, azimuth_deg=azimuth_deg, tiles=tiles)
        init_lat, init_lon = est.init_lat_deg[ei], est.init_lon_deg[ei]
        if k == 0 and conventional is not None:
            out[conventional] = ErrorSet.compute(tr, ti, init_lat, init_lon, axis)
        if label in out:
            raise InputError(f"two results are labelled {label!r}")
        out[label] = ErrorSet.compute(tr, ti, est.lat_deg[ei], est.lon_deg[ei], axis,
                                      fallback_lat=init_lat if fallback else None,
                                      fallback_lon=init_lon if fallback else None)
    return out
