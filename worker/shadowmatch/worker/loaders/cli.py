"""The model flags of the command line, shared by every command that reads a model (``build``, ``simulate
--model``, ``demo``): :func:`add_model_arguments` adds them, :func:`model_options` turns them into
:class:`~.options.ModelOptions`.

Only argparse at import time: the readers (and numpy) are imported when ``--format``'s choices are first
needed (parsing ``--format``, printing ``--help``), so registering a command stays light.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from typing import Any

from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["add_model_arguments", "model_options"]


class _FormatNames:
    """The names in the reader registry, looked up on first use (argparse's ``choices``)."""

    def _names(self) -> list[str]:
        from shadowmatch.worker.loaders.registry import READERS

        return list(READERS)

    def __contains__(self, item: object) -> bool:
        return item in self._names()

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())


def add_model_arguments(parser: Any, *, title: str = "model options") -> Any:
    """Add the flags of :class:`~.options.ModelOptions` to ``parser`` (an ``ArgumentParser``), in one group
    named ``title``; returns the group."""
    g = parser.add_argument_group(title)
    g.add_argument("--format", choices=_FormatNames(), metavar="FORMAT",
                   help="read every model file as this format (%(choices)s; default: from each file's name "
                   "and content)")
    g.add_argument("--crs", help="CRS of model files that declare none, or an override (e.g. EPSG:2056)")
    g.add_argument("--ground-h-m", type=float, help="constant ground height [m, model datum] (overrides the model's)")
    g.add_argument("--dem", help="a DEM raster for the terrain (.asc; GeoTIFF with rasterio)")
    g.add_argument("--dem-crs", help="CRS of the DEM when it declares none")
    g.add_argument("--lod", help="level of detail to read from CityJSON/CityGML (default: the highest, e.g. 2.2)")
    g.add_argument("--mesh-origin", metavar="X,Y,Z",
                   help="meshes (OBJ/PLY/glTF): position of the mesh's local origin in --crs coordinates")
    g.add_argument("--up", choices=["z", "y"], default="z", help="meshes: the up axis (glTF is usually y)")
    g.add_argument("--storey-h-m", type=float, default=3.0,
                   help="footprints: height of one storey for building:levels [m] (default 3)")
    g.add_argument("--layer", help="vector tiles: the building layer (default: building, buildings or bldg)")
    g.add_argument("--zoom", type=int, help="vector tiles: the zoom to read (default: the highest)")
    return g


def model_options(args: argparse.Namespace) -> ModelOptions:
    """The :class:`~.options.ModelOptions` of flags added by :func:`add_model_arguments`. Raises
    :class:`~shadowmatch.core.errors.InputError` for a malformed ``--mesh-origin``, and
    :class:`~shadowmatch.core.errors.ModelError` for a value ModelOptions refuses."""
    mesh_origin = None
    if args.mesh_origin:
        try:
            x, y, z = (float(v) for v in args.mesh_origin.split(","))
        except ValueError:
            from shadowmatch.core.errors import InputError

            raise InputError(f"--mesh-origin must be X,Y,Z numbers, got {args.mesh_origin!r}") from None
        mesh_origin = (x, y, z)
    return ModelOptions(
        format=args.format, crs=args.crs, ground_h_m=args.ground_h_m, dem=args.dem or None,
        dem_crs=args.dem_crs if args.dem else None, lod=args.lod, mesh_origin=mesh_origin, up=args.up,
        storey_h_m=args.storey_h_m, layer=args.layer, zoom=args.zoom,
    )
