"""Repair of bins that would decode off (worker/runmerge.py ``repair_runs``): a ray that meets its winning edge
nearly along it decodes far from the exact value once the edge's endpoints are quantised; the build gives such a
bin a segment of its own, and every bin of the written tile then decodes within the tolerance. Generated scenes of
grazing edges, and a real Shinjuku tile."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.tiles.edges import OPEN_SKY, bin_centers_deg, brute_force_bin_edges, runs_values
from shadowmatch.core.tiles.tileformat import TileBoundaries, decode_tile, encode_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme
from shadowmatch.worker import runmerge
from shadowmatch.worker.build import BuildParams, tile_runs
from shadowmatch.worker.runmerge import (
    DEFAULT_DIST_REL,
    REPAIR_DIST_ABS_M,
    REPAIR_TOL_EL_DEG,
    RepairStats,
    merge_runs,
    repair_runs,
)
from tests.worker.test_runmerge import shinjuku_exact_tile

DECODER_DEG = 1e-4
"""The decoder's float32 evaluation and arctangent (≤ 3e-5° stated; a margin for float32 near 90°)."""


def _grazing_scene(seed: int, east: np.ndarray, north: np.ndarray, n: int = 40) -> np.ndarray:
    """Sloped edges, each lying almost along the ray of one bin centre from one of the points (at 1e-5 to 1e-3
    rad to it, crossing it mid-segment 8-60 m away), endpoints off the millimetre grid: the case of Delft's and
    Shinjuku's bins that decoded degrees off."""
    rng = np.random.default_rng(seed)
    th = np.radians(bin_centers_deg(360))
    edges = []
    for _ in range(n):
        p = int(rng.integers(len(east)))
        k = int(rng.integers(360))
        u = np.array([np.sin(th[k]), np.cos(th[k])])
        nrm = np.array([u[1], -u[0]])
        r = rng.uniform(8.0, 60.0)
        half = rng.uniform(3.0, min(15.0, r - 4.0))  # the segment ends at least 4 m before the point
        phi = 10 ** rng.uniform(-5, -3) * rng.choice([-1, 1])
        d = u * np.cos(phi) + nrm * np.sin(phi)  # the edge's direction, phi off the ray
        mid = np.array([east[p], north[p]]) + r * u
        a, b = mid - half * d, mid + half * d
        z0 = rng.uniform(10.0, 80.0)
        z1 = z0 + rng.uniform(-8.0, 8.0)
        edges.append([a[0], a[1], z0, b[0], b[1], z1])
    return np.asarray(edges) + rng.uniform(-4e-4, 4e-4, (n, 6))  # off the quantum


