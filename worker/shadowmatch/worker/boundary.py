"""One boundary out of an archive, and its sky plot: what ``shadowmatch skymask`` prints and draws.

:func:`nearest_boundary` reads the outdoor grid point nearest to a position (as a JSON-able dict);
:func:`sky_plot` draws such a boundary as a polar sky plot (matplotlib, imported when drawing).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.core.tiles.edges import bin_centers_deg
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["nearest_boundary", "sky_plot"]


def nearest_boundary(archive_path: str, lat_deg: float, lon_deg: float) -> dict[str, Any]:
    """The boundary at the outdoor grid point nearest to (lat, lon), as a JSON-able dict.

    Keys: lat_deg, lon_deg (of the grid point), query_dist_m, tile, point_index, ground_h_m,
    height_above_ground_m, n_az, az_deg, el_deg, dist_m (None = open sky). Raises
    :class:`~shadowmatch.core.errors.InputError` when no outdoor point lies in the tile or its eight
    neighbours.
    """
    with ArchiveReader(archive_path) as ar:
        scheme = ar.scheme
        tile, _ = scheme.nearest_point(lon_deg, lat_deg)
        best: tuple[float, Any, int] | None = None
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                t = TileId(tile.z, tile.x + dx, tile.y + dy)
                if not (0 <= t.x < (1 << t.z) and 0 <= t.y < (1 << t.z)):
                    continue
                dec = ar.get_decoded(t)
                if dec is None or len(dec.point_index) == 0:
                    continue
                e, n, _ = geodetic_to_enu(dec.lat_deg, dec.lon_deg, 0.0, lat_deg, lon_deg, 0.0)
                d = np.hypot(e, n)
                i = int(np.argmin(d))
                if best is None or d[i] < best[0]:
                    best = (float(d[i]), dec, i)
        if best is None:
            raise InputError(
                f"no outdoor grid point near lat {lat_deg}, lon {lon_deg} in {archive_path} "
                f"(the archive covers {ar.metadata.get('bounds')})"
            )
        dist, dec, i = best
        el = dec.el_deg[i].astype(float)
        dm = dec.dist_m[i].astype(float)
        return {
            "lat_deg": float(dec.lat_deg[i]),
            "lon_deg": float(dec.lon_deg[i]),
            "query_dist_m": round(dist, 3),
            "tile": str(dec.tile),
            "point_index": int(dec.point_index[i]),
            "ground_h_m": float(dec.ground_h_m[i]),
            "height_above_ground_m": float(dec.boundaries.height_above_ground_m),
            "n_az": int(dec.n_az),
            "az_deg": [float(a) for a in bin_centers_deg(dec.n_az)],
            "el_deg": [round(float(v), 4) for v in el],
            "dist_m": [None if not math.isfinite(v) else round(float(v), 3) for v in dm],
        }


def sky_plot(result: dict[str, Any], path: Any = None, *, ax: Any = None) -> Any:
    """A polar sky plot of a boundary (Wang, Groves & Ziebart 2013, Fig. 5 style): centre = zenith,
    the horizon at the rim, north up, azimuth clockwise; buildings shaded grey.

    Draws into ``ax`` (a polar Axes) when given, else into a new figure (matplotlib's ``Figure``, not pyplot:
    no backend is chosen or forced); writes PNG to ``path`` (a path or a binary stream) when given. Returns
    the figure."""
    n = int(result["n_az"])
    el = np.asarray(result["el_deg"], dtype=float)
    step = 360.0 / n
    # Bin k holds the value at its centre; draw it as a step over [k, k+1)·step.
    edges_deg = np.arange(n + 1) * step
    th = np.radians(np.repeat(edges_deg, 2)[1:-1])
    r = 90.0 - np.repeat(el, 2)
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(5.5, 5.5))
        ax = fig.add_subplot(projection="polar")
    else:
        fig = ax.figure
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    th_c = np.append(th, th[0])
    r_c = np.append(r, r[0])
    ax.fill_between(th_c, r_c, 90.0, color="0.55", alpha=0.85, linewidth=0, label="buildings")
    ax.plot(th_c, r_c, color="k", linewidth=1.0)
    ax.set_rlim(0, 90)
    ax.set_rticks([0, 15, 30, 45, 60, 75, 90])
    ax.set_yticklabels(["90°", "75°", "60°", "45°", "30°", "15°", "0°"], fontsize=7)
    ax.set_xticks(np.radians(np.arange(0, 360, 45)))
    ax.set_xticklabels(["N", "NE", "E", "SE", "S", "SW", "W", "NW"])
    ax.set_title(
        f"Building boundary at {result['lat_deg']:.6f}, {result['lon_deg']:.6f}\n"
        f"{result['height_above_ground_m']:.1f} m above ground (centre = zenith)",
        fontsize=9,
    )
    if path is not None:
        fig.tight_layout()
        fig.savefig(path, dpi=120, format="png")
    return fig
