"""The archive build: grid → indoor test → skymask kernel → tile encoding → staging → PMTiles archive.

::

    build_archive(model, "city.pmtiles", spacing_m=1.0, workers=2)

**Tasks.** One task per tile (sorted by (y, x)). A task computes the tile's points, runs the kernel
(:func:`shadowmatch.worker.skymask.skymask`) on its outdoor points against all the model's edges in
the tile frame, encodes the tile (:func:`shadowmatch.core.tiles.tileformat.encode_tile`) and writes the
payload to the **staging area** (default ``OUT.pmtiles.staging/``, any fsspec URL), as
``{z}-{x}-{y}.{key}.tile`` where ``key`` is a hash of everything the result depends on (the
model's geometry and terrain, the build parameters, the tile id and the code's format version): the
name is addressed by the task's content, so a rerun with other inputs never reuses a stale
result, and writing it twice writes the same bytes. Local files are written to a temporary name and
renamed (atomic); object stores put whole objects (atomic per object). A tile without outdoor points
stages an empty file.

**Runners.** ``workers=1``: in this process. ``workers=N``: a ``ProcessPoolExecutor`` whose
initializer receives the prepared model once per worker process. ``scheduler="local"`` or an
address: the same tasks on Dask distributed (``LocalCluster`` for "local"), the prepared model
scattered once to every worker.

**Resume.** A staged tile whose payload passes its checksum is not recomputed: kill a build at any
point and rerun the same command; it continues from the staging area, and the archive is
byte-identical to an uninterrupted build. The staging area is removed after a successful pack
(``keep_staging=True`` keeps it).

**Determinism.** Tiles are computed independently and deterministically, packed sorted by tile id,
and the metadata holds only values derived from the inputs. ``build_time`` is
``$SOURCE_DATE_EPOCH`` when set (the reproducible-builds convention), else the ``build_time``
argument, else the newest modification time of the model's source files (1970-01-01 for in-memory
models such as the synthetic city); ``build_id`` is the hash of the inputs. So the same inputs give a
byte-identical archive, on any number of workers or on Dask.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import logging
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.errors import ArchiveError, InputError
from shadowmatch.core.tiles.tileformat import (
    DEFAULT_QUANTUM_M,
    FORMAT_VERSIONS,
    TileBoundaries,
    encode_tile,
    read_header,
)
from shadowmatch.core.tiles.tiling import TileId, TileScheme
from shadowmatch.worker.heap import keep_freed_memory
from shadowmatch.worker.lifecycle import BuildLock, die_with_parent
from shadowmatch.worker.runmerge import DEFAULT_DIST_REL, DEFAULT_TOL_EL_DEG, MAX_RUN_TOLERANCE_DEG
from shadowmatch.worker.staging import Staging, staged_ok, task_key, tile_name

__all__ = [
    "BUILD_ZSTD_LEVEL",
    "DEFAULT_TILE_FORMAT",
    "BuildParams",
    "BuildReport",
    "TileResult",
    "build_archive",
    "default_run_tolerance_deg",
    "model_digest",
    "quantisation_metadata",
]

log = logging.getLogger("shadowmatch.worker.build")

SCHEDULER_TIMEOUT_S = 10.0
"""How long a build waits to reach the Dask scheduler it was given [s]."""


def max_workers() -> int:
    """Most worker processes a build may ask for here: four per CPU (each holds the model and a tile's arrays)."""
    return 4 * (os.cpu_count() or 1)


KERNEL_VERSION = 5
"""2: ties between edges go to the lowest edge number (was: the first visited); 3: the edges mapped to the tile
frame by compiled code (the last bit of a coordinate may differ); 4: bins that would decode beyond the tolerance
get a repair edge (``runmerge.repair_runs``), and the ray–segment test is watertight at shared vertices; 5: format
2 tiles of 256 edges or more store whole 2-byte run edges, and format 2 builds merge with ``far_end_ties``. Bumped
whenever a change in the kernels or the grid changes results (part of every task key)."""


DEFAULT_TILE_FORMAT = 2
"""The tile format a build writes unless told otherwise: 2 (run ends predicted from the edges, docs/tile-format.md
§7), with the kernel's exact runs. Measured on the four real models here (docs/worker.md, "The default build"):
0.23-0.62× format 1's bytes per boundary, Shinjuku's build at 0.89-0.93× its CPU, decoded at 0.3-0.7× its speed
(compiled: above 300,000 boundaries/s on every model). ``--tile-format 1`` writes format 1 (merged runs by default),
which every reader also reads."""


def default_run_tolerance_deg(tile_format: int) -> float:
    """The run merging a build of ``tile_format`` does by default [deg]: none for format 2 (its exact runs are the
    smallest tiles and the cheapest build: merged runs end where format 2 does not predict them), the bounded merging
    of :mod:`shadowmatch.worker.runmerge` for format 1 (fewer runs, smaller tiles there)."""
    return 0.0 if tile_format >= 2 else DEFAULT_TOL_EL_DEG


BUILD_ZSTD_LEVEL = 9
"""The tiles' zstd level, chosen by measured bytes and CPU per boundary (``benchmarks/build_profile.py
--levels``, docs/worker.md): level 9 encodes 8-9x faster than level 19 (about 3.5 against 30 µs per
outdoor point, well below the kernel's 15-40 µs) for tiles 10-19 % larger (TST 9.4 against 8.1 B per
boundary, the dense district 13.3 against 12.1); between 9 and 15 the bytes barely fall."""


def quantisation_metadata(quantum_m: float = DEFAULT_QUANTUM_M) -> dict[str, float]:
    """The archive metadata's ``quantisation``: the coordinate quantum and the elevation error bound it gives
    (docs/tile-format.md §5: ≤ 0.25° for every edge at least 0.3 m from the point at a 1 mm quantum; the
    bound grows linearly with the quantum; ``test_elevation_error_within_stated_bound`` checks it)."""
    return {
        "coordinate_quantum_m": quantum_m,
        "elevation_error_max_deg": round(0.25 * quantum_m / 0.001, 9),
        "elevation_error_min_distance_m": 0.3,
    }


@dataclass(frozen=True)
class BuildParams:
    """What a build computes. ``spacing_m`` grid spacing [m]; ``height_m`` point height above the
    terrain [m]; ``n_az`` azimuth bins; ``margin_m`` tiles within this distance of a footprint [m];
    ``bbox`` (min_lon, min_lat, max_lon, max_lat) [deg] or None; ``cell_m`` culling cell [m] (None: chosen
    per tile from the edges' lengths, :func:`shadowmatch.worker.skymask.grid_for`);
    ``target_points`` points per tile side (about); ``zstd_level`` tile compression level;
    ``run_tolerance_deg`` the runs' bounded merging (:mod:`shadowmatch.worker.runmerge`: merged bins within this
    elevation [deg] and ``run_dist_rel`` relative distance of the exact boundary; 0: the kernel's exact runs, the
    default with the default ``tile_format`` 2; :func:`default_run_tolerance_deg`)."""

    spacing_m: float = 1.0
    height_m: float = 1.5
    n_az: int = 360
    margin_m: float = 20.0
    bbox: tuple[float, float, float, float] | None = None
    cell_m: float | None = None
    target_points: int = 64
    zstd_level: int = BUILD_ZSTD_LEVEL
    run_tolerance_deg: float = default_run_tolerance_deg(DEFAULT_TILE_FORMAT)
    run_dist_rel: float = DEFAULT_DIST_REL
    tile_format: int = DEFAULT_TILE_FORMAT

    def check(self) -> None:
        if not (math.isfinite(self.height_m) and 0.0 <= self.height_m <= 1000.0):
            raise InputError(f"height above ground must be in [0, 1000] m, got {self.height_m!r}")
        if not 1 <= int(self.n_az) <= 65535:
            raise InputError(f"n_az must be in [1, 65535], got {self.n_az!r}")
        if self.cell_m is not None and not (math.isfinite(self.cell_m) and self.cell_m > 0):
            raise InputError(f"cell_m must be positive, got {self.cell_m!r}")
        if not 1 <= int(self.zstd_level) <= 22:
            raise InputError(f"zstd_level must be in [1, 22], got {self.zstd_level!r}")
        if not (math.isfinite(self.run_tolerance_deg) and 0.0 <= self.run_tolerance_deg <= MAX_RUN_TOLERANCE_DEG):
            raise InputError(f"the run tolerance must be in [0, {MAX_RUN_TOLERANCE_DEG}] degrees (0: exact runs; the "
                             f"format's bound is 0.25°), got {self.run_tolerance_deg!r}")
        if self.tile_format not in FORMAT_VERSIONS:
            raise InputError(f"the tile format version must be one of {FORMAT_VERSIONS}, got {self.tile_format!r}")
        if self.tile_format == 2 and int(self.n_az) > 32767:
            raise InputError(f"tile format 2 needs n_az <= 32767, got {self.n_az!r}")
        if not (math.isfinite(self.run_dist_rel) and 0.0 <= self.run_dist_rel <= 0.5):
            raise InputError(f"the relative distance tolerance of merged runs must be in [0, 0.5], got {self.run_dist_rel!r}")


@dataclass(frozen=True)
class TileResult:
    """What one task did: grid points, outdoor points, payload bytes (0 = no tile), seconds, cached."""

    tile: TileId
    n_points: int
    n_outdoor: int
    n_bytes: int
    seconds: float
    cached: bool


@dataclass
class BuildReport:
    """Totals of a build."""

    out_path: str
    n_tiles: int
    n_points: int
    n_outdoor: int
    archive_bytes: int
    payload_bytes: int
    seconds: float
    cached_tiles: int
    build_id: str
    metadata: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    """What the model's loaders skipped: problem → features (buildings, parts or polygons), as in the metadata."""

    @property
    def n_skipped(self) -> int:
        return sum(self.skipped.values())

    @property
    def bytes_per_boundary(self) -> float:
        return self.payload_bytes / self.n_outdoor if self.n_outdoor else float("nan")

    @property
    def outdoor_per_s(self) -> float:
        return self.n_outdoor / self.seconds if self.seconds > 0 else float("nan")


# --------------------------------------------------------------------------------------------------
# Hashing the inputs
# --------------------------------------------------------------------------------------------------


def _hash_value(h: Any, v: Any) -> None:
    if isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        h.update(f"nd{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif isinstance(v, float | int | str | bool) or v is None:
        h.update(repr(v).encode())
    elif isinstance(v, list | tuple):
        h.update(b"[")
        for x in v:
            _hash_value(h, x)
        h.update(b"]")
    else:
        h.update(repr(type(v)).encode())
        fields = getattr(v, "__dataclass_fields__", None)
        if fields is not None:
            for name in fields:
                if not name.startswith("_"):
                    h.update(name.encode())
                    _hash_value(h, getattr(v, name))
        else:
            h.update(repr(v).encode())


def model_digest(model: Any) -> str:
    """SHA-256 of a model's geometry, heights, terrain and origin (hex): the identity of a model."""
    import shapely

    h = hashlib.sha256()
    _hash_value(h, (float(model.origin_lat_deg), float(model.origin_lon_deg), str(model.height_datum)))
    fps = np.empty(len(model.buildings), dtype=object)
    fps[:] = [b.footprint for b in model.buildings]
    wkb = shapely.to_wkb(fps, hex=False, output_dimension=2, byte_order=1)  # one call for every footprint
    blds = model.buildings
    _hash_value(h, "\0".join(str(b.id) for b in blds))
    _hash_value(h, np.array([float(b.base_h_m) for b in blds]))
    _hash_value(h, np.array([np.nan if b.roof_h_m is None else float(b.roof_h_m) for b in blds]))
    _hash_value(h, np.array([0 if w is None else len(w) for w in wkb], dtype=np.int64))
    h.update(b"".join(w for w in wkb if w is not None))
    for i, b in enumerate(blds):
        if b.mesh_vertices_m is not None:
            _hash_value(h, i)
            _hash_value(h, np.asarray(b.mesh_vertices_m, dtype=np.float64))
            _hash_value(h, np.asarray(b.mesh_faces, dtype=np.int64))
    _hash_value(h, model.terrain)
    return h.hexdigest()


# --------------------------------------------------------------------------------------------------
# The job shipped to every worker, and the per-tile task
# --------------------------------------------------------------------------------------------------


@dataclass
class _Job:
    model: Any
    edges_ecef: Any
    scheme: TileScheme
    params: BuildParams
    staging_url: str
    build_key: str


@dataclass
class _Prepared:
    job: _Job
    footprints: Any
    staging: Staging


_WORKER: dict[tuple[str, str], _Prepared] = {}
"""The prepared job of this process (one per worker process; keyed by inputs and staging URL)."""


def _prepare(job: _Job) -> _Prepared:
    key = (job.build_key, job.staging_url)
    got = _WORKER.get(key)
    if got is None:
        from shadowmatch.worker.grid import Footprints

        got = _Prepared(job, Footprints(job.model), Staging(job.staging_url))
        _WORKER.clear()
        _WORKER[key] = got
    else:
        got.staging.fs.makedirs(got.staging.root, exist_ok=True)
    return got


def _init_worker(job: _Job, parent_pid: int) -> None:
    die_with_parent(parent_pid)  # a build killed (even by kill -9) takes its worker processes with it
    keep_freed_memory()  # no page faults for every tile's arrays again (heap.py)
    _prepare(job)


def compute_tile(job: _Job, tile: TileId, footprints: Any = None) -> tuple[bytes, int, int]:
    """(payload or b"" when the tile has no outdoor point, grid points, outdoor points)."""
    from shadowmatch.worker.grid import tile_edges, tile_points
    from shadowmatch.worker.skymask import skymask

    p = job.params
    tp = tile_points(job.model, job.scheme, tile, height_m=p.height_m, footprints=footprints)
    n_pts = len(tp.outdoor)
    out = tp.outdoor
    n_out = int(out.sum())
    if n_out == 0:
        return b"", n_pts, 0
    px, py, pz = tp.east_m[out], tp.north_m[out], tp.z_m[out]
    edges = tile_edges(job.edges_ecef, job.scheme, tile, px, py, pz)  # the tile cull done with the transform
    res = skymask(px, py, pz, edges, p.n_az, cell_m=p.cell_m, values=False, bins=False, tile_cull=False)
    # The kernel's runs (as TileBoundaries.from_bin_edges would make them from its winning edges per bin), merged
    # within the run tolerance (exact with run_tolerance_deg = 0), the bins that would decode off repaired.
    ground = np.asarray(tp.ground_h_m[out], dtype=np.float64)
    counts, lengths, ids, edges_m, _ = tile_runs(px, py, pz, ground, edges.edges_m, res.run_counts, res.run_lengths,
                                                 res.run_edges, p)
    tb = TileBoundaries(
        tile=tile, points_per_side=job.scheme.points_per_side, n_az=int(p.n_az), height_above_ground_m=float(p.height_m),
        outdoor=np.asarray(out, dtype=bool), ground_h_m=ground, edges_m=edges_m, run_counts=counts,
        run_lengths=lengths, run_edges=ids, quantum_m=DEFAULT_QUANTUM_M,
    )
    tb = snap_tile_runs(tb, px, py, pz, res.run_counts, res.run_lengths, res.run_edges, p)
    return encode_tile(tb, level=p.zstd_level, version=p.tile_format), n_pts, n_out


def snap_tile_runs(tb: TileBoundaries, px: Any, py: Any, pz: Any, exact_counts: Any, exact_lengths: Any,
                   exact_edges: Any, params: BuildParams) -> TileBoundaries:
    """A format 2 tile's run ends moved to their predictions where the run tolerance allows
    (:func:`shadowmatch.worker.runmerge.snap_runs`); ``tb`` unchanged for formats 1 and 3 or exact runs
    (``run_tolerance_deg == 0``). ``px, py, pz`` the kernel's points, ``exact_*`` its runs."""
    if params.tile_format != 2 or params.run_tolerance_deg == 0.0 or len(tb.run_counts) == 0:
        return tb
    from shadowmatch.core.tiles import runpredict
    from shadowmatch.worker.runmerge import snap_runs

    res = runpredict.residuals(*runpredict.tile_inputs(tb), tb.run_counts, tb.run_lengths, tb.run_edges, tb.n_az)
    lengths, _ = snap_runs(px, py, pz, tb.edges_m, exact_counts, exact_lengths, exact_edges, tb.run_counts,
                           tb.run_lengths, tb.run_edges, res, tb.n_az, tol_el_deg=params.run_tolerance_deg,
                           dist_rel=params.run_dist_rel, quantum_m=tb.quantum_m,
                           decoded_pz_m=decoded_heights(tb.ground_h_m, params, tb.quantum_m))
    return replace(tb, run_lengths=lengths)


MERGE_MIN_GAIN = 0.9
"""A tile keeps its merged runs when they are at most this share of its exact runs, else its exact runs."""


def tile_runs(px: Any, py: Any, pz: Any, ground_h_m: Any, edges_m: Any, run_counts: Any, run_lengths: Any,
              run_edges: Any, params: BuildParams, quantum_m: float = DEFAULT_QUANTUM_M) -> tuple[Any, Any, Any, Any, Any]:
    """The runs a build writes for a tile from the kernel's exact runs: merged (:func:`merge_tile_runs`) where that
    removes at least ``1 − MERGE_MIN_GAIN`` of them, else exact, then every bin that would decode beyond the
    tolerance given an edge of its own (:func:`shadowmatch.worker.runmerge.repair_runs`). Returns (run_counts,
    run_lengths, run_edges, edges_m, RepairStats): ``edges_m`` is the tile's edge table with the repair segments."""
    from shadowmatch.worker.runmerge import repair_runs

    pzq = decoded_heights(ground_h_m, params, quantum_m)
    counts, lengths, ids = merge_tile_runs(px, py, pz, ground_h_m, edges_m, run_counts, run_lengths, run_edges,
                                           params, quantum_m, decoded_pz_m=pzq)
    if len(lengths) > MERGE_MIN_GAIN * len(run_lengths):
        # Few runs merged: the exact runs (merged runs moved here and there make the neighbours' runs less alike for
        # zstd, so they need not be smaller; TST's tiles came out 1.01x the exact ones' bytes). No error, no cost.
        counts, lengths, ids = run_counts, run_lengths, run_edges
    return repair_runs(px, py, pz, edges_m, run_counts, run_lengths, run_edges, counts, lengths, ids,
                       int(params.n_az), quantum_m=quantum_m, decoded_pz_m=pzq)


def decoded_heights(ground_h_m: Any, params: BuildParams, quantum_m: float = DEFAULT_QUANTUM_M) -> Any:
    """The point heights as the decoder computes them: quantised ground + quantised height above it [m]."""
    q = quantum_m
    return np.rint(np.asarray(ground_h_m, dtype=np.float64) / q) * q + round(float(params.height_m) / q) * q


def merge_tile_runs(px: Any, py: Any, pz: Any, ground_h_m: Any, edges_m: Any, run_counts: Any, run_lengths: Any,
                    run_edges: Any, params: BuildParams, quantum_m: float = DEFAULT_QUANTUM_M,
                    decoded_pz_m: Any = None) -> tuple[Any, Any, Any]:
    """A tile's exact runs merged as the build does (``params.run_tolerance_deg``, ``params.run_dist_rel``), the
    candidates checked at the point heights the decoder will compute (quantised ground + quantised point height:
    :func:`decoded_heights`, or ``decoded_pz_m`` when the caller has them)."""
    from shadowmatch.worker.runmerge import merge_runs

    if params.run_tolerance_deg == 0.0:
        return run_counts, run_lengths, run_edges
    return merge_runs(px, py, pz, edges_m, run_counts, run_lengths, run_edges, int(params.n_az),
                      tol_el_deg=params.run_tolerance_deg, dist_rel=params.run_dist_rel, quantum_m=quantum_m,
                      far_end_ties=params.tile_format >= 2,
                      decoded_pz_m=decoded_heights(ground_h_m, params, quantum_m) if decoded_pz_m is None else decoded_pz_m)


def _run_tile(job: _Job, tile: TileId) -> TileResult:
    t0 = time.perf_counter()
    prep = _prepare(job)
    tile = TileId(*tile)
    name = tile_name(tile, task_key(job.build_key, tile))
    n_side = job.scheme.points_per_side
    staged = prep.staging.read(name)
    if staged_ok(staged, tile):
        assert staged is not None
        n_out = read_header(staged).n_outdoor if staged else 0
        return TileResult(tile, n_side * n_side, n_out, len(staged), time.perf_counter() - t0, True)
    payload, n_pts, n_out = compute_tile(job, tile, prep.footprints)
    prep.staging.write(name, payload)
    return TileResult(tile, n_pts, n_out, len(payload), time.perf_counter() - t0, False)


def _run_tile_pool(tile: TileId) -> TileResult:
    """Process-pool entry: the job arrived through the initializer."""
    (prep,) = _WORKER.values()
    return _run_tile(prep.job, tile)


def _run_tile_dask(tile: tuple[int, int, int], job: _Job) -> TileResult:
    return _run_tile(job, TileId(*tile))


# --------------------------------------------------------------------------------------------------
# Runners
# --------------------------------------------------------------------------------------------------


def _run_local(job: _Job, tiles: list[TileId], workers: int) -> Iterator[TileResult]:
    if workers <= 1 or len(tiles) <= 1:
        _prepare(job)
        for t in tiles:
            yield _run_tile(job, t)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(method)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(job, os.getpid())) as ex:
        futs = [ex.submit(_run_tile_pool, t) for t in tiles]
        try:
            for f in as_completed(futs):
                yield f.result()
        except BaseException:
            for f in futs:
                f.cancel()
            raise


def _run_dask(job: _Job, tiles: list[TileId], scheduler: str, workers: int) -> Iterator[TileResult]:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:  # nothing there, refused, not an address
            raise InputError(f"--scheduler {scheduler!r}: cannot reach a Dask scheduler there within "
                             f"{SCHEDULER_TIMEOUT_S:g} s ({type(exc).__name__}: {str(exc)[:200]}); give its address "
                             "(tcp://host:8786) or 'local'") from None
    try:
        if cluster is not None:  # worker processes of our own: they keep what they free (heap.py)
            client.run(keep_freed_memory)
        job_f = client.scatter(job, broadcast=True, hash=False)
        # as_completed on this client's own event loop: by default it takes the *default* client's loop, and
        # when the submitting process has another Client (a notebook's, a test's) a future reset by a lost
        # worker is then awaited on two loops ("bound to a different event loop").
        done = as_completed(
            client.map(_run_tile_dask, [tuple(t) for t in tiles], job=job_f, pure=False), loop=client.loop
        )
        # No list of the futures is kept: each is released once its (small) result is read, so neither the
        # workers nor the scheduler hold results for the whole city; the payloads are in the staging area.
        for f in done:
            r = f.result()
            f.release()
            yield r
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# --------------------------------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------------------------------


def _build_time(model: Any, override: str | float | None) -> str:
    sde = os.environ.get("SOURCE_DATE_EPOCH")
    if sde:
        try:
            ts = float(int(sde))
        except ValueError:
            raise InputError(f"SOURCE_DATE_EPOCH must be an integer (seconds since 1970), got {sde!r}") from None
    elif override is not None:
        if isinstance(override, str):
            return override
        ts = float(override)
    else:
        mt = [os.stat(s).st_mtime for s in getattr(model, "sources", []) if os.path.exists(str(s))]
        ts = float(int(max(mt))) if mt else 0.0
    return _dt.datetime.fromtimestamp(ts, tz=_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _is_local(url: str) -> bool:
    return "://" not in url or url.startswith("file://")


def build_archive(
    model: Any,
    out_path: str | os.PathLike[str],
    *,
    spacing_m: float = 1.0,
    height_m: float = 1.5,
    n_az: int = 360,
    bbox: tuple[float, float, float, float] | None = None,
    margin_m: float = 20.0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    staging: str | None = None,
    keep_staging: bool = False,
    name: str | None = None,
    attribution: str = "",
    build_time: str | float | None = None,
    cell_m: float | None = None,
    zstd_level: int = BUILD_ZSTD_LEVEL,
    run_tolerance_deg: float | None = None,
    run_dist_rel: float = DEFAULT_DIST_REL,
    tile_format: int = DEFAULT_TILE_FORMAT,
    max_tiles: int | None = None,
    on_result: Callable[[TileResult], None] | None = None,
) -> BuildReport:
    """Build a skymask archive (PMTiles v3) for ``model`` at ``out_path`` (a path or fsspec URL).

    ``spacing_m`` grid spacing [m]; ``height_m`` points above the terrain [m]; ``n_az`` bins;
    ``bbox`` (min_lon, min_lat, max_lon, max_lat) [deg] restricts the tiles; ``margin_m`` builds
    tiles within this distance of a footprint [m]; ``workers`` processes (default: CPU count);
    ``scheduler``: None (processes), "local" (a Dask ``LocalCluster`` of ``workers`` processes) or a
    Dask scheduler address; ``staging``: the staging URL (default ``OUT.staging``); ``build_time``:
    see the module docstring; ``run_tolerance_deg``, ``run_dist_rel``: the runs' bounded merging
    (:class:`BuildParams`; 0: exact runs; None: :func:`default_run_tolerance_deg` of the format); ``tile_format``: the
    tiles' format version (:data:`DEFAULT_TILE_FORMAT` 2: run ends predicted from the edges, docs/tile-format.md §7;
    or 1: more bytes, faster decoding); ``max_tiles``: refuse larger builds. Returns a :class:`BuildReport`.
    """
    t0 = time.perf_counter()
    if run_tolerance_deg is None:
        run_tolerance_deg = default_run_tolerance_deg(int(tile_format))
    params = BuildParams(spacing_m, height_m, int(n_az), margin_m, bbox, cell_m, 64, zstd_level,
                         float(run_tolerance_deg), float(run_dist_rel), int(tile_format))
    params.check()
    out_url = os.fspath(out_path)
    staging_url = staging or f"{out_url}.staging"
    if workers is None:
        workers = os.cpu_count() or 1
    if not 1 <= workers <= max_workers():
        raise InputError(f"workers must be in [1, {max_workers()}] (four per CPU here), got {workers}")
    lock_at = out_url if _is_local(out_url) else staging_url if _is_local(staging_url) else None
    lock = BuildLock(lock_at.removeprefix("file://")) if lock_at is not None else contextlib.nullcontext()
    with lock:
        return _build(model, params, out_url, staging_url, workers, scheduler, progress, keep_staging, name,
                      attribution, build_time, max_tiles, on_result, t0)


def _build(model: Any, params: BuildParams, out_url: str, staging_url: str, workers: int, scheduler: str | None,
           progress: bool, keep_staging: bool, name: str | None, attribution: str, build_time: str | float | None,
           max_tiles: int | None, on_result: Callable[[TileResult], None] | None, t0: float) -> BuildReport:
    """:func:`build_archive` once its arguments are checked and its output locked."""
    job, tiles = _plan(model, params, staging_url, max_tiles)
    stage = Staging(staging_url)
    results = _run(job, tiles, workers, scheduler, progress, on_result, t0)
    built = [t for t in sorted(tiles) if results[t].n_bytes > 0]
    if not built:
        raise InputError("every tile is indoors: no outdoor grid point to build (check footprints and bbox)")
    metadata = _metadata(job, built, results, name or Path(out_url.rstrip("/")).stem, attribution, build_time)
    archive_bytes, payload_bytes = _pack(stage, job.build_key, built, metadata, out_url)
    if not keep_staging:
        stage.remove()
    seconds = time.perf_counter() - t0
    n_side = job.scheme.points_per_side
    rep = BuildReport(
        out_url, len(built), len(tiles) * n_side * n_side, metadata["outdoor_points"], archive_bytes,
        payload_bytes, seconds, sum(r.cached for r in results.values()), job.build_key[:32], metadata,
        dict(metadata["skipped_features"]),
    )
    log.info(
        "built %s: %d tiles, %d outdoor points, %.1f s (%.0f outdoor points/s), %.1f B per boundary",
        out_url, rep.n_tiles, rep.n_outdoor, seconds, rep.outdoor_per_s, rep.bytes_per_boundary,
        extra={"event": "build_done", "tiles": rep.n_tiles, "outdoor": rep.n_outdoor, "seconds": round(seconds, 3),
               "archive_bytes": archive_bytes, "cached_tiles": rep.cached_tiles, "build_id": rep.build_id},
    )
    return rep


def _params_dict(params: BuildParams) -> dict[str, Any]:
    """The build parameters as JSON values (in the build key and the metadata)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(params).items()}


def _plan(model: Any, params: BuildParams, staging_url: str, max_tiles: int | None) -> tuple[_Job, list[TileId]]:
    """The job and its tasks: the tiles to build, the model's edges in ECEF, and the build key (a hash of
    everything the tiles depend on: the model, the parameters, the tile scheme, the format and kernel
    versions)."""
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints, edges_to_ecef, plan_tiles

    fps = Footprints(model)
    scheme, tiles = plan_tiles(model, params.spacing_m, margin_m=params.margin_m, bbox=params.bbox, footprints=fps)
    if not tiles:
        raise InputError("no tiles to build: no building footprint within the margin of the bbox")
    if max_tiles is not None and len(tiles) > max_tiles:
        raise InputError(f"the build covers {len(tiles)} tiles, more than the limit of {max_tiles}")
    edges_ecef = edges_to_ecef(model_edges(model), float(model.origin_lat_deg), float(model.origin_lon_deg))
    build_key = hashlib.sha256(
        json.dumps(
            {"model": model_digest(model), "params": _params_dict(params), "zoom": scheme.zoom,
             "n": scheme.points_per_side, "format": params.tile_format, "kernel": KERNEL_VERSION},
            sort_keys=True,
        ).encode()
    ).hexdigest()
    return _Job(model, edges_ecef, scheme, params, staging_url, build_key), tiles


def _run(
    job: _Job,
    tiles: list[TileId],
    workers: int,
    scheduler: str | None,
    progress: bool,
    on_result: Callable[[TileResult], None] | None,
    t0: float,
) -> dict[TileId, TileResult]:
    """Run every task (processes, or Dask with ``scheduler``) with a progress bar and a log record per
    tile; ``t0``: the build's start (``time.perf_counter``) for the rate shown."""
    scheme = job.scheme
    n_side = scheme.points_per_side
    log.info(
        "build: %d tiles (zoom %d, %d×%d points), %d edges, staging %s",
        len(tiles), scheme.zoom, n_side, n_side, len(job.edges_ecef), job.staging_url,
        extra={"event": "build_start", "tiles": len(tiles), "zoom": scheme.zoom, "points_per_side": n_side,
               "edges": len(job.edges_ecef), "build_id": job.build_key[:16], "workers": workers,
               "scheduler": scheduler or "processes"},
    )
    if scheduler is None and workers > 1:
        _warm_up()
    runner: Iterable[TileResult]
    if scheduler:
        runner = _run_dask(job, tiles, scheduler, workers)
    else:
        runner = _run_local(job, tiles, workers)

    from tqdm import tqdm

    results: dict[TileId, TileResult] = {}
    n_out_done = 0
    # The bar only on a terminal (tqdm's disable=None): in a log file its carriage-return frames are noise.
    # Without one, progress is an INFO record at every tenth of the tiles.
    drawn = progress and sys.stderr.isatty()
    next_log = max(1, len(tiles) // 10)
    with tqdm(total=len(tiles) * n_side * n_side, unit="pt", unit_scale=True, file=sys.stderr,
              disable=None if progress else True, desc="skymask", dynamic_ncols=True, smoothing=0.1) as bar:
        for r in runner:
            results[r.tile] = r
            n_out_done += r.n_outdoor
            bar.update(r.n_points)
            el = max(1e-9, time.perf_counter() - t0)
            bar.set_postfix_str(f"{n_out_done / el:,.0f} outdoor pt/s, {len(results)}/{len(tiles)} tiles", refresh=False)
            if not drawn and (len(results) % next_log == 0 or len(results) == len(tiles)):
                log.info("build: %d/%d tiles, %.0f outdoor points/s", len(results), len(tiles), n_out_done / el,
                         extra={"event": "build_progress", "tiles_done": len(results), "tiles": len(tiles)})
            log.debug(
                "tile %s: %d outdoor points, %d bytes, %.2f s%s", r.tile, r.n_outdoor, r.n_bytes, r.seconds,
                " (staged)" if r.cached else "",
                extra={"event": "tile_done", "tile": str(r.tile), "outdoor": r.n_outdoor, "bytes": r.n_bytes,
                       "seconds": round(r.seconds, 4), "cached": r.cached},
            )
            if on_result is not None:
                on_result(r)
    return results


def _metadata(
    job: _Job,
    built: list[TileId],
    results: dict[TileId, TileResult],
    name: str,
    attribution: str,
    build_time: str | float | None,
) -> dict[str, Any]:
    """The archive's metadata: ``core.tiles.archive.REQUIRED_METADATA`` and the build's own (docs/worker.md)."""
    model, scheme, params = job.model, job.scheme, job.params
    sources = [os.path.basename(str(s)) for s in getattr(model, "sources", [])]
    b0 = [scheme.tile_bounds(t) for t in built]
    bounds = [min(b[0] for b in b0), min(b[1] for b in b0), max(b[2] for b in b0), max(b[3] for b in b0)]
    ew, ns = scheme.spacing_m(built[len(built) // 2])
    return {
        "name": name,
        "attribution": attribution,
        "description": "shadowmatch building-boundary (skymask) tiles",
        "bounds": bounds,
        "zoom": scheme.zoom,
        "points_per_side": scheme.points_per_side,
        "grid_spacing_m": round(0.5 * (ew + ns), 6),
        "height_above_ground_m": params.height_m,
        "n_az": params.n_az,
        "bin_value": "bin k holds the highest edge at the bin-centre azimuth (k+0.5)*360/n_az",
        "quantisation": quantisation_metadata(DEFAULT_QUANTUM_M),
        "format_version": params.tile_format,
        "model_sources": sources,
        "model_crs": str(getattr(model, "crs", "")),
        "height_datum": str(getattr(model, "height_datum", "unknown")),
        "model_origin": [float(model.origin_lon_deg), float(model.origin_lat_deg)],
        "build_params": _params_dict(params),
        "build_time": _build_time(model, build_time),
        "build_id": job.build_key[:32],
        "tiles": len(built),
        "outdoor_points": int(sum(results[t].n_outdoor for t in built)),
        "kernel_version": KERNEL_VERSION,
        # what the loaders left out of the model (a building lost to an implausible height must not vanish
        # silently): problem -> count of features (buildings, parts or polygons)
        "skipped_features": {str(k): int(v) for k, v in sorted(dict(getattr(model, "skipped", {}) or {}).items())},
    }


def _pack(stage: Staging, build_key: str, built: list[TileId], metadata: dict[str, Any], out_url: str) -> tuple[int, int]:
    """Write the staged tiles, in tile-id order, into the archive at ``out_url`` (a local path, or a
    temporary file then uploaded through fsspec). Returns (archive bytes, payload bytes)."""
    from shadowmatch.core.tiles.archive import ArchiveWriter

    local_out = out_url if _is_local(out_url) else None
    tmp_dir = None
    if local_out is None:
        tmp_dir = tempfile.mkdtemp(prefix="shadowmatch-pack-")
        local_out = os.path.join(tmp_dir, "archive.pmtiles")
    elif local_out.startswith("file://"):
        local_out = local_out[len("file://"):]
    payload_bytes = 0
    with ArchiveWriter(local_out, metadata) as w:
        for t in built:
            data = stage.read(tile_name(t, task_key(build_key, t)))
            if not staged_ok(data, t) or not data:
                raise ArchiveError(f"staged tile {t} vanished or is corrupt in {stage.url}; rerun the build")
            payload_bytes += len(data)
            w.add_tile(t, data)
    archive_bytes = os.path.getsize(local_out)
    if tmp_dir is not None:
        import fsspec.core

        fs, path = fsspec.core.url_to_fs(out_url)
        fs.put_file(local_out, path)
        with contextlib.suppress(OSError):
            os.unlink(local_out)
            os.rmdir(tmp_dir)
    return archive_bytes, payload_bytes


def _warm_up() -> None:
    """Load (or compile) the numba kernel in the parent so forked workers inherit it."""
    from shadowmatch.worker.edgesets import EdgeSet
    from shadowmatch.worker.skymask import skymask

    es = EdgeSet(np.array([[1.0, -1.0, 5.0, 1.0, 1.0, 5.0]]), np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1, bool))
    skymask(np.zeros(1), np.zeros(1), np.zeros(1), es, 8)
    from shadowmatch.worker.runmerge import merge_runs, repair_runs

    one = np.ones(1, dtype=np.int64)
    merge_runs(np.zeros(1), np.zeros(1), np.zeros(1), es.edges_m, one, 8 * one, 0 * one, 8)
    repair_runs(np.zeros(1), np.zeros(1), np.zeros(1), es.edges_m, one, 8 * one, 0 * one, one, 8 * one, 0 * one, 8)
