"""Evaluation: simulated recordings (:mod:`.simulation`), fixes against truth (:mod:`.metrics`, :mod:`.tables`),
tables, DataFrames (:mod:`.frames`, pandas) and plots (:mod:`.plots`, matplotlib), and C/N0 fits from NLOS labels
(:mod:`.cn0fit`)::

    from shadowmatch.evaluation import compare, fix_table, read_truth_csv
    errors = compare(read_truth_csv("truth.csv"), fix_table(fixes))

The names below are imported on first use, so pandas and matplotlib load only with the functions that need them."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.evaluation.cn0fit import fit_labels_file
    from shadowmatch.evaluation.frames import errors_frame, errors_geojson, fixes_frame, results_frame
    from shadowmatch.evaluation.metrics import ErrorSet, compare, error_stats
    from shadowmatch.evaluation.plots import plot_cross_cdf, plot_score_map, plot_skyplot, plot_success_bars
    from shadowmatch.evaluation.simulation import SimParams, simulate, synthetic_footpath_walks, walk_path
    from shadowmatch.evaluation.tables import (
        fix_table,
        read_fixes_csv,
        read_truth_csv,
        results_table,
        truth_from_rows,
    )

__all__ = ["ErrorSet", "SimParams", "compare", "error_stats", "errors_frame", "errors_geojson", "fit_labels_file", "fix_table", "fixes_frame", "plot_cross_cdf", "plot_score_map", "plot_skyplot", "plot_success_bars", "read_fixes_csv", "read_truth_csv", "results_frame", "results_table", "simulate", "synthetic_footpath_walks", "truth_from_rows", "walk_path"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name == "fit_labels_file":
        from shadowmatch.evaluation import cn0fit

        return getattr(cn0fit, name)
    if name in ('errors_frame', 'errors_geojson', 'fixes_frame', 'results_frame'):
        from shadowmatch.evaluation import frames

        return getattr(frames, name)
    if name == "ErrorSet" or name == "compare" or name == "error_stats":
        from shadowmatch.evaluation import metrics

        return getattr(metrics, name)
    if name in ('plot_cross_cdf', 'plot_score_map', 'plot_skyplot', 'plot_success_bars'):
        from shadowmatch.evaluation import plots

        return getattr(plots, name)
    if name in ('SimParams', 'simulate', 'synthetic_footpath_walks', 'walk_path'):
        from shadowmatch.evaluation import simulation

        return getattr(simulation, name)
    if name in ('fix_table', 'read_fixes_csv', 'read_truth_csv', 'results_table', 'truth_from_rows'):
        from shadowmatch.evaluation import tables

        return getattr(tables, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
