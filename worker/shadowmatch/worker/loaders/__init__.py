"""Model loading: 3D city model files → one :class:`~shadowmatch.worker.model.CityModel` in a local frame.

::

    from shadowmatch.worker.loaders import ModelOptions, load_model
    model = load_model(["delft.json"], ModelOptions(crs="EPSG:7415", lod="1.2"))

One module per format, each with a :class:`~.base.ModelReader` (:mod:`.kml`, :mod:`.cityjson`,
:mod:`.citygml`, :mod:`.footprints` for GeoJSON and what GDAL reads, :mod:`.geoparquet`, :mod:`.vectortiles`,
:mod:`.mesh`), registered by name in :data:`~.registry.READERS`; the options in :mod:`.options`, their
command-line flags in :mod:`.cli`; the steps after the readers in :mod:`.loading` (the entry point),
:mod:`.common`, :mod:`.buildings` and :mod:`.prisms`.

The names below are imported on first use, so that a command that only registers its flags does not import
the readers."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.base import ModelReader
    from shadowmatch.worker.loaders.cli import add_model_arguments, model_options
    from shadowmatch.worker.loaders.loading import detect_format, load_model
    from shadowmatch.worker.loaders.options import ModelOptions
    from shadowmatch.worker.loaders.registry import READERS

__all__ = ["READERS", "ModelOptions", "ModelReader", "add_model_arguments", "detect_format", "load_model",
           "model_options"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name == "ModelReader":
        from shadowmatch.worker.loaders import base

        return base.ModelReader
    if name in ("add_model_arguments", "model_options"):
        from shadowmatch.worker.loaders import cli

        return getattr(cli, name)
    if name in ("detect_format", "load_model"):
        from shadowmatch.worker.loaders import loading

        return getattr(loading, name)
    if name == "ModelOptions":
        from shadowmatch.worker.loaders import options

        return options.ModelOptions
    if name == "READERS":
        from shadowmatch.worker.loaders import registry

        return registry.READERS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
