"""Skymask kernels: exact against the brute-force edge reference, and against ray casting on real models."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely

from shadowmatch.core.tiles.edges import bin_centers_deg, brute_force_bin_edges, runs_from_bin_edges
from shadowmatch.worker.edgesets import EdgeSet, mesh_edges, model_edges, prism_edges
from shadowmatch.worker.raycast import model_triangles, raycast_reference
from shadowmatch.worker.skymask import COARSE_GRID, FINE_GRID, candidate_edges, grid_for, serpentine, skymask
from tests.conftest import require
from tests.worker.skymask_models import (
    gable_meshes,
    outdoor_points,
    random_boxes,
    special_polygons,
)


def _assert_same_winners(res, be, el, edges_m):
    """Winning edges agree except ties (equal elevation to 1e-9 in tan), elevations to 1e-4°."""
    diff = res.bin_edge != be
    if diff.any():
        # A tie: both edges give the same elevation at that bin (e.g. a shared corner at a bin centre).
        assert np.allclose(res.el_deg[diff], el[diff], atol=1e-4), "different winners with different elevations"
    assert diff.mean() < 1e-3
    assert np.max(np.abs(res.el_deg - el)) < 1e-4
    fin = np.isfinite(el)
    assert np.array_equal(np.isfinite(res.dist_m), np.isfinite(el) & (be >= 0)) or fin.all()


@pytest.mark.parametrize("seed", [0, 1])
def test_prism_kernel_matches_brute_force(seed: int) -> None:
    boxes = random_boxes(seed, 30, 150.0) + special_polygons()
    es = EdgeSet.concat([prism_edges(fp, h) for fp, h in boxes])
    pts = outdoor_points([fp for fp, _ in boxes], seed + 10, 300, 160.0)
    pz = np.full(len(pts), 1.5)
    res = skymask(pts[:, 0], pts[:, 1], pz, es, 360)
    be, el, dist = brute_force_bin_edges(pts[:, 0], pts[:, 1], pz, es.edges_m, 360)
    _assert_same_winners(res, be, el, es.edges_m)
    both = np.isfinite(dist) & np.isfinite(res.dist_m)
    assert np.allclose(res.dist_m[both], dist[both], rtol=1e-5, atol=1e-4)
    assert np.array_equal(np.isfinite(dist), np.isfinite(res.dist_m))


@pytest.mark.parametrize("n_az", [360, 100, 90])
def test_culling_changes_nothing(n_az: int) -> None:
    boxes = random_boxes(3, 60, 400.0)
    es = EdgeSet.concat([prism_edges(fp, h) for fp, h in boxes])
    pts = outdoor_points([fp for fp, _ in boxes], 5, 400, 300.0)
    pz = np.full(len(pts), 1.5)
    a = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, cull=True, cell_m=32.0, block_cells=2)
    b = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, cull=False)
    same = a.bin_edge == b.bin_edge
    assert same.all()  # ties go to the lowest edge number whatever the visiting order
    assert np.max(np.abs(a.el_deg - b.el_deg)) < 1e-6
    assert a.stats["edges_tested"] < b.stats["edges_tested"]  # the culls did skip work


def _clustered_scene(seed: int) -> tuple[EdgeSet, np.ndarray]:
    """A 600 m district and points in one 40 m patch of it (as a tile's points are): the tile cull and
    the grid culls both skip work there."""
    boxes = random_boxes(seed, 90, 300.0)
    es = EdgeSet.concat([prism_edges(fp, h) for fp, h in boxes])
    pts = outdoor_points([fp for fp, _ in boxes], seed + 20, 400, 20.0)
    return es, pts


@pytest.mark.parametrize(("seed", "n_az"), [(3, 360), (4, 90), (5, 100)])
def test_every_shortcut_gives_bit_identical_winners(seed: int, n_az: int) -> None:
    """The grid culls, the warm start, the tile cull and the visiting order only skip edges that cannot
    beat the boundary, and ties go to the lowest edge number: every combination gives exactly the
    winners of visiting every edge, and the kernel's runs are those of its winners."""
    es, pts = _clustered_scene(seed)
    pz = np.full(len(pts), 1.5)
    ref = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, cull=False)
    rng = np.random.default_rng(seed)
    variants = {
        "grid culls": dict(cull=True, warm=False, tile_cull=False),
        "warm start": dict(cull=True, warm=True, tile_cull=False),
        "tile cull": dict(cull=True, warm=False, tile_cull=True),
        "all, fine grid": dict(cull=True, cell_m=8.0, block_cells=2),
        "all, shuffled": dict(cull=True, visit=rng.permutation(len(pts))),
        "no cull, warm, tile cull": dict(cull=False, warm=True, tile_cull=True),
        "no far field": dict(cull=True, far_field=False),
        "far field beyond 20 m, fine grid": dict(cull=True, near_m=20.0, cell_m=8.0, block_cells=2),
        "far field beyond 60 m, shuffled": dict(cull=True, near_m=60.0, visit=rng.permutation(len(pts))),
        "all far field": dict(cull=True, near_m=-1.0, cell_m=16.0, block_cells=2),
        "far lists per point group, 2 × 2": dict(cull=True, near_m=20.0, cell_m=8.0, block_cells=2, far_groups=2),
        "far lists per point group, 5 × 5, shuffled": dict(cull=True, near_m=20.0, far_groups=5,
                                                          visit=rng.permutation(len(pts))),
        "far lists for all points at once": dict(cull=True, near_m=20.0, far_groups=1),
        "point by point (no groups)": dict(cull=True, group_m=0.0),
        "groups of 1 m": dict(cull=True, group_m=1.0, near_m=20.0, cell_m=8.0, block_cells=2),
        "groups of 10 m, shuffled": dict(cull=True, group_m=10.0, visit=rng.permutation(len(pts))),
        "groups of 40 m, no far field": dict(cull=True, group_m=40.0, far_field=False),
    }
    counts, lengths, edges = runs_from_bin_edges(ref.bin_edge)
    for name, kw in variants.items():
        res = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, **kw)
        assert np.array_equal(res.bin_edge, ref.bin_edge), name
        assert np.array_equal(res.el_deg, ref.el_deg), name
        assert np.array_equal(res.dist_m, ref.dist_m), name
        assert np.array_equal(res.run_counts, counts), name
        assert np.array_equal(res.run_lengths, lengths), name
        assert np.array_equal(res.run_edges, edges), name
    runs_only = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, bins=False, values=False)
    assert runs_only.bin_edge.shape == (0, n_az) and runs_only.el_deg.shape == (0, n_az)
    assert np.array_equal(runs_only.run_lengths, lengths) and np.array_equal(runs_only.run_edges, edges)
    full = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, cull=True)
    assert full.stats["tile_culled"] > 0 and full.stats["warm_edges"] > 0  # the shortcuts did act
    assert full.stats["edges_tested"] < ref.stats["edges_tested"]
    far = skymask(pts[:, 0], pts[:, 1], pz, es, n_az, cull=True, near_m=20.0, cell_m=8.0, block_cells=2)
    assert far.stats["far_cells_checked"] > 0 and far.stats["far_cells_opened"] > 0  # the far field did act


