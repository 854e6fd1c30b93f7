"""The simulator: GNSS observations in a city from its skymask archive.

For each receiver position and epoch (static sites, or a walk along a path) the simulator takes
the satellites' azimuth and elevation (a broadcast ephemeris file, or the deterministic synthetic
constellation of :mod:`constellation`), the receiver's building boundary at the true position, and
draws what a receiver would report:

- **line of sight**: C/N0 falling from ``cn0_zenith_dbhz`` to ``cn0_horizon_dbhz`` with elevation;
- **diffraction** near an edge (either side of it): single knife-edge loss J(v) (ITU-R P.526),
  ``v = Δ·sqrt(2d/λ)`` with Δ the satellite's angle above (−) or below (+) the edge [rad] and ``d`` the
  edge's distance;
- **NLOS reflections** of blocked signals: present with probability ``p_reflection`` (switching on a
  ``reflection_period_s`` time scale, per satellite and site) with an extra loss drawn in
  ``reflection_loss_db``; the received power is the sum of the diffracted and reflected parts;
- **noise**: Gaussian C/N0 noise ``cn0_sigma_db``; a satellite is tracked when C/N0 ≥
  ``tracking_threshold_dbhz``;
- **pseudoranges** (``pseudoranges=True``): each tracked signal gets a corrected pseudorange
  (``SatelliteObs.pr_corrected_m``) from a satellite placed on its line of sight at a GPS orbit's range:
  the geometric range, a receiver clock (an offset drifting ``clock_drift_mps``), Gaussian noise with the
  core's LOS σ model at ``pr_sigma0_m``, and for a blocked signal an exponential excess delay of mean
  ``nlos_delay_m`` (reflections) or a small one near an edge (diffraction);
- **initial fix**: the truth plus an error with σ ``init_across_sigma_m`` across the street and
  ``init_along_sigma_m`` along it (time-correlated, first-order Gauss–Markov with
  ``init_corr_time_s``); the street axis from the truth's skymask (or the walk's heading).

The boundary at the truth is computed exactly from the tile's edge table with the core's reference
kernel (:func:`shadowmatch.core.tiles.edges.brute_force_bin_edges`), so truth positions need not lie on the
grid; visibility uses :mod:`shadowmatch.core.match.visibility`; geometry uses :mod:`shadowmatch.core.geodesy`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import enu_rotation, enu_to_geodetic, geodetic_to_ecef, geodetic_to_enu
from shadowmatch.core.match.ranging import pr_sigma_m
from shadowmatch.core.match.street import StreetFrame, street_axis_from_skymask
from shadowmatch.core.match.visibility import azimuth_bins
from shadowmatch.core.obs.observations import (
    Epoch,
    InitialFix,
    SatelliteObs,
    gps_millis_to_utc,
    utc_to_gps_millis,
)
from shadowmatch.core.tiles.archive import TileSource
from shadowmatch.core.tiles.edges import brute_force_bin_edges
from shadowmatch.evaluation.constellation import SkyGeometry, broadcast_sky, synthetic_sky

__all__ = [
    "SimParams",
    "SimResult",
    "TruthRow",
    "boundary_at",
    "simulate",
    "synthetic_footpath_sites",
    "synthetic_footpath_walks",
    "walk_path",
]

L1_WAVELENGTH_M = 0.1903


class SimParams(BaseModel):
    """Receiver and environment parameters of the simulator (units in the names)."""

    model_config = ConfigDict(extra="forbid")

    cn0_zenith_dbhz: float = Field(default=50.0, ge=10, le=70)
    cn0_horizon_dbhz: float = Field(default=42.0, ge=10, le=70)
    cn0_sigma_db: float = Field(default=2.0, ge=0, le=20)
    tracking_threshold_dbhz: float = Field(default=30.0, ge=0, le=60)
    p_reflection: float = Field(default=0.4, ge=0, le=1)
    reflection_loss_db: tuple[float, float] = (8.0, 20.0)
    reflection_period_s: float = Field(default=120.0, gt=0)
    init_across_sigma_m: float = Field(default=8.0, ge=0, le=1000)
    init_along_sigma_m: float = Field(default=3.0, ge=0, le=1000)
    init_corr_time_s: float = Field(default=30.0, ge=0)
    init_report: str = Field(default="accuracy", pattern="^(accuracy|covariance)$",
                             description="the initial fix reports 'accuracy' only, or its true 'covariance'")
    elevation_min_deg: float = Field(default=0.0, ge=-5, le=60)
    height_above_ground_m: float = Field(default=1.5, ge=0, le=100)
    pseudoranges: bool = True
    pr_sigma0_m: float = Field(default=0.5, gt=0, le=100)
    nlos_delay_m: float = Field(default=30.0, gt=0, le=1000)
    clock_drift_mps: float = Field(default=50.0, ge=-1e4, le=1e4)


@dataclass(frozen=True)
class TruthRow:
    """One truth record: time, position, the street axis at it, the site or walk index."""

    utc: datetime
    gps_millis: float
    lat_deg: float
    lon_deg: float
    h_m: float
    street_azimuth_deg: float
    site: int
    side: int = 0


@dataclass
class SimResult:
    """Simulated epochs (one list over all sites or the walk, in time order per site) and the truth."""

    epochs: list[Epoch] = field(default_factory=list)
    truth: list[TruthRow] = field(default_factory=list)


def boundary_at(tiles: TileSource, lat_deg: float, lon_deg: float) -> tuple[F64, F64, float] | None:
    """The exact boundary at (lat, lon): elevation (n_az,) [deg], edge distance (n_az,) [m] and the
    ground height [m], from the tile holding the point (its edge table and the nearest grid point's
    ground). None if the tile is missing or the point's nearest grid point is indoors."""
    scheme = tiles.scheme
    tid, idx = scheme.nearest_point(lon_deg, lat_deg)
    t = tiles.get_decoded(tid)
    if t is None:
        return None
    rows = np.flatnonzero(t.point_index == idx)
    if len(rows) == 0:
        return None
    lon_c, lat_c = scheme.tile_center(tid)
    e, n, _ = geodetic_to_enu(lat_deg, lon_deg, 0.0, lat_c, lon_c, 0.0)
    g = float(t.ground_h_m[rows[0]])
    pz = g + t.boundaries.height_above_ground_m
    _, el, dist = brute_force_bin_edges(
        np.array([float(e)]), np.array([float(n)]), np.array([pz]), t.boundaries.edges_m, t.n_az
    )
    return el[0], dist[0], g


