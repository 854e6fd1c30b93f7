"""Bounded run merging: the fewest runs whose decoded boundary stays within a tolerance of the exact one; and the
repair of the bins whose decoded value would not.

The kernel (:mod:`shadowmatch.worker.kernel`) gives each point's exact runs: bins won by one edge. Real
footprints are digitised in short, nearly collinear segments, so where adjacent runs' edges nearly coincide one of
them can stand for the others (a Shinjuku boundary has 57-100 runs; docs/worker.md "Run merging" measures how many
merge). The decoder evaluates a run's edge as an infinite line at every bin centre θ
(``tan el = α sin θ + β cos θ`` clamped at 0, ``1/d = γ sin θ + δ cos θ``: :mod:`shadowmatch.core.tiles.edges`),
so one edge can stand for its neighbours' bins wherever its line passes within the tolerance of their exact
values. :func:`merge_runs` re-covers each point's bins with as few runs as possible such that at every bin
centre

- the decoded elevation is within ``tol_el_deg`` of the exact one (default :data:`DEFAULT_TOL_EL_DEG`),
- the decoded distance is within ``dist_rel`` (relative, default :data:`DEFAULT_DIST_REL`) of the exact one,
- open-sky bins stay open sky and building bins stay building bins (an open-sky run is never merged).

**The decoded value is checked, not the model's.** The candidate edges are evaluated from their coordinates as
the encoder quantises them (the tile's coordinate quantum) and from the point as the decoder places it (its
quantised ground height plus the quantised point height), in float64 with the decoder's formula, against the
exact value (the winning edge's unquantised coordinates, the kernel's point). So a merged bin's error is at most
the tolerance plus the decoder's float32 and arctangent error (≤ 3e-5°), whatever the line's extension beyond its
segment does to the quantisation error; a bin kept on its own exact edge has the format's quantisation bound
(docs/tile-format.md §5). The exact winner of a bin is always accepted for that bin, so merging never fails.

**Covering (greedy max-reach).** A merged run is a union of consecutive exact runs: its boundaries are a subset of
the exact ones, which neighbouring points share (zstd finds a point's runs one point back; boundaries moved to
arbitrary bins break those matches and made TST's tiles larger, not smaller). At each run start ``k`` (an exact
run's start) every candidate edge ``c`` reaches some bin: the first from ``k`` where it leaves the tolerance,
snapped back to the start of the exact run holding it. Taking the candidate of largest reach and starting the next
run there is optimal among such covers for the given candidates (an exchange argument: any cover's first run ends
no later than the greedy one's, and the rest of the greedy cover starts no earlier). The candidates at ``k`` are
the edges of the exact run there and of the next ``window`` runs (default :data:`DEFAULT_WINDOW`: 12 gave
at most 0.05 % fewer runs on TST and Delft at 1.4-1.7x the cost, 30 none fewer on Shinjuku). Ties go to the
earlier candidate, the exact winner of ``k`` first. So a point never has more runs than its exact runs (they are
one such cover), and a point whose runs fall by fewer than ``min_saving`` keeps its exact runs.

**For format 2** (``far_end_ties``): format 2 stores a run's end as its difference from the end predicted from
the run's edge and the next one's (docs/tile-format.md §7), and a merged run whose edge stops short of the run's
end costs a residual. Among the candidates of equal (largest) reach, the one whose far end lies nearest the
reach then wins, instead of the earliest. The runs are as many and as close as without it. On the 8-tile samples
of ``benchmarks/tile_size.py`` (chosen on Shinjuku's): run ends predicted 89.7 → 93.1 % on Shinjuku and 72.4 →
82.1 % on Delft, format 2 bytes 0.96× and 0.91× (docs/worker.md, "Format 2"). After the repairs,
:func:`snap_runs` moves each run end that is still not where format 2 predicts it to the prediction, where the
bins between stay within the tolerance.

**Repairs** (:func:`repair_runs`, after the merging or on the exact runs). The merging checks the bins it moves to
another edge; the bins left on their exact edge have the format's quantisation bound, which fails where a ray
grazes its edge. So every such bin is decoded as the decoder will, and one that misses the tolerance gets a
one-bin run on a segment of its own across its ray (docs/worker.md, "Repairs").

The loops are compiled with numba (:mod:`shadowmatch.worker.runmerge_kernel`, imported on the first call: this
module's defaults are read by the CLI's parsers without numba); 1-5 µs a point (docs/worker.md).
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import InputError
from shadowmatch.core.tiles.edges import bin_centers_deg
from shadowmatch.core.tiles.tileformat import MAX_EDGES

__all__ = [
    "DEFAULT_DIST_REL",
    "DEFAULT_TOL_EL_DEG",
    "DEFAULT_WINDOW",
    "MAX_RUN_TOLERANCE_DEG",
    "REPAIR_DIST_ABS_M",
    "REPAIR_TOL_EL_DEG",
    "RepairStats",
    "merge_runs",
    "repair_runs",
    "snap_runs",
]

DEFAULT_TOL_EL_DEG = 0.2
"""Elevation tolerance of a merged bin [deg]: with the decoder's ≤ 3e-5° it stays within the format's 0.25°."""
MAX_RUN_TOLERANCE_DEG = 0.2
"""The largest tolerance a build takes: the format's 0.25° bound (docs/tile-format.md §5) holds up to it."""
DEFAULT_DIST_REL = 0.02
"""Relative distance tolerance of a merged bin (2 %; docs/worker.md, "Run merging", says why relative)."""
DEFAULT_WINDOW = 4
"""Candidates at a run start: the edges of the exact run there and of the next ``DEFAULT_WINDOW`` runs."""


