"""The demo's bar and CDF plots keep their legends off the data (the legend's box meets no bar and no curve)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shadowmatch.evaluation.metrics import ErrorSet
from shadowmatch.evaluation.plots import plot_cross_cdf, plot_success_bars

LABELS = ["conventional", "SS22", "SS23", "SS32", "SS33", "prob", "GN", "prob+grid", "prob+PF", "prob+smoother"]


def _legend_box(fig: object) -> object:
    fig.canvas.draw()  # type: ignore[attr-defined]
    (ax,) = fig.axes  # type: ignore[attr-defined]
    return ax, ax.get_legend().get_window_extent()


def test_success_bars_legend_covers_no_bar(tmp_path: Path) -> None:
    res = {lab: {"success_cross": {f"le_{k}m": min(1.0, 0.2 * k + 0.05 * i) for k in range(1, 6)}}
           for i, lab in enumerate(LABELS)}
    fig = plot_success_bars(res, tmp_path / "bars.png")
    ax, box = _legend_box(fig)
    for bar in ax.patches:
        assert not box.overlaps(bar.get_window_extent()), bar
    assert (tmp_path / "bars.png").stat().st_size > 10_000


def test_cdf_legend_covers_no_curve(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    errs = {}
    for i, lab in enumerate(LABELS):
        cross = rng.normal(0, 1 + i, 300)
        errs[lab] = ErrorSet(horizontal_m=np.abs(cross), along_m=cross, cross_m=cross, n_epochs=len(cross))
    fig = plot_cross_cdf(errs, tmp_path / "cdf.png")
    ax, box = _legend_box(fig)
    for line in ax.get_lines():
        data = np.column_stack(line.get_data()).astype(float)
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        data = data[(data[:, 0] >= x0) & (data[:, 0] <= x1) & (data[:, 1] >= y0) & (data[:, 1] <= y1)]  # drawn
        xy = ax.transData.transform(data)
        inside = (xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1)
        assert not inside.any(), line.get_label()