def test_tile_cull_drops_only_edges_that_never_pass_the_per_point_tests() -> None:
    """An edge :func:`candidate_edges` drops never wins a bin at any of the points, with every edge
    visited, and the edges it drops include back faces (not only edges below the points)."""
    es, pts = _clustered_scene(6)
    pz = np.full(len(pts), 1.5)
    keep = candidate_edges(pts[:, 0], pts[:, 1], pz, es)
    ref = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cull=False, tile_cull=False)
    won = np.unique(ref.bin_edge[ref.bin_edge >= 0])
    assert keep[won].all()
    dropped = ~keep
    above = np.maximum(es.edges_m[:, 2], es.edges_m[:, 5]) > 1.5
    assert (dropped & above).sum() > 0.2 * len(es)  # back faces of the district, seen from the patch


def test_serpentine_visits_every_outdoor_point_once_neighbour_after_neighbour() -> None:
    outdoor = np.ones(16, dtype=bool)
    outdoor[[5, 10]] = False
    v = serpentine(outdoor, 4)
    assert sorted(v.tolist()) == list(range(14))
    # rows 0 and 2 west to east, rows 1 and 3 east to west (outdoor numbering: row-major)
    assert v.tolist() == [0, 1, 2, 3, 6, 5, 4, 7, 8, 9, 13, 12, 11, 10]


