"""The shared core of shadowmatch: geodesy, tile math, the tile format, archives, observations,
visibility prediction, scoring and position estimation.

Written once and imported by the client, the server and the worker. It depends on numpy and small
pure libraries only and does no network I/O. Its sub-packages: :mod:`.obs` (observations and their readers),
:mod:`.gnss` (navigation data, corrections, single point positioning), :mod:`.tiles` (tile addressing, the tile
format, archives) and :mod:`.match` (matching, filters, calibration, integrity, the datum). The everyday names are
here::

    from shadowmatch.core import ArchiveReader, MatchConfig, match_epochs
    fixes = match_epochs(epochs, ArchiveReader("city.pmtiles"), MatchConfig(motion="drive"))

They are imported on first use (``ShadowMatchError`` at once)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from shadowmatch.core.errors import ShadowMatchError

if TYPE_CHECKING:
    from shadowmatch.core.export import fixes_geojson
    from shadowmatch.core.fixformats import write_fixes
    from shadowmatch.core.match.fix import Fix
    from shadowmatch.core.match.matching import match_epoch, match_epochs
    from shadowmatch.core.match.options import MatchConfig
    from shadowmatch.core.obs.observations import Epoch
    from shadowmatch.core.tiles.archive import ArchiveReader

__all__ = ["ArchiveReader", "Epoch", "Fix", "MatchConfig", "ShadowMatchError", "fixes_geojson", "match_epoch", "match_epochs", "write_fixes"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name == "fixes_geojson":
        from shadowmatch.core import export

        return getattr(export, name)
    if name == "write_fixes":
        from shadowmatch.core import fixformats

        return getattr(fixformats, name)
    if name == "Fix":
        from shadowmatch.core.match import fix

        return getattr(fix, name)
    if name == "match_epoch" or name == "match_epochs":
        from shadowmatch.core.match import matching

        return getattr(matching, name)
    if name == "MatchConfig":
        from shadowmatch.core.match import options

        return getattr(options, name)
    if name == "Epoch":
        from shadowmatch.core.obs import observations

        return getattr(observations, name)
    if name == "ArchiveReader":
        from shadowmatch.core.tiles import archive

        return getattr(archive, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
