"""The model readers, by name: :data:`READERS`. A new format is one module with a
:class:`~shadowmatch.worker.loaders.base.ModelReader` subclass and a ``READERS`` tuple of its instances, and its
module's name in the list below: one line."""

from __future__ import annotations

from shadowmatch.core.registry import registered
from shadowmatch.worker.loaders.base import ModelReader

__all__ = ["FORMATS", "READERS"]

READERS: dict[str, ModelReader] = {r.name: r for r in registered("shadowmatch.worker.loaders", (
    "kml",
    "cityjson",
    "citygml",
    "footprints",  # geojson, ogr
    "geoparquet",
    "vectortiles",  # mvt
    "mesh",
), "READERS")}
"""Every model reader, by its name (``--format NAME``). :func:`~shadowmatch.worker.loaders.loading.detect_format`
asks them in this order: a folder a reader takes, a file-name ending, the first bytes, a parsed JSON document
(the readers' endings and sniffs do not overlap, so the order only sets how help texts list them)."""

FORMATS = ", ".join(r.description for r in READERS.values())
"""The readable formats, for help texts and error messages."""