def test_wrap_around_north_and_values() -> None:
    """A wall straddling north: bins on both sides of 0°/360° get exactly atan(h / d(θ))."""
    es = prism_edges(shapely.box(-8.0, 10.0, 8.0, 20.0), 21.5)
    res = skymask(np.zeros(1), np.zeros(1), np.full(1, 1.5), es, 360)
    az = bin_centers_deg(360)
    # The south face y = 10 spans azimuths within atan(8/10) of north.
    half = math.degrees(math.atan(8.0 / 10.0))
    inside = (az < half) | (az > 360.0 - half)
    expect = np.degrees(np.arctan(20.0 / (10.0 / np.cos(np.radians(az)))))
    assert np.all(res.bin_edge[0, inside] >= 0)
    assert np.all(res.bin_edge[0, ~inside] == -1)
    assert np.allclose(res.el_deg[0, inside], expect[inside], atol=1e-4)
    assert np.allclose(res.dist_m[0, inside], (10.0 / np.cos(np.radians(az)))[inside], rtol=1e-5)
    assert np.all(res.el_deg[0, ~inside] == 0) and np.all(np.isinf(res.dist_m[0, ~inside]))
    # The winning edge is always the south face (the others face away or are hidden).
    assert len(np.unique(res.bin_edge[0, inside])) == 1


def test_point_above_roofs_sees_open_sky() -> None:
    es = prism_edges(shapely.box(5, 5, 15, 15), 10.0)
    res = skymask(np.zeros(2), np.zeros(2), np.array([10.0, 30.0]), es, 72)
    assert np.all(res.bin_edge == -1) and np.all(res.el_deg == 0)


def test_mesh_kernel_matches_brute_force_over_all_triangle_edges() -> None:
    v, f, fps = gable_meshes()
    es = mesh_edges(v, f)
    all_edges = np.vstack([np.hstack([v[f[:, i]], v[f[:, (i + 1) % 3]]]) for i in range(3)])
    assert len(es) < len(all_edges)  # dedup + silhouette-irrelevant vertical edges dropped
    pts = outdoor_points(fps, 7, 250, 110.0)
    pz = np.full(len(pts), 1.5)
    res = skymask(pts[:, 0], pts[:, 1], pz, es, 360)
    _, el, _ = brute_force_bin_edges(pts[:, 0], pts[:, 1], pz, all_edges, 360)
    assert np.max(np.abs(res.el_deg - el)) < 1e-4


def _fine_mesh_scene() -> tuple[EdgeSet, np.ndarray]:
    """Gable houses subdivided twice (edges of a few metres, as in LoD2 meshes) and points in a 40 m patch."""
    import trimesh

    v, f, fps = gable_meshes(seed=5, n=40, extent_m=150.0)
    m = trimesh.Trimesh(v, f, process=False).subdivide().subdivide()
    es = mesh_edges(np.asarray(m.vertices), np.asarray(m.faces))
    pts = outdoor_points(fps, 11, 300, 20.0)
    return es, pts


def test_grid_for_picks_the_fine_grid_for_short_mesh_edges_only() -> None:
    prisms = EdgeSet.concat([prism_edges(fp, h) for fp, h in random_boxes(3, 60, 400.0)])
    assert grid_for(prisms.edges_m) == COARSE_GRID
    es, _ = _fine_mesh_scene()
    assert np.median(np.hypot(es.edges_m[:, 3] - es.edges_m[:, 0], es.edges_m[:, 4] - es.edges_m[:, 1])) < 15.0
    assert grid_for(es.edges_m) == FINE_GRID
    assert grid_for(np.zeros((0, 6))) == COARSE_GRID