def _decoded_errors(tb: TileBoundaries, el_x: np.ndarray, d_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per bin: the decoded elevation's error [deg], and whether the decoded distance misses its bound (beyond
    max(2 %, 5 mm), or finite in one and +inf in the other)."""
    dec = decode_tile(encode_tile(tb, level=1))
    err = np.abs(dec.el_deg.astype(np.float64) - el_x)
    d = dec.dist_m.astype(np.float64)
    fin_x, fin = np.isfinite(d_x), np.isfinite(d)
    both = fin_x & fin
    off = np.abs(np.where(both, d, 0.0) - np.where(both, d_x, 0.0))
    miss = (fin_x != fin) | (off > np.maximum(DEFAULT_DIST_REL * np.where(both, d_x, 0.0), REPAIR_DIST_ABS_M) + 1e-5)
    return err, miss


def _scene_tile(seed: int) -> tuple[TileBoundaries, np.ndarray, np.ndarray, np.ndarray]:
    tile, scheme = TileId(20, 0, 0), TileScheme(20, 8)
    _, _, east, north = scheme.point_positions(tile)
    ground = np.random.default_rng(seed).uniform(-0.5, 0.5, len(east)).round(3)  # on the quantum, as decoded
    pz = ground + 1.5
    edges = _grazing_scene(seed, east, north)
    be, _, _ = brute_force_bin_edges(east, north, pz, edges, 360)
    exact = TileBoundaries.from_bin_edges(tile, 8, 1.5, np.ones(64, dtype=bool), ground, edges, be)
    return exact, east, north, pz


@pytest.mark.parametrize("seed", range(5))
def test_repair_brings_every_grazing_bin_within_the_tolerance(seed: int) -> None:
    exact, px, py, pz = _scene_tile(seed)
    el_x, d_x = runs_values(px, py, pz, exact.edges_m, exact.run_counts, exact.run_lengths, exact.run_edges, 360)
    err0, miss0 = _decoded_errors(exact, el_x, d_x)
    assert (err0 > REPAIR_TOL_EL_DEG).sum() + miss0.sum() > 0  # the scene has bins that decode off without repair

    c, ln, ids, edges, st = repair_runs(px, py, pz, exact.edges_m, exact.run_counts, exact.run_lengths,
                                        exact.run_edges, exact.run_counts, exact.run_lengths, exact.run_edges, 360)
    rep = replace(exact, run_counts=c, run_lengths=ln, run_edges=ids, edges_m=edges)
    rep.validate()
    err, miss = _decoded_errors(rep, el_x, d_x)
    assert err.max() <= REPAIR_TOL_EL_DEG + DECODER_DEG
    assert not miss.any()
    assert st.unrepairable == 0 and st.no_room == 0
    assert st.repaired == st.missed == len(edges) - len(exact.edges_m) > 0
    assert st.missed >= int(((err0 > REPAIR_TOL_EL_DEG) | miss0).sum())  # every such bin was found
    # only the repaired bins changed edge, each is a run of one bin on its own new edge, open sky is untouched
    be0 = np.repeat(exact.run_edges, exact.run_lengths).reshape(el_x.shape)
    be1 = np.repeat(ids, ln).reshape(el_x.shape)
    changed = be0 != be1
    assert changed.sum() == st.repaired
    assert np.all(be1[changed] >= len(exact.edges_m))
    assert np.all(ln[ids >= len(exact.edges_m)] == 1)
    assert np.array_equal(be0 == OPEN_SKY, be1 == OPEN_SKY)


def test_repair_without_a_relative_distance_tolerance_checks_every_bin_alone() -> None:
    # dist_rel = 0 turns the whole-run test off (its bound divides by dist_rel): every bin is checked on its own,
    # against the tighter distance tolerance, so the same bins are checked and at least as many miss
    exact, px, py, pz = _scene_tile(1)
    args = (px, py, pz, exact.edges_m, exact.run_counts, exact.run_lengths, exact.run_edges, exact.run_counts,
            exact.run_lengths, exact.run_edges, 360)
    st = repair_runs(*args)[4]
    st0 = repair_runs(*args, dist_rel=0.0)[4]
    assert st0.checked == st.checked > 0
    assert st0.missed >= st.missed > 0


def test_repair_leaves_well_conditioned_tiles_alone() -> None:
    exact, px, py, pz = _scene_tile(0)
    keep = np.abs(exact.edges_m[:, 2]) < 0  # no edge: open sky everywhere
    empty = repair_runs(px, py, pz, exact.edges_m[keep], exact.run_counts, exact.run_lengths, exact.run_edges,
                        exact.run_counts, exact.run_lengths, exact.run_edges, 360)
    assert empty[4] == RepairStats()
    # a plain box around the points: no grazing ray, nothing to repair, the same arrays back
    box = np.array([[-40.0, -40, 20, 40, -40, 20], [40, -40, 20, 40, 40, 20], [40, 40, 20, -40, 40, 20],
                    [-40, 40, 20, -40, -40, 20]]) + 0.000123
    be, _, _ = brute_force_bin_edges(px, py, pz, box, 360)
    t = TileBoundaries.from_bin_edges(exact.tile, 8, 1.5, np.ones(64, dtype=bool), exact.ground_h_m, box, be)
    c, ln, ids, edges, st = repair_runs(px, py, pz, box, t.run_counts, t.run_lengths, t.run_edges, t.run_counts,
                                        t.run_lengths, t.run_edges, 360)
    assert st.missed == 0 and st.checked == 64 * 360
    assert np.array_equal(c, t.run_counts) and np.array_equal(ln, t.run_lengths) and np.array_equal(ids, t.run_edges)
    assert edges.shape == box.shape


def test_merged_bins_are_left_to_the_merging_and_repairs_respect_the_table_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    exact, px, py, pz = _scene_tile(1)
    mc, ml, me = merge_runs(px, py, pz, exact.edges_m, exact.run_counts, exact.run_lengths, exact.run_edges, 360)
    c, ln, ids, edges, st = repair_runs(px, py, pz, exact.edges_m, exact.run_counts, exact.run_lengths,
                                        exact.run_edges, mc, ml, me, 360)
    be_x = np.repeat(exact.run_edges, exact.run_lengths)
    assert st.checked == int(((np.repeat(me, ml) == be_x) & (be_x >= 0)).sum())  # the bins on their exact edge
    assert st.repaired > 0
    # no room left in the edge table: nothing is repaired, and the tile says so
    used = len(np.unique(me[me >= 0]))
    monkeypatch.setattr(runmerge, "MAX_EDGES", used)
    c2, ln2, ids2, edges2, st2 = repair_runs(px, py, pz, exact.edges_m, exact.run_counts, exact.run_lengths,
                                             exact.run_edges, mc, ml, me, 360)
    assert st2.repaired == 0 and st2.no_room == st.missed - st.unrepairable
    assert np.array_equal(ids2, me) and np.array_equal(ln2, ml) and len(edges2) == len(exact.edges_m)


def test_every_bin_of_a_real_shinjuku_tile_decodes_within_the_tolerance(tmp_path: Path) -> None:
    got = shinjuku_exact_tile(tmp_path)
    if got is None:
        pytest.skip("the Shinjuku PLATEAU tiles are not in the shared data (set SHADOWMATCH_DATA)")
    exact, px, py, pz, ground, edges_m, res = got
    el_x, d_x = runs_values(px, py, pz, edges_m, res.run_counts, res.run_lengths, res.run_edges, 360)
    # merged (format 1's default) and exact runs (the default build's)
    for params in (BuildParams(run_tolerance_deg=runmerge.DEFAULT_TOL_EL_DEG, tile_format=1), BuildParams(run_tolerance_deg=0.0)):
        c, ln, ids, edges, st = tile_runs(px, py, pz, ground, edges_m, res.run_counts, res.run_lengths,
                                          res.run_edges, params)
        written = replace(exact, run_counts=c, run_lengths=ln, run_edges=ids, edges_m=edges)
        err, miss = _decoded_errors(written, el_x, d_x)
        bad = (err > REPAIR_TOL_EL_DEG + DECODER_DEG) | miss
        assert bad.sum() <= st.unrepairable  # only bins the repair could not fix (a point within mm of a wall)
        assert st.no_room == 0
