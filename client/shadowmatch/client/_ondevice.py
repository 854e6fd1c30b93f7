"""Matching on the device with the shared core: the settings, which tiles a match reads, and the run.

CPU work over the cache, no network I/O. The pydantic models (``Epoch``, ``MatchConfig``, ``Fix``) and
the matcher are imported on first use: ~90 ms of import time that only matching needs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any, TypeAlias

from shadowmatch.client._cache import CachedTiles, TileCache
from shadowmatch.core.errors import InputError, MatchError
from shadowmatch.core.tiles.tiling import TileId, TileScheme

if TYPE_CHECKING:
    from shadowmatch.core.match.fix import Fix
    from shadowmatch.core.match.matching import MatchConfig
    from shadowmatch.core.obs.observations import Epoch

__all__ = [
    "EpochsIn",
    "as_epochs",
    "config_overrides",
    "make_config",
    "run_match",
    "search_reach_m",
    "tiles_needed",
    "unknown_tiles",
]

EpochsIn: TypeAlias = "Epoch | Iterable[Epoch]"
"""One epoch (a dict of one), or an iterable of them."""


def as_epochs(epochs: EpochsIn) -> tuple[list[Epoch], bool]:
    """(list of epochs, whether a single epoch was given)."""
    from shadowmatch.core.obs.observations import Epoch

    if isinstance(epochs, Epoch):
        return [epochs], True
    if isinstance(epochs, dict):
        return [Epoch.model_validate(epochs)], True
    out = [e if isinstance(e, Epoch) else Epoch.model_validate(e) for e in epochs]
    return out, False


def config_overrides(scheme: str | None, filter: str | None, config: Any) -> dict[str, Any]:
    """The MatchConfig fields to set, from ``scheme``, ``filter`` and ``config`` (a MatchConfig or a dict)."""
    if config is None:
        over: dict[str, Any] = {}
    elif isinstance(config, dict):
        over = dict(config)
    elif hasattr(config, "model_dump"):
        over = config.model_dump(mode="json", exclude_defaults=True)
    else:
        over = {k: v for k, v in vars(config).items() if not k.startswith("_")}
    if scheme is not None:
        over["scheme"] = scheme.lower()  # 'SS33' as in the paper, 'ss33' as in MatchConfig
    if filter is not None:
        over["filter"] = filter
    return over


def make_config(overrides: dict[str, Any]) -> MatchConfig:
    """A :class:`MatchConfig` with these overrides; :class:`InputError` naming what is wrong."""
    from shadowmatch.core.match.matching import MatchConfig

    try:
        return MatchConfig.model_validate(overrides)
    except (TypeError, ValueError) as exc:
        raise InputError(f"invalid matching settings {overrides}: {exc}") from None


def search_reach_m(cfg: MatchConfig, epoch: Epoch) -> float:
    """How far from an epoch's initial fix the matcher reads tiles [m]: the core's search reach for that
    fix (:meth:`~shadowmatch.core.match.options.SearchOptions.reach_m` of the radius sized from the fix's
    covariance) plus the 1 m that :func:`~shadowmatch.core.match.candidates.gather_candidates` adds. A time
    filter may also read about its own prediction; the tiles it reads beyond this are caught after the run
    (:func:`run_match`)."""
    f = epoch.fix
    return cfg.search.reach_m(cfg.search.radius_for(f.cov_matrix_m2() if f is not None else None)) + 1.0


def tiles_needed(scheme: TileScheme, epochs: Sequence[Epoch], cfg: MatchConfig) -> list[TileId]:
    """The tiles the core's search reads about the epochs' initial fixes, sorted by (y, x)
    (:func:`shadowmatch.core.match.candidates.search_tiles`)."""
    from shadowmatch.core.match.candidates import search_tiles

    out: set[TileId] = set()
    for e in epochs:
        f = e.fix
        if f is not None:
            out.update(search_tiles(scheme, f.lat_deg, f.lon_deg, search_reach_m(cfg, e)))
    return sorted(out, key=lambda t: (t.y, t.x))


def unknown_tiles(cache: TileCache, dataset: str, tiles: Iterable[TileId]) -> list[TileId]:
    """The tiles the cache neither holds nor knows to be absent (tiles decoded in memory count as held)."""
    rest = [t for t in tiles if not cache.in_memory(dataset, t)]
    if not rest:
        return []
    ents = cache.entries(dataset)
    out = []
    for t in rest:
        e = ents.get(t)
        if e is None or (e[0] == "present" and not cache.file_ok(dataset, t, e[2])):
            out.append(t)
    return out


def run_match(cache: TileCache, dataset: str, epochs: list[Epoch],
              cfg: MatchConfig) -> tuple[list[Fix], set[TileId], dict[TileId, str]]:
    """Match epochs with the cached tiles; returns the fixes, the tiles that were needed but missing (no
    fixes when the matcher failed for want of them), and the cached tiles found corrupt (deleted, and missing
    too), with what was wrong."""
    from shadowmatch.core.match import matching

    src: CachedTiles = cache.source(dataset)
    try:
        if len(epochs) == 1:
            fixes = [matching.match_epoch(epochs[0], src, cfg)]
        else:
            fixes = list(matching.match_epochs(epochs, src, cfg))
    except MatchError:
        if src.missing:
            return [], set(src.missing), dict(src.corrupt)
        raise
    return fixes, set(src.missing), dict(src.corrupt)