def test_fine_grid_on_a_mesh_gives_bit_identical_winners_with_less_work() -> None:
    """The default grid for short mesh edges (8 m cells) against every edge visited and against the coarse
    grid: the same winners, values and runs; and fewer edges tested than with 64 m cells (why it is chosen)."""
    es, pts = _fine_mesh_scene()
    assert len(es) > 400  # the culls are on by default
    pz = np.full(len(pts), 1.5)
    ref = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cull=False)
    auto = skymask(pts[:, 0], pts[:, 1], pz, es, 360)
    coarse = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cell_m=COARSE_GRID[0], block_cells=COARSE_GRID[1])
    for res in (auto, coarse):
        assert np.array_equal(res.bin_edge, ref.bin_edge)
        assert np.array_equal(res.el_deg, ref.el_deg) and np.array_equal(res.dist_m, ref.dist_m)
        assert np.array_equal(res.run_edges, ref.run_edges) and np.array_equal(res.run_lengths, ref.run_lengths)
    # the work compared point by point (groups test an edge once for several points)
    fine_pp = skymask(pts[:, 0], pts[:, 1], pz, es, 360, group_m=0.0)
    coarse_pp = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cell_m=COARSE_GRID[0], block_cells=COARSE_GRID[1],
                        group_m=0.0)
    assert np.array_equal(fine_pp.bin_edge, ref.bin_edge) and np.array_equal(coarse_pp.bin_edge, ref.bin_edge)
    assert fine_pp.stats["edges_tested"] < coarse_pp.stats["edges_tested"]