def merge_runs(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    edges_m: F64,
    run_counts: I64,
    run_lengths: I64,
    run_edges: I64,
    n_az: int,
    *,
    tol_el_deg: float = DEFAULT_TOL_EL_DEG,
    dist_rel: float = DEFAULT_DIST_REL,
    quantum_m: float = 0.001,
    decoded_pz_m: F64 | None = None,
    window: int = DEFAULT_WINDOW,
    snap: bool = True,
    min_saving: int = 1,
    far_end_ties: bool = False,
) -> tuple[I64, I64, I64]:
    """Fewest runs within the tolerance of the exact runs (module docstring). Returns (run_counts, run_lengths,
    run_edges) in the layout of the input: each point's runs start at bin 0 and add up to ``n_az``.

    ``px_m, py_m, pz_m`` (n_points,) the points in the tile frame as the kernel saw them [m]; ``edges_m``
    (n_edges, 6) the tile's edges [m]; ``run_*`` the exact runs (:class:`shadowmatch.worker.skymask` result);
    ``quantum_m`` the encoder's coordinate quantum (the candidates are checked at quantised coordinates);
    ``decoded_pz_m`` (n_points,) the point heights as the decoder computes them (quantised ground + quantised
    point height; default ``pz_m``); ``window``, ``snap`` (merged runs are unions of whole exact runs),
    ``min_saving``, ``far_end_ties`` (ties to the candidate whose far end is nearest, for format 2): see the module
    docstring. ``tol_el_deg == 0`` returns the exact runs unchanged.
    """
    if not (math.isfinite(tol_el_deg) and 0.0 <= tol_el_deg < 45.0):
        raise InputError(f"the run tolerance must be in [0, 45) degrees, got {tol_el_deg!r}")
    if not (math.isfinite(dist_rel) and 0.0 <= dist_rel < 1.0):
        raise InputError(f"the relative distance tolerance must be in [0, 1), got {dist_rel!r}")
    counts = np.asarray(run_counts, dtype=np.int64)
    lengths = np.asarray(run_lengths, dtype=np.int64)
    ids = np.asarray(run_edges, dtype=np.int64)
    if tol_el_deg == 0.0 or len(counts) == 0 or len(edges_m) == 0:
        return counts, lengths, ids
    e = np.ascontiguousarray(edges_m, dtype=np.float64).reshape(-1, 6)
    eq = np.rint(e / quantum_m) * quantum_m
    pz = np.ascontiguousarray(pz_m, dtype=np.float64)
    pzq = pz if decoded_pz_m is None else np.ascontiguousarray(decoded_pz_m, dtype=np.float64)
    th = np.radians(bin_centers_deg(int(n_az)))
    out_l = np.empty(len(lengths), dtype=np.int64)
    out_e = np.empty(len(lengths), dtype=np.int64)
    out_c = np.empty(len(counts), dtype=np.int64)
    from shadowmatch.worker.runmerge_kernel import merge

    n = merge(np.ascontiguousarray(px_m, dtype=np.float64), np.ascontiguousarray(py_m, dtype=np.float64), pz, pzq,
               e, eq, counts, lengths, ids, np.sin(th), np.cos(th), math.tan(math.radians(tol_el_deg)),
               float(dist_rel), int(window), bool(snap), int(min_saving), bool(far_end_ties), out_l, out_e, out_c)
    return out_c, out_l[:n].copy(), out_e[:n].copy()


