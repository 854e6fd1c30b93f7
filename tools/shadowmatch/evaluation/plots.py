"""PNG plots for evaluation (matplotlib, imported only when a plot is made).

- :func:`plot_score_map`: candidates coloured by score, with truth, estimate and initial fix
  (Wang, Groves & Ziebart 2013, Figure 16);
- :func:`plot_skyplot`: the building boundary at a point and the satellites coloured by observed
  state (not tracked / weak / strong);
- :func:`plot_epoch_skyplot`: the same for one epoch, its satellites classed as the matcher classes
  them (:func:`shadowmatch.core.match.scoring.observation_classes`);
- :func:`plot_success_bars`: success rates |cross| ≤ 1…5 m per scheme (the paper's Figure 22);
- :func:`plot_cross_cdf`: the cumulative distribution of |cross-street error| per scheme.

For notebooks and scripts alike: each function draws into ``ax`` when given (a polar Axes for the sky
plots), else into a new ``matplotlib.figure.Figure`` (not pyplot: no backend is chosen, none is forced, no
figure is left open in pyplot's registry), writes it to ``path`` when one is given (a file name or a binary
stream; the format from the name, PNG otherwise), and returns the figure — which a notebook shows inline::

    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    plot_success_bars(results, ax=axs[0]); plot_cross_cdf(errors, ax=axs[1])
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.geodesy import geodetic_to_enu

__all__ = ["plot_cross_cdf", "plot_epoch_skyplot", "plot_score_map", "plot_skyplot", "plot_success_bars"]


def _figure(ax: Any, figsize: tuple[float, float], *, polar: bool = False) -> tuple[Any, Any, bool]:
    """(figure, axes, made here): ``ax`` and its figure, or a new pyplot-free figure with one axes."""
    if ax is not None:
        return ax.figure, ax, False
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=110)
    return fig, (fig.add_subplot(projection="polar") if polar else fig.add_subplot()), True


def _finish(fig: Any, path: str | Path | Any | None, own: bool) -> Any:
    """Lay out a figure made here and write it to ``path`` (when given); returns the figure."""
    if own:
        fig.tight_layout()
    if path is not None:
        if isinstance(path, str | Path):
            fig.savefig(Path(path))
        else:
            fig.savefig(path, format="png")
    return fig


def plot_score_map(es: Any, path: str | Path | None = None, *, truth_latlon: tuple[float, float] | None = None,
                   fix: Any = None, title: str | None = None, ax: Any = None) -> Any:
    """Candidates of one epoch (``matching.EpochScores``) coloured by score, in metres about the
    search origin; the truth (star), the fix (cross) and the initial fix (circle). Returns the figure."""
    c = es.cands
    fig, ax, own = _figure(ax, (6.4, 5.6))
    sc = ax.scatter(c.east_m, c.north_m, c=es.score, s=6, cmap="viridis", marker="s", linewidths=0)
    fig.colorbar(sc, ax=ax, label="score")
    top = es.score >= es.score.max() - 1e-6
    ax.scatter(c.east_m[top], c.north_m[top], s=10, facecolors="none", edgecolors="red", linewidths=0.6,
               label=f"top score ({int(top.sum())})")
    ax.plot(0, 0, "o", mfc="none", mec="k", ms=9, label="initial fix")

    def en(lat: float, lon: float) -> tuple[float, float]:
        e, n, _ = geodetic_to_enu(lat, lon, 0.0, es.origin_lat_deg, es.origin_lon_deg, 0.0)
        return float(e), float(n)

    if truth_latlon is not None:
        ax.plot(*en(*truth_latlon), "*", color="orange", mec="k", ms=14, label="truth")
    if fix is not None and getattr(fix, "ok", False):
        ax.plot(*en(fix.lat_deg, fix.lon_deg), "X", color="red", mec="k", ms=10, label="shadow matching")
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(title or "candidate scores")
    ax.legend(loc="lower right", fontsize=7)
    return _finish(fig, path, own)


def plot_skyplot(boundary_el_deg: NDArray[np.floating], sat_az_deg: NDArray[np.floating],
                 sat_el_deg: NDArray[np.floating], state: NDArray[np.integer], path: str | Path | None = None, *,
                 title: str | None = None, labels: list[str] | None = None, ax: Any = None) -> Any:
    """Polar sky plot: the boundary (filled buildings) and satellites coloured by observed state
    (0 not tracked, 1 weak, 2 strong). Zenith in the centre, north up, azimuth clockwise. ``ax``: a polar
    Axes. Returns the figure."""
    b = np.asarray(boundary_el_deg, dtype=np.float64)
    n_az = len(b)
    th = np.radians((np.arange(n_az) + 0.5) * 360.0 / n_az)
    fig, ax, own = _figure(ax, (5.6, 5.6), polar=True)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    r_b = 90.0 - b
    ax.fill_between(np.append(th, th[0]), np.append(r_b, r_b[0]), 90.0, color="0.6", alpha=0.8, label="buildings")
    colors = {0: ("lightgray", "not tracked"), 1: ("tab:orange", "weak"), 2: ("tab:green", "strong")}
    st = np.asarray(state)
    for k, (col, lab) in colors.items():
        m = st == k
        if np.any(m):
            ax.scatter(np.radians(np.asarray(sat_az_deg)[m]), 90.0 - np.asarray(sat_el_deg)[m], s=40, c=col,
                       edgecolors="k", linewidths=0.5, label=lab, zorder=3)
    if labels is not None:
        for a, e, t in zip(sat_az_deg, sat_el_deg, labels, strict=False):
            ax.annotate(t, (np.radians(a), 90.0 - e), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_ylim(0, 90)
    ax.set_yticks([0, 30, 60, 90])
    ax.set_yticklabels(["90°", "60°", "30°", ""])
    ax.set_rlabel_position(112.5)
    ax.set_title(title or "sky plot", pad=16)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.12, -0.12), fontsize=7)
    return _finish(fig, path, own)


def plot_epoch_skyplot(epoch: Any, boundary_el_deg: NDArray[np.floating], path: str | Path | None = None, *,
                       threshold_dbhz: float | None = None, title: str | None = None, ax: Any = None) -> Any:
    """:func:`plot_skyplot` of one epoch (an :class:`~shadowmatch.core.obs.observations.Epoch`) under a
    boundary (n_az,) [deg]: satellites not tracked / weak (C/N0 < ``threshold_dbhz``) / strong, as the
    matcher's 3-class schemes class them (default threshold 40 dB-Hz), labelled with their ids."""
    from shadowmatch.core.match.scoring import observation_classes

    a = epoch.arrays()
    thr = 40.0 if threshold_dbhz is None else float(threshold_dbhz)
    state = observation_classes(a["tracked"], a["cn0_dbhz"], 3, thr)
    return plot_skyplot(boundary_el_deg, a["az_deg"], a["el_deg"], state, path,
                        title=title or f"sky plot; weak < {thr:.0f} dB-Hz", labels=list(a["sat_id"]), ax=ax)