def test_mesh_edges_welds_and_culls_coplanar_diagonals() -> None:
    import trimesh

    box = trimesh.creation.box(extents=(10.0, 10.0, 20.0))
    box.apply_translation([20.0, 0.0, 10.0])
    # Unwelded copy: every face has its own three vertices.
    v = box.vertices[box.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    es = mesh_edges(v, f)
    assert not es.always.any()  # every edge found its two faces after welding
    # From a point at the ground, only the top edge of the facing wall can win.
    res = skymask(np.zeros(1), np.zeros(1), np.ones(1), es, 360)
    won = np.unique(res.bin_edge[res.bin_edge >= 0])
    assert len(won) == 1
    e = es.edges_m[won[0]]
    assert e[2] == e[5] == 20.0 and e[0] == e[3] == 15.0


def _scene():
    v, f, fps = gable_meshes(seed=4, n=12, extent_m=50.0)
    pts = outdoor_points(fps, 3, 12, 55.0)[:6]
    return v, f, pts


@pytest.mark.parametrize("engine", ["embree", "numpy"])
def test_raycast_reference_engines(engine: str) -> None:
    if engine == "embree":
        pytest.importorskip("embreex")
    v, f, pts = _scene()
    pz = np.full(len(pts), 1.5)
    es = mesh_edges(v, f)
    res = skymask(pts[:, 0], pts[:, 1], pz, es, 90)
    ref = raycast_reference(pts[:, 0], pts[:, 1], pz, v, f, 90, engine=engine)
    d = np.abs(ref - res.el_deg)
    assert d.mean() < 0.01 and d.max() < 0.05


def test_raycast_engines_agree() -> None:
    pytest.importorskip("embreex")
    v, f, pts = _scene()
    pz = np.full(len(pts), 1.5)
    a = raycast_reference(pts[:, 0], pts[:, 1], pz, v, f, 45, engine="embree")
    b = raycast_reference(pts[:, 0], pts[:, 1], pz, v, f, 45, engine="numpy")
    assert np.max(np.abs(a - b)) < 0.01


# --- real models ------------------------------------------------------------------------------------


def _real_check(model, n_tiles: int, n_pts: int, probe: bool) -> np.ndarray:
    from shadowmatch.worker.grid import (
        Footprints,
        ecef_to_tile,
        edges_to_ecef,
        edges_to_tile,
        model_to_ecef,
        plan_tiles,
        tile_points,
    )

    fps = Footprints(model)
    scheme, tiles = plan_tiles(model, 1.0, footprints=fps)
    edges = edges_to_ecef(model_edges(model), model.origin_lat_deg, model.origin_lon_deg)
    v, f = model_triangles(model)
    vx, vy, vz = model_to_ecef(v[:, 0], v[:, 1], v[:, 2], model.origin_lat_deg, model.origin_lon_deg)
    rng = np.random.default_rng(0)
    diffs = []
    # The tiles with the most buildings nearby (the interesting ones), plus random ones.
    pick = list(rng.choice(len(tiles), n_tiles, replace=False))
    for i in pick:
        t = tiles[i]
        tp = tile_points(model, scheme, t, footprints=fps)
        out = np.flatnonzero(tp.outdoor)
        o = rng.choice(out, min(n_pts, len(out)), replace=False)
        es = edges_to_tile(edges, scheme, t)
        res = skymask(tp.east_m[o], tp.north_m[o], tp.z_m[o], es, 360)
        vt = np.column_stack(ecef_to_tile(vx, vy, vz, scheme, t))
        ref = raycast_reference(
            tp.east_m[o], tp.north_m[o], tp.z_m[o], vt, f, 360,
            probe_el_deg=(res.el_deg - 1e-3) if probe else None,
        )
        diffs.append(np.abs(ref - res.el_deg).ravel())
    return np.concatenate(diffs)


@pytest.mark.slow
@pytest.mark.shared_data
def test_prism_kernel_vs_raycast_on_tst(shared_data) -> None:
    from shadowmatch.worker.loaders import load_model

    model = load_model(require(shared_data / "hk_tst/model/demo_HK_TST_fix.kml"))
    d = _real_check(model, 4, 30, probe=False)
    assert d.mean() <= 0.05
    assert np.percentile(d, 99.9) <= 0.5


@pytest.mark.slow
@pytest.mark.shared_data
def test_mesh_kernel_vs_raycast_on_zurich_lod2(shared_data) -> None:
    """LoD2 meshes are open in places (roof overhangs, canopies): a surface seen edge-on is thinner
    than any elevation scan step, so the reference also probes just below the kernel's answer (a hit
    proves geometry there; the scan still catches anything higher the kernel might have missed)."""
    from shadowmatch.worker.loaders import load_model

    model = load_model(require(shared_data / "cityjson/zurich_subset_lod2.json"))
    d = _real_check(model, 3, 20, probe=True)
    assert d.mean() <= 0.05
    assert np.percentile(d, 99.9) <= 0.5


@pytest.mark.shared_data
@pytest.mark.slow
def test_real_lod2_tile_every_shortcut_bit_identical(shared_data) -> None:  # type: ignore[no-untyped-def]
    """On a real dense LoD2 tile (Shinjuku, 75,000 candidate edges): the far field, the culls and the warm
    start give exactly the winners of visiting every edge."""
    pytest.importorskip("mapbox_vector_tile")
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints, edges_to_ecef, plan_tiles, tile_edges, tile_points
    from shadowmatch.worker.loaders import load_model
    from tests.conftest import require

    m = load_model(require(shared_data / "tokyo_plateau" / "shinjuku_lod2_mvt"))
    fps = Footprints(m)
    scheme, tiles = plan_tiles(m, 1.0, footprints=fps)
    t = tiles[len(tiles) // 2]
    tp = tile_points(m, scheme, t, footprints=fps)
    o = np.flatnonzero(tp.outdoor)[::12]
    px, py, pz = tp.east_m[o], tp.north_m[o], tp.z_m[o]
    es = tile_edges(edges_to_ecef(model_edges(m), m.origin_lat_deg, m.origin_lon_deg), scheme, t, px, py, pz)
    ref = skymask(px, py, pz, es, 360, cull=False, values=False)
    counts, lengths, edges = runs_from_bin_edges(ref.bin_edge)
    for kw in (dict(cull=True), dict(cull=True, far_field=False), dict(cull=True, near_m=40.0),
               dict(cull=True, far_groups=1), dict(cull=True, far_groups=3, near_m=40.0), dict(cull=True, group_m=0.0),
               dict(cull=True, group_m=6.0)):
        res = skymask(px, py, pz, es, 360, values=False, **kw)
        assert np.array_equal(res.bin_edge, ref.bin_edge), kw
        assert np.array_equal(res.run_counts, counts) and np.array_equal(res.run_edges, edges), kw
        assert np.array_equal(res.run_lengths, lengths), kw
    assert res.stats["far_cells_opened"] > 0


def test_point_groups_on_uneven_ground_give_the_winners_of_every_edge() -> None:
    """Groups whose points stand at different heights (terrain): the group's bounds start from its lowest point,
    and every point still gets exactly the winners of visiting every edge; groups cut the work."""
    es, pts = _clustered_scene(7)
    rng = np.random.default_rng(7)
    pz = 1.5 + rng.uniform(-3.0, 6.0, len(pts))
    ref = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cull=False)
    per_point = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cull=True, group_m=0.0)
    for side_m in (2.0, 5.0, 15.0):
        res = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cull=True, group_m=side_m, near_m=30.0)
        assert np.array_equal(res.bin_edge, ref.bin_edge), side_m
        assert np.array_equal(res.el_deg, ref.el_deg) and np.array_equal(res.dist_m, ref.dist_m), side_m
    grouped = skymask(pts[:, 0], pts[:, 1], pz, es, 360, cull=True, group_m=5.0)
    assert grouped.stats["far_cells_checked"] < per_point.stats["far_cells_checked"] / 2