def snap_runs(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    edges_m: F64,
    exact_counts: I64,
    exact_lengths: I64,
    exact_edges: I64,
    run_counts: I64,
    run_lengths: I64,
    run_edges: I64,
    residuals: I64,
    n_az: int,
    *,
    tol_el_deg: float = DEFAULT_TOL_EL_DEG,
    dist_rel: float = DEFAULT_DIST_REL,
    quantum_m: float = 0.001,
    decoded_pz_m: F64 | None = None,
) -> tuple[I64, int]:
    """For format 2: each run's end moved to where format 2 predicts it, wherever the bins between the two ends,
    decoded on the edge that then holds them, stay within the tolerance of the exact boundary. Returns (run
    lengths, ends moved); the counts and edges stay.

    ``residuals``: each run's true end minus its predicted one (every run but each point's last, in run order:
    :func:`shadowmatch.core.tiles.runpredict.residuals` of the tile as the encoder will see it). A prediction
    depends on the run's edge and the next run's only, not on where either starts, so the ends can be moved one
    by one: a moved end's residual is then 0 and the others' stay. An end moves only if both runs keep a bin,
    neither is open sky, and every bin between the ends passes the merging's check (module docstring: decoded
    value, quantised coordinates, ``decoded_pz_m``, against the exact winner's value) on its new edge. The
    exact runs ``exact_*`` (the kernel's) give the exact values; ``run_*`` are the runs to be written (merged and
    repaired), on the edge table ``edges_m`` (the kernel's edges, repair segments after them)."""
    counts = np.asarray(run_counts, dtype=np.int64)
    lengths = np.asarray(run_lengths, dtype=np.int64)
    ids = np.asarray(run_edges, dtype=np.int64)
    e = np.ascontiguousarray(edges_m, dtype=np.float64).reshape(-1, 6)
    if len(counts) == 0 or len(e) == 0 or tol_el_deg == 0.0:
        return lengths, 0
    res = np.ascontiguousarray(residuals, dtype=np.int64)
    if len(res) != len(ids) - len(counts):
        raise InputError(f"{len(res)} residuals for {len(ids)} runs of {len(counts)} points")
    eq = np.rint(e / quantum_m) * quantum_m
    pz = np.ascontiguousarray(pz_m, dtype=np.float64)
    pzq = pz if decoded_pz_m is None else np.ascontiguousarray(decoded_pz_m, dtype=np.float64)
    th = np.radians(bin_centers_deg(int(n_az)))
    out = np.empty(len(lengths), dtype=np.int64)
    from shadowmatch.worker.runmerge_kernel import snap_ends

    moved = snap_ends(np.ascontiguousarray(px_m, dtype=np.float64), np.ascontiguousarray(py_m, dtype=np.float64), pz,
                      pzq, e, eq, np.asarray(exact_counts, dtype=np.int64), np.asarray(exact_lengths, dtype=np.int64),
                      np.asarray(exact_edges, dtype=np.int64), counts, lengths, ids, res, np.sin(th), np.cos(th),
                      math.tan(math.radians(tol_el_deg)), float(dist_rel), out)
    return out, int(moved)


REPAIR_TOL_EL_DEG = DEFAULT_TOL_EL_DEG
"""A bin on its exact edge whose decoded elevation is farther than this from the exact one is repaired [deg]: the
merging's tolerance, so that every bin a build writes is within it (0.05° repaired 2.4-15x as many bins on
Shinjuku, Zurich and Delft and made their tiles 1.7-6.9 % larger, against 0.6-1.0 % at 0.2°: docs/worker.md)."""
REPAIR_DIST_ABS_M = 0.005
"""... or whose decoded distance is farther than ``max(DEFAULT_DIST_REL·d, REPAIR_DIST_ABS_M)`` from the exact
``d`` (the floor: the coordinate quantum's own millimetre, which no edge can do better than at a few mm) [m]."""
REPAIR_HALF_WIDTH_M = 0.5
"""Half the length of a repair segment [m] (any length well above the quantum conditions it the same)."""


@dataclass(frozen=True)
class RepairStats:
    """What :func:`repair_runs` did to a tile: bins checked (those on their exact edge), bins whose decoded value
    missed the exact one, of those repaired, not repairable (no finite exact crossing, or the repair segment
    misses too: a point within millimetres of its edge), and left for want of room in the edge table."""

    checked: int = 0
    missed: int = 0
    repaired: int = 0
    unrepairable: int = 0
    no_room: int = 0

    def __add__(self, other: RepairStats) -> RepairStats:
        return RepairStats(*(a + b for a, b in zip(astuple(self), astuple(other), strict=True)))