def plot_cross_cdf(errors: Mapping[str, Any], path: str | Path | None = None, *, title: str | None = None,
                   max_m: float = 25.0, bold: tuple[str, ...] = (), ax: Any = None) -> Any:
    """Cumulative share of epochs [%] against |cross-street error| [m], one line per label of
    ``errors`` ({label: :class:`~shadowmatch.evaluation.metrics.ErrorSet`}), with the paper's 2 m
    (footpath vs lane) and 5 m (correct side) marks; labels in ``bold`` drawn thicker. Returns the figure."""
    fig, ax, own = _figure(ax, (7.0, 4.5))
    for lab, es in errors.items():
        v = np.sort(np.abs(np.asarray(es.cross_m)[np.isfinite(es.cross_m)]))
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v) * 100.0, where="post", label=lab,
                    lw=2.4 if lab in bold else 1.2)
    ax.axvline(2.0, color="0.5", ls="--", lw=0.8)
    ax.axvline(5.0, color="0.5", ls=":", lw=0.8)
    ax.set_xlim(0, max_m)
    ax.set_ylim(0, 100)
    ax.set_xlabel("|cross-street error| [m]")
    ax.set_ylabel("epochs within [%]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # off the curves
    ax.set_title(title or "cross-street error, cumulative")
    return _finish(fig, path, own)


def plot_success_bars(results: Mapping[str, Mapping[str, Any]], path: str | Path | None = None, *,
                      title: str | None = None, ax: Any = None) -> Any:
    """Grouped bars: for each label (scheme) the share of fixes with |cross| ≤ 1…5 m (Figure 22). Returns the
    figure."""
    labels = list(results)
    ks = [1, 2, 3, 4, 5]
    fig, ax, own = _figure(ax, (7.5, 4.2))
    w = 0.8 / max(1, len(labels))
    for i, lab in enumerate(labels):
        sc = results[lab].get("success_cross", {})
        vals = [100.0 * (sc.get(f"le_{k}m") or 0.0) for k in ks]
        ax.bar(np.arange(len(ks)) + (i - (len(labels) - 1) / 2) * w, vals, width=w, label=lab)
    ax.set_xticks(np.arange(len(ks)))
    ax.set_xticklabels([f"≤ {k} m" for k in ks])
    ax.set_ylabel("epochs with |cross-street error| within [%]")
    ax.set_ylim(0, 100)
    ax.grid(axis="y", alpha=0.3)
    # the legend beside the axes, where no bar can be under it
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.set_title(title or "cross-street success rates")
    return _finish(fig, path, own)