@pytest.mark.parametrize(("n", "span"), [(0, 1), (1, 1), (1000, 40), (5000, 5000), (300, 10**7)])
def test_cell_sort_is_the_stable_argsort(n: int, span: int) -> None:
    """The culling grid's cell order (a counting sort, or a merge sort where the cell numbers span far more cells
    than there are edges) is numpy's stable argsort, ties in index order."""
    from shadowmatch.worker.kernel import cell_sort

    cid = np.random.default_rng(n + span).integers(0, span, n).astype(np.int64)
    np.testing.assert_array_equal(cell_sort(cid), np.argsort(cid, kind="stable"))


def test_cell_bounds_hold_every_edge_end() -> None:
    """Each cell's circle holds the ends of all its edges (never an ulp short), its top and box are theirs."""
    from shadowmatch.worker.kernel import cell_bounds

    rng = np.random.default_rng(7)
    e = rng.uniform(-500.0, 500.0, (3000, 6))
    order = rng.permutation(3000).astype(np.int64)
    start = np.array([0, 1, 17, 1000, 3000], dtype=np.int64)
    cx = rng.uniform(-500.0, 500.0, 4)
    cy = rng.uniform(-500.0, 500.0, 4)
    r, z, box = cell_bounds(e, order, start, cx, cy)
    for c in range(4):
        ee = e[order[start[c]:start[c + 1]]]
        ends = np.vstack([ee[:, [0, 1]], ee[:, [3, 4]]])
        assert np.all(np.hypot(ends[:, 0] - cx[c], ends[:, 1] - cy[c]) <= r[c])
        assert z[c] == max(ee[:, 2].max(), ee[:, 5].max())
        np.testing.assert_array_equal(box[c], [ends[:, 0].min(), ends[:, 1].min(), ends[:, 0].max(), ends[:, 1].max()])


def test_point_groups_are_squares_in_visiting_order_each_after_a_neighbour() -> None:
    """The kernel's point groups: every point once, each group within one square of the given side, its points
    in the visiting order, and consecutive groups side by side (row by row, alternately)."""
    from shadowmatch.worker.skymask import _point_groups

    n = 12
    yy, xx = np.mgrid[0:n, 0:n]
    px, py = xx.ravel().astype(float), yy.ravel().astype(float)
    visit = serpentine(np.ones(n * n, dtype=bool), n)
    order, start = _point_groups(px, py, visit, 3.0)
    assert np.array_equal(np.sort(order), np.arange(n * n)) and start[0] == 0 and start[-1] == n * n
    assert len(start) - 1 == 16
    rank = np.empty(n * n, dtype=np.int64)
    rank[visit] = np.arange(n * n)
    centres = []
    for a, b in itertools.pairwise(start):
        g = order[a:b]
        assert np.all(np.diff(rank[g]) > 0)
        assert np.ptp(px[g]) < 3 and np.ptp(py[g]) < 3
        centres.append((px[g].mean(), py[g].mean()))
    steps = np.hypot(*np.diff(np.array(centres), axis=0).T)
    assert np.allclose(steps, 3.0)  # each group next to the one before


