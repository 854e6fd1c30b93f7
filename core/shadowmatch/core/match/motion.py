"""The motion model of the filters: how far and how surely the receiver moved between two epochs.

With a measured velocity (``Epoch.velocity_enu_mps``: a Doppler solution, NMEA RMC speed and course, an
Android fix) the step is the mean of the two epochs' velocities times the interval, with the
measurement's σ (at least :data:`MIN_VELOCITY_SIGMA_MPS`) plus :data:`STEP_FLOOR_M`; a share
:data:`VELOCITY_OUTLIER_PROB` of the step is a plain random walk instead (velocities from reflected
signals can be wrong), so a bad velocity cannot pull the state away. Without a velocity the step is a
random walk of ``speed_sigma_mps · dt``, moved by the velocity the filter estimates from its own recent
fixes (``motion='static'``: no movement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.options import FilterOptions
from shadowmatch.core.obs.observations import Epoch

__all__ = ["MIN_VELOCITY_SIGMA_MPS", "STEP_FLOOR_M", "VELOCITY_BIAS_SIGMA_MPS", "VELOCITY_OUTLIER_PROB", "Step",
           "TrackVelocity", "step_between"]

MIN_VELOCITY_SIGMA_MPS = 0.3
"""Smallest σ of a measured horizontal velocity component [m/s]."""
STEP_FLOOR_M = 0.3
"""σ added to every measured-velocity step [m]: the grid's own quantisation and timing."""
VELOCITY_OUTLIER_PROB = 0.1
"""Share of the motion model that ignores the measured velocity (heavy tails)."""
VELOCITY_BIAS_SIGMA_MPS = 0.5
"""σ of a velocity bias that persists while a filter only predicts [m/s] (Doppler from reflected signals, a
heading error): the displacement it causes grows with the time T since the last update, so each
predict-only step adds σ_b·√(T₁² − T₀²) of blur and a gap of T seconds has widened the state by σ_b·T."""


@dataclass(frozen=True)
class Step:
    """A motion step: mean displacement east/north [m], its σ [m], and an optional second component
    ``(displacement, σ, weight)`` mixed in with that weight."""

    east_m: float
    north_m: float
    sigma_m: float
    alt: tuple[float, float, float, float] | None = None  # (east_m, north_m, sigma_m, weight)

    def reversed(self) -> Step:
        """The same step backwards in time."""
        alt = None if self.alt is None else (-self.alt[0], -self.alt[1], self.alt[2], self.alt[3])
        return Step(-self.east_m, -self.north_m, self.sigma_m, alt)


def _velocity(e: Epoch) -> tuple[F64, float] | None:
    if e.velocity_enu_mps is None:
        return None
    sig = max(MIN_VELOCITY_SIGMA_MPS, e.velocity_sigma_mps or 1.0)
    return np.array(e.velocity_enu_mps[:2], dtype=np.float64), sig


def dt_s(prev: Epoch, cur: Epoch) -> float:
    """Seconds from ``prev`` to ``cur`` (1 s when either has no time)."""
    if prev.gps_millis is None or cur.gps_millis is None:
        return 1.0
    return (cur.gps_millis - prev.gps_millis) / 1000.0


def step_between(prev: Epoch, cur: Epoch, options: FilterOptions, track_velocity_mps: F64 | None = None) -> Step:
    """The motion step from epoch ``prev`` to epoch ``cur`` (see the module docstring)."""
    dt = max(0.0, dt_s(prev, cur))
    rw = options.speed_sigma() * dt
    vs = [v for v in (_velocity(prev), _velocity(cur)) if v is not None]
    if options.motion != "static" and vs:
        v = np.mean([x[0] for x in vs], axis=0) * dt
        sig = math.hypot(max(x[1] for x in vs) * dt, STEP_FLOOR_M)
        return Step(float(v[0]), float(v[1]), sig, (0.0, 0.0, max(rw, sig), VELOCITY_OUTLIER_PROB))
    if options.motion == "static" or track_velocity_mps is None:
        return Step(0.0, 0.0, rw)
    d = track_velocity_mps * dt
    return Step(float(d[0]), float(d[1]), rw)


class TrackVelocity:
    """Velocity [m/s] (east, north) estimated from successive filter estimates, exponentially smoothed;
    used only where the epochs carry no measured velocity. Removes the lag of a pure random walk behind a
    receiver moving along the street."""

    def __init__(self) -> None:
        self.v = np.zeros(2)
        self.last: tuple[float, float, float] | None = None  # (lat, lon, t_s)

    def update(self, lat_deg: float | None, lon_deg: float | None, t_s: float | None) -> None:
        if lat_deg is None or lon_deg is None or t_s is None:
            return
        if self.last is not None and t_s > self.last[2]:
            e, n, _ = geodetic_to_enu(lat_deg, lon_deg, 0.0, self.last[0], self.last[1], 0.0)
            vel = np.array([float(e), float(n)]) / (t_s - self.last[2])
            self.v = 0.7 * self.v + 0.3 * vel
        self.last = (lat_deg, lon_deg, t_s)