def _knife_edge_db(v: F64) -> F64:
    """ITU-R P.526 single knife-edge loss [dB] (0 for v ≤ −0.78)."""
    out = 6.9 + 20.0 * np.log10(np.sqrt((v - 0.1) ** 2 + 1.0) + v - 0.1)
    return np.where(v > -0.78, out, 0.0)


def _u01(*key: object) -> float:
    h = hashlib.blake2b(repr(key).encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


_R_EARTH_M = 6_371_000.0
_R_ORBIT_M = 26_560_000.0


def _ranges(el_deg: F64) -> F64:
    """Range [m] from the ground to a satellite on a GPS orbit seen at elevation ``el_deg``."""
    s = np.sin(np.radians(el_deg))
    return np.asarray(-_R_EARTH_M * s + np.sqrt((_R_EARTH_M * s) ** 2 + _R_ORBIT_M**2 - _R_EARTH_M**2))


def _observe(
    sky: SkyGeometry, b_el: F64, b_dist: F64, p: SimParams, rng: np.random.Generator, t_s: float, site: int, seed: int,
    rx: tuple[float, float, float] | None = None,
) -> list[SatelliteObs]:
    bins = azimuth_bins(sky.az_deg, len(b_el))
    edge = b_el[bins]
    dist = np.where(np.isfinite(b_dist[bins]), b_dist[bins], 1e6)
    margin_rad = np.radians(sky.el_deg - edge)
    s = np.sin(np.radians(np.clip(sky.el_deg, 0, 90)))
    los_cn0 = p.cn0_horizon_dbhz + (p.cn0_zenith_dbhz - p.cn0_horizon_dbhz) * s
    has_edge = edge > 0.0
    v = np.where(has_edge, -margin_rad * np.sqrt(2.0 * dist / L1_WAVELENGTH_M), -10.0)
    direct = los_cn0 - _knife_edge_db(v)
    blocked = margin_rad <= 0
    out: list[SatelliteObs] = []
    noise = rng.normal(0.0, p.cn0_sigma_db, len(bins))
    ranging = p.pseudoranges and rx is not None
    if ranging:
        assert rx is not None
        lat, lon, h = rx
        x0 = np.asarray(geodetic_to_ecef(lat, lon, h), dtype=np.float64).reshape(3)
        az_r, el_r = np.radians(sky.az_deg), np.radians(sky.el_deg)
        u_enu = np.stack([np.cos(el_r) * np.sin(az_r), np.cos(el_r) * np.cos(az_r), np.sin(el_r)], axis=1)
        rng_m = _ranges(sky.el_deg)
        sat = x0[None, :] + (u_enu @ enu_rotation(lat, lon)) * rng_m[:, None]
        clock = 1.0e5 + p.clock_drift_mps * (t_s % 1000.0)  # drifting, wrapping every 1000 s
        # a stream of its own, so that switching pseudoranges on or off leaves every other draw as it was
        prng = np.random.default_rng([seed, site, round(t_s * 1000.0) % 2**62])
        pr_noise = prng.normal(0.0, 1.0, len(bins))
        delay_u = prng.random(len(bins))
    for i in range(len(bins)):
        if sky.el_deg[i] < p.elevation_min_deg:
            continue
        sid = (sky.system[i].value, int(sky.prn[i]))
        power = 10 ** (direct[i] / 10.0)
        if blocked[i]:
            bucket = math.floor(t_s / p.reflection_period_s + _u01(seed, site, sid, "phase"))
            if _u01(seed, site, sid, bucket) < p.p_reflection:
                lo, hi = p.reflection_loss_db
                loss = lo + (hi - lo) * _u01(seed, site, sid, bucket, "loss")
                power += 10 ** ((los_cn0[i] - loss) / 10.0)
        cn0 = 10.0 * math.log10(power) + noise[i]
        tracked = cn0 >= p.tracking_threshold_dbhz
        extra: dict[str, Any] = {}
        if ranging and tracked:
            sig = float(pr_sigma_m(np.array([sky.el_deg[i]]), np.array([cn0]), p.pr_sigma0_m, 45.0)[0])
            delay = 0.0
            if blocked[i]:  # reflected (mean nlos_delay_m) or, if only diffracted, a metre or so
                strong_reflection = power > 10 ** (direct[i] / 10.0) * 2.0
                scale = p.nlos_delay_m if strong_reflection else 1.0
                delay = -scale * math.log(max(1e-12, 1.0 - float(delay_u[i])))
            extra = {"pr_corrected_m": float(rng_m[i] + clock + sig * pr_noise[i] + delay),
                     "sat_ecef_m": (float(sat[i, 0]), float(sat[i, 1]), float(sat[i, 2]))}
        out.append(
            SatelliteObs(
                constellation=sky.system[i], prn=int(sky.prn[i]), az_deg=float(sky.az_deg[i]) % 360.0,
                el_deg=float(sky.el_deg[i]), cn0_dbhz=float(np.clip(cn0, 0, 70)) if tracked else None, tracked=tracked,
                **extra,
            )
        )
    return out


def walk_path(
    points_latlon: Sequence[tuple[float, float]], speed_mps: float, interval_s: float, *, trim_m: float = 0.0
) -> tuple[list[tuple[float, float]], list[float]]:
    """Positions every ``interval_s`` [s] along a polyline of (lat, lon) walked at ``speed_mps``, and
    the heading [deg] of each; the walk starts ``trim_m`` [m] after the first point and ends at most
    ``trim_m`` before the last (no positions if the polyline is shorter than ``2 * trim_m``)."""
    if len(points_latlon) < 2 or speed_mps <= 0 or interval_s <= 0 or not trim_m >= 0:
        raise InputError("a walk needs ≥ 2 points, a positive speed and interval, and a trim ≥ 0 m")
    lat0, lon0 = points_latlon[0]
    e, n, _ = geodetic_to_enu([q[0] for q in points_latlon], [q[1] for q in points_latlon], 0.0, lat0, lon0, 0.0)
    seg = np.hypot(np.diff(e), np.diff(n))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(trim_m, cum[-1] - trim_m + 1e-6, speed_mps * interval_s)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    f = (s - cum[k]) / np.where(seg[k] > 0, seg[k], 1.0)
    pe = e[k] + f * (e[k + 1] - e[k])
    pn = n[k] + f * (n[k + 1] - n[k])
    head = np.degrees(np.arctan2(e[k + 1] - e[k], n[k + 1] - n[k])) % 360.0
    lat, lon, _ = enu_to_geodetic(pe, pn, 0.0, lat0, lon0, 0.0)
    return list(zip(lat.tolist(), lon.tolist(), strict=True)), head.tolist()


def simulate(
    tiles: TileSource,
    tracks: Sequence[Sequence[tuple[float, float]]],
    start_utc: datetime,
    interval_s: float = 1.0,
    *,
    params: SimParams | None = None,
    nav: Sequence[str | Path] = (),
    seed: int = 0,
    headings_deg: Sequence[Sequence[float]] | None = None,
    sides: Sequence[int] | None = None,
    track_gap_s: float = 60.0,
) -> SimResult:
    """Simulate observations along ``tracks``: each track a list of (lat, lon) positions, one per epoch
    ``interval_s`` apart (a static site is a track repeating one position). Tracks follow each other in
    time: the first starts at ``start_utc``, each next one ``track_gap_s`` after the previous ended
    (so one file holds them all without two epochs at the same time).

    ``nav``: RINEX navigation files (else the synthetic constellation); ``headings_deg``: the street
    axis per position (default: from the skymask at the truth); ``sides``: a label per track.
    Positions whose nearest grid point is indoors or outside the archive are skipped.
    """
    p = params or SimParams()
    rng = np.random.default_rng(seed)
    res = SimResult()
    t0 = utc_to_gps_millis(start_utc)
    t_track = t0
    for k, track in enumerate(tracks):
        t0 = t_track
        t_track = t0 + (len(track) * interval_s + track_gap_s) * 1000.0
        err = np.zeros(2)
        phi = math.exp(-interval_s / p.init_corr_time_s) if p.init_corr_time_s > 0 else 0.0
        cache: dict[tuple[float, float], tuple[F64, F64, float, float] | None] = {}
        for i, (lat, lon) in enumerate(track):
            gms = t0 + i * interval_s * 1000.0
            key = (round(lat, 9), round(lon, 9))
            if key not in cache:
                b = boundary_at(tiles, lat, lon)
                cache[key] = None if b is None else (b[0], b[1], b[2], street_axis_from_skymask(b[0]))
            hit = cache[key]
            if hit is None:
                continue
            b_el, b_dist, ground, axis = hit
            if headings_deg is not None:
                axis = float(headings_deg[k][i]) % 180.0
            h = ground + p.height_above_ground_m
            sky = broadcast_sky(nav, gms, lat, lon, h) if nav else synthetic_sky(gms, lat, lon, h)
            sats = _observe(sky, b_el, b_dist, p, rng, gms / 1000.0, k, seed, rx=(lat, lon, h))
            # initial fix error: across/along the street, first-order Gauss–Markov in time
            std = np.array([p.init_across_sigma_m, p.init_along_sigma_m])
            w = rng.normal(0.0, 1.0, 2) * std
            err = w if i == 0 else phi * err + math.sqrt(1.0 - phi * phi) * w
            frame = StreetFrame(axis)
            de, dn = frame.to_east_north(err[1], err[0])
            flat, flon, _ = enu_to_geodetic(de, dn, 0.0, lat, lon, 0.0)
            cov = frame.covariance(p.init_along_sigma_m, p.init_across_sigma_m)
            acc = max(0.1, math.sqrt(0.5 * (p.init_across_sigma_m**2 + p.init_along_sigma_m**2)))
            fix = InitialFix(
                lat_deg=float(flat), lon_deg=float(flon), h_m=h, accuracy_m=acc,
                cov_en_m2=cov.tolist() if p.init_report == "covariance" and acc > 0.1 else None, source="sim",
            )
            utc = gps_millis_to_utc(gms)
            res.epochs.append(Epoch(utc=utc, gps_millis=gms, satellites=sats, fix=fix, source=f"sim:track{k}"))
            res.truth.append(TruthRow(utc, gms, lat, lon, h, axis, k, int(sides[k]) if sides is not None else 0))
    return res


def synthetic_footpath_sites(city: object, spacing_m: float = 35.0, junction_clear_m: float = 20.0) -> tuple[
        list[tuple[float, float]], list[float], list[int]]:
    """Paired static sites on both footpaths of every street of the worker's synthetic city, away from
    junctions: (lat, lon) list, street axis [deg] and side (−1 left, +1 right) of each."""
    c: Any = city
    lat0, lon0 = c.model.origin_lat_deg, c.model.origin_lon_deg
    junc = np.asarray(c.junctions_m, dtype=np.float64).reshape(-1, 2)
    sites: list[tuple[float, float]] = []
    axes: list[float] = []
    sides: list[int] = []
    for st in c.streets:
        for side_name, side in (("left", -1), ("right", 1)):
            fp = np.asarray(st.footpaths_m[side_name], dtype=np.float64)
            d = fp[1] - fp[0]
            length = float(np.hypot(*d))
            for s in np.arange(20.0, length - 20.0, spacing_m):
                q = fp[0] + d * s / length
                if len(junc) and float(np.min(np.hypot(*(junc - q).T))) < st.width_m / 2 + junction_clear_m:
                    continue
                la, lo, _ = enu_to_geodetic(q[0], q[1], 0.0, lat0, lon0, 0.0)
                sites.append((float(la), float(lo)))
                axes.append(st.axis_az_deg % 180.0)
                sides.append(side)
    return sites, axes, sides


def synthetic_footpath_walks(streets: Sequence[object], *, speed_mps: float = 1.4, interval_s: float = 1.0,
                             trim_m: float = 30.0) -> tuple[list[list[tuple[float, float]]], list[list[float]], list[str]]:
    """Walks along both footpaths of streets of the worker's synthetic city (``city.streets``), from
    the first end to the second, ``trim_m`` [m] short of each end, one position every ``interval_s``
    [s] at ``speed_mps``: the tracks of (lat, lon), the street axis [deg, in [0, 180)] per position,
    and a label ``"{street id}-{left|right}"`` per walk (walks too short for the trim are left out)."""
    tracks: list[list[tuple[float, float]]] = []
    axes: list[list[float]] = []
    labels: list[str] = []
    for st in streets:
        c: Any = st
        for side in ("left", "right"):
            fp = np.asarray(c.footpaths_lonlat[side], dtype=np.float64)
            pos, _ = walk_path([(float(fp[0][1]), float(fp[0][0])), (float(fp[1][1]), float(fp[1][0]))],
                               speed_mps, interval_s, trim_m=trim_m)
            if pos:
                tracks.append(pos)
                axes.append([float(c.axis_az_deg) % 180.0] * len(pos))
                labels.append(f"{c.id}-{side}")
    return tracks, axes, labels