def test_far_groups_partition_the_points_in_visiting_order() -> None:
    """The far field's point groups: every point once, each group a square of the points' box, its points in
    the visiting order; too few points (or one group per side) stay one group."""
    from shadowmatch.worker.skymask import _far_groups

    n = 30
    yy, xx = np.mgrid[0:n, 0:n]
    px, py = xx.ravel().astype(float), yy.ravel().astype(float)
    visit = serpentine(np.ones(n * n, dtype=bool), n)
    groups = _far_groups(px, py, visit, 3)
    assert len(groups) == 9
    assert np.array_equal(np.sort(np.concatenate(groups)), np.arange(n * n))
    rank = np.empty(n * n, dtype=np.int64)
    rank[visit] = np.arange(n * n)
    for g in groups:
        assert np.all(np.diff(rank[g]) > 0)  # visiting order kept
        assert np.ptp(px[g]) <= 10 and np.ptp(py[g]) <= 10  # one 10 m square
    assert len(_far_groups(px, py, visit, 1)) == 1
    assert len(_far_groups(px[:100], py[:100], np.arange(100), 4)) == 1  # 100 points: too few for 16 groups


def _old_ray_meets(p: np.ndarray, a: np.ndarray, b: np.ndarray, ux: np.ndarray, uy: np.ndarray) -> np.ndarray:
    """The former ray–segment test: the parameter s = (a × u) / (u × e) tested against [0, 1] (without the division)."""
    ax, ay = a[:, 0] - p[0], a[:, 1] - p[1]
    ex, ey = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    uxe = ux * ey - uy * ex
    cross = ax * ey - ay * ex
    sn = ax * uy - ay * ux
    return np.where(uxe > 0, (cross > 1e-9 * uxe) & (sn >= 0) & (sn <= uxe),
                    (cross < 1e-9 * uxe) & (sn <= 0) & (sn >= uxe))


def test_a_ray_through_a_shared_vertex_meets_one_of_its_edges() -> None:
    """A wall top bent at a vertex that lies on a bin's centre ray (to the last bit): the former test, with its
    parameter rounded differently for the two edges, missed both in about 2.5 % of such cases and let the ray see
    past the wall; the watertight test (each endpoint's side of the ray computed from the endpoint itself) meets
    exactly one, in the kernel and in the reference."""
    rng = np.random.default_rng(7)
    n = 20_000
    th = np.radians(bin_centers_deg(360))
    k = rng.integers(0, 360, n)
    ux, uy = np.sin(th[k]), np.cos(th[k])
    p = np.array([0.3, -0.7])
    r = rng.uniform(10.0, 80.0, n)
    v = np.stack([p[0] + r * ux, p[1] + r * uy], axis=1)
    side = np.stack([uy, -ux], axis=1)
    along = np.stack([ux, uy], axis=1)
    a = v + rng.uniform(1, 10, (n, 1)) * side + rng.uniform(-5, 5, (n, 1)) * along
    b = v - rng.uniform(1, 10, (n, 1)) * side + rng.uniform(-5, 5, (n, 1)) * along
    missed = np.flatnonzero(~_old_ray_meets(p, a, v, ux, uy) & ~_old_ray_meets(p, v, b, ux, uy))
    assert len(missed) > 100  # the case is real for vertices on a bin's ray
    for i in missed[:25]:
        z = 30.0
        edges = np.array([[a[i, 0], a[i, 1], z, v[i, 0], v[i, 1], z], [v[i, 0], v[i, 1], z, b[i, 0], b[i, 1], z]])
        es = EdgeSet(edges, np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2, dtype=bool))
        px, py, pz = np.array([p[0]]), np.array([p[1]]), np.array([1.5])
        res = skymask(px, py, pz, es, 360)
        be, el, _ = brute_force_bin_edges(px, py, pz, edges, 360)
        assert be[0, k[i]] in (0, 1) and res.bin_edge[0, k[i]] in (0, 1)
        assert abs(res.el_deg[0, k[i]] - math.degrees(math.atan(28.5 / r[i]))) < 1e-6
        _assert_same_winners(res, be, el, edges)
