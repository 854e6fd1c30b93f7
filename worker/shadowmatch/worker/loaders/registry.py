"""The model readers, by name: :data:`READERS`. A new format is one module with a
:class:`~shadowmatch.worker.loaders.base.ModelReader` subclass, and one line here."""

from __future__ import annotations

from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.citygml import CityGMLReader
from shadowmatch.worker.loaders.cityjson import CityJSONReader
from shadowmatch.worker.loaders.footprints import GeoJSONReader, OGRReader
from shadowmatch.worker.loaders.geoparquet import GeoParquetReader
from shadowmatch.worker.loaders.kml import KmlReader
from shadowmatch.worker.loaders.mesh import MeshReader
from shadowmatch.worker.loaders.vectortiles import VectorTileReader

__all__ = ["FORMATS", "READERS"]

READERS: dict[str, ModelReader] = {
    r.name: r
    for r in (
        KmlReader(),
        CityJSONReader(),
        CityGMLReader(),
        GeoJSONReader(),
        OGRReader(),
        GeoParquetReader(),
        VectorTileReader(),
        MeshReader(),
    )
}
"""Every model reader, by its name (``--format NAME``). :func:`~shadowmatch.worker.loaders.loading.detect_format`
asks them in this order: a folder a reader takes, a file-name ending, the first bytes, a parsed JSON document
(the readers' endings and sniffs do not overlap, so the order only sets how help texts list them)."""

FORMATS = ", ".join(r.description for r in READERS.values())
"""The readable formats, for help texts and error messages."""
