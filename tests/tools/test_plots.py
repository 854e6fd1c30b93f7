"""Plots for notebooks and scripts (:mod:`shadowmatch.evaluation.plots`): they draw into a given ``ax`` and
return its figure, make a pyplot-free figure otherwise, write to a path or a stream, and choose no backend."""

from __future__ import annotations

import io
import subprocess
import sys
from typing import Any

import numpy as np

from shadowmatch.evaluation.metrics import ErrorSet, error_stats


def _plot_inputs() -> tuple[dict[str, ErrorSet], dict[str, Any]]:
    """Two methods' cross-street errors [m] (NaN: no fix) and their paper-style statistics."""
    def es(cross_m: list[float]) -> ErrorSet:
        c = np.array(cross_m)
        return ErrorSet(np.abs(c), np.zeros_like(c), c, len(c))

    errors = {"conventional": es([8.0, -6.0, 7.5, 9.0]), "SS33": es([1.0, float("nan"), -2.0, 0.5])}
    return errors, {k: error_stats(v) for k, v in errors.items()}


def test_plots_draw_into_the_given_axes_and_return_its_figure() -> None:
    import matplotlib.pyplot as plt

    from shadowmatch.evaluation.plots import plot_cross_cdf, plot_skyplot, plot_success_bars

    errors, results = _plot_inputs()
    fig = plt.figure(figsize=(10, 4))
    try:
        left, right = fig.add_subplot(1, 3, 1), fig.add_subplot(1, 3, 2)
        sky = fig.add_subplot(1, 3, 3, projection="polar")
        assert plot_success_bars(results, ax=left) is fig
        assert plot_cross_cdf(errors, ax=right) is fig
        b = np.full(36, 20.0)
        assert plot_skyplot(b, np.array([10.0, 200.0]), np.array([45.0, 5.0]), np.array([2, 0]), ax=sky) is fig
        assert len(fig.axes) == 3  # drew into those axes, made none (the colourbar-free plots)
        assert {t.get_text() for t in left.get_legend().get_texts()} == {"conventional", "SS33"}
        assert {ln.get_label() for ln in right.get_lines()} >= {"conventional", "SS33"}
        assert sky.get_title() == "sky plot"
    finally:
        plt.close(fig)


def test_plots_without_ax_make_a_figure_outside_pyplot_and_write_any_target(tmp_path: Any) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    from shadowmatch.evaluation.plots import plot_cross_cdf, plot_success_bars

    errors, results = _plot_inputs()
    before = plt.get_fignums()
    fig = plot_cross_cdf(errors)
    assert isinstance(fig, Figure) and plt.get_fignums() == before  # nothing left open in pyplot
    buf = io.BytesIO()
    assert plot_success_bars(results, buf) is not None
    assert buf.getvalue().startswith(b"\x89PNG")
    out = tmp_path / "cdf.svg"
    plot_cross_cdf(errors, out)
    assert out.read_text().lstrip().startswith("<?xml")  # the format from the name


def test_importing_and_plotting_choose_no_backend() -> None:
    """In a fresh interpreter (as a notebook kernel starts): the plots module neither imports pyplot nor sets
    a backend, and drawing a figure keeps whatever backend the session had."""
    code = (
        "import sys, matplotlib\n"
        "matplotlib.use('svg')\n"
        "import shadowmatch.evaluation.plots as p\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "import numpy as np\n"
        "p.plot_skyplot(np.full(36, 20.0), np.array([10.0]), np.array([45.0]), np.array([2]))\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