def repair_runs(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    edges_m: F64,
    exact_counts: I64,
    exact_lengths: I64,
    exact_edges: I64,
    run_counts: I64,
    run_lengths: I64,
    run_edges: I64,
    n_az: int,
    *,
    tol_el_deg: float = REPAIR_TOL_EL_DEG,
    dist_rel: float = DEFAULT_DIST_REL,
    dist_abs_m: float = REPAIR_DIST_ABS_M,
    quantum_m: float = 0.001,
    decoded_pz_m: F64 | None = None,
) -> tuple[I64, I64, I64, F64, RepairStats]:
    """Give every bin whose decoded value would miss its exact one an edge of its own that does not.

    The format's quantisation bound (docs/tile-format.md §5) assumes a ray that crosses its edge at a fair angle.
    Where a ray meets its winning edge nearly along it (an edge pointing almost at the point, a nearly degenerate
    edge), moving an endpoint by half the coordinate quantum moves the crossing far along the edge's line: real
    LoD2 tiles decoded such bins degrees off, some with their finite distance as +inf. Every bin that the runs to
    be written (``run_*``: merged or exact) keep on its exact winner (from ``exact_*``) is decoded as the decoder
    will (quantised coordinates, ``decoded_pz_m``, float64) and compared with the exact value (unquantised edge,
    ``pz_m``): elevation within ``tol_el_deg``, a finite distance within ``max(dist_rel·d, dist_abs_m)``, +inf
    exactly where the exact distance is. A bin that misses becomes a one-bin run on a new edge: a level segment
    across its ray at the exact crossing and height (:data:`REPAIR_HALF_WIDTH_M` each side), which the ray meets
    at a right angle, so it decodes within the quantum's √2·ε/d; the segment is checked the same way and used only
    if it passes. Bins the merging moved to another edge were checked by the merging (:func:`merge_runs`).

    Returns (run_counts, run_lengths, run_edges, edges_m, stats): the runs with the repaired bins split out, the
    edge table with the repair segments appended (the encoder keeps the edges that runs use), and
    :class:`RepairStats`. The table never passes the format's largest one (``tileformat.MAX_EDGES`` used edges).
    """
    counts = np.asarray(run_counts, dtype=np.int64)
    lengths = np.asarray(run_lengths, dtype=np.int64)
    ids = np.asarray(run_edges, dtype=np.int64)
    e = np.ascontiguousarray(edges_m, dtype=np.float64).reshape(-1, 6)
    if len(counts) == 0 or len(e) == 0:
        return counts, lengths, ids, e, RepairStats()
    used = np.zeros(len(e), dtype=bool)
    used[ids[ids >= 0]] = True
    eq = np.empty_like(e)  # the rows the runs use, as the encoder will quantise them (a tile holds many more)
    eq[used] = np.rint(e[used] / quantum_m) * quantum_m
    pz = np.ascontiguousarray(pz_m, dtype=np.float64)
    pzq = pz if decoded_pz_m is None else np.ascontiguousarray(decoded_pz_m, dtype=np.float64)
    th = np.radians(bin_centers_deg(int(n_az)))
    cap = max(0, MAX_EDGES - int(used.sum()))
    same = run_counts is exact_counts and run_lengths is exact_lengths and run_edges is exact_edges
    rep_point = np.empty(cap, dtype=np.int64)
    rep_bin = np.empty(cap, dtype=np.int64)
    rep_geom = np.empty((cap, 6), dtype=np.float64)
    stats = np.zeros(5, dtype=np.int64)
    from shadowmatch.worker.runmerge_kernel import find_repairs, split_runs

    n = find_repairs(np.ascontiguousarray(px_m, dtype=np.float64), np.ascontiguousarray(py_m, dtype=np.float64), pz,
                     pzq, e, eq, np.asarray(exact_counts, dtype=np.int64), np.asarray(exact_lengths, dtype=np.int64),
                     np.asarray(exact_edges, dtype=np.int64), counts, lengths, ids, same, np.sin(th), np.cos(th),
                     math.tan(math.radians(tol_el_deg)), float(dist_rel), float(dist_abs_m), REPAIR_HALF_WIDTH_M,
                     float(quantum_m), rep_point, rep_bin, rep_geom, stats)
    rs = RepairStats(*(int(v) for v in stats))
    if n == 0:
        return counts, lengths, ids, e, rs
    out_c = np.empty(len(counts), dtype=np.int64)
    out_l = np.empty(len(lengths) + 2 * n, dtype=np.int64)
    out_e = np.empty(len(lengths) + 2 * n, dtype=np.int64)
    m = split_runs(counts, lengths, ids, rep_point[:n], rep_bin[:n], len(e), out_c, out_l, out_e)
    return out_c, out_l[:m].copy(), out_e[:m].copy(), np.concatenate([e, rep_geom[:n]]), rs
