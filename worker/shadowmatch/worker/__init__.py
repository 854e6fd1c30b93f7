"""The offline phase: 3D city models in, skymask tiles in a PMTiles archive out.

::

    from shadowmatch.worker import ModelOptions, build_archive, load_model
    model = load_model(["delft.json"], ModelOptions(crs="EPSG:7415"))
    report = build_archive(model, "delft.pmtiles")

The entry points: reading models (:func:`load_model` with :class:`ModelOptions`, the readers in
:data:`READERS`; the package :mod:`.loaders`), the embedded synthetic city (:func:`synthetic_city`), the
archive build (:func:`build_archive`, its :class:`BuildReport`) and one boundary read back
(:func:`nearest_boundary`, drawn by :func:`sky_plot`). The boundaries of a set of points are
``shadowmatch.worker.skymask.skymask(...)``: the module of that name takes the package attribute, so the
function is not re-exported here.

The names below are imported on first use (the package imports none of its modules by itself, so the command
line starts without numba, trimesh or shapely)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.worker.boundary import nearest_boundary, sky_plot
    from shadowmatch.worker.build import BuildReport, build_archive
    from shadowmatch.worker.loaders.loading import load_model
    from shadowmatch.worker.loaders.options import ModelOptions
    from shadowmatch.worker.loaders.registry import READERS
    from shadowmatch.worker.model import CityModel
    from shadowmatch.worker.synthetic import synthetic_city

__all__ = ["READERS", "BuildReport", "CityModel", "ModelOptions", "build_archive", "load_model", "nearest_boundary",
           "sky_plot", "synthetic_city"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name in ("nearest_boundary", "sky_plot"):
        from shadowmatch.worker import boundary

        return getattr(boundary, name)
    if name in ("BuildReport", "build_archive"):
        from shadowmatch.worker import build

        return getattr(build, name)
    if name == "load_model":
        from shadowmatch.worker.loaders import loading

        return loading.load_model
    if name == "ModelOptions":
        from shadowmatch.worker.loaders import options

        return options.ModelOptions
    if name == "READERS":
        from shadowmatch.worker.loaders import registry

        return registry.READERS
    if name == "CityModel":
        from shadowmatch.worker import model

        return model.CityModel
    if name == "synthetic_city":
        from shadowmatch.worker import synthetic

        return synthetic.synthetic_city
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
