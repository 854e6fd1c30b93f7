"""Bounded run merging (worker/runmerge.py): the decoded boundary stays within the stated bound of the exact one,
open sky stays open sky, the runs never increase; on generated scenes and on a real Shinjuku tile."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.tiles.edges import OPEN_SKY, brute_force_bin_edges, runs_from_bin_edges
from shadowmatch.core.tiles.tileformat import TileBoundaries, decode_tile, encode_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme
from shadowmatch.worker.build import BuildParams, merge_tile_runs
from shadowmatch.worker.runmerge import DEFAULT_DIST_REL, DEFAULT_TOL_EL_DEG, merge_runs
from tests.conftest import shared_data_dir

FORMAT_BOUND_DEG = 0.25
"""docs/tile-format.md §5: the elevation error of every bin, merged or not (edges at least 0.3 m away)."""
DECODER_DEG = 1e-4
"""The decoder's float32 evaluation and arctangent (≤ 3e-5° stated; a margin for float32 near 90°)."""


def _digitised_scene(seed: int) -> np.ndarray:
    """Buildings as real footprints are digitised: rings of short, nearly collinear segments with cm-level
    jitter (x1, y1, z1, x2, y2, z2), all at least 25 m from the origin (the test tile's points)."""
    rng = np.random.default_rng(seed)
    edges = []
    while len(edges) == 0 or rng.uniform() < 0.85:
        cx, cy = rng.uniform(-110, 110, 2)
        w, d = rng.uniform(6, 30, 2)
        if abs(cx) < w + 25 and abs(cy) < d + 25:
            continue
        h = rng.uniform(6, 120)
        corners = np.array([[cx - w, cy - d], [cx + w, cy - d], [cx + w, cy + d], [cx - w, cy + d]])
        pts = []
        for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
            for t in np.concatenate(([0.0], np.sort(rng.uniform(0, 1, int(rng.integers(1, 12)))))):
                pts.append(a + t * (b - a) + rng.normal(0, 0.01, 2))
        pa = np.array(pts)
        hz = h + rng.normal(0, 0.05, len(pa))
        for i in range(len(pa)):
            j = (i + 1) % len(pa)
            edges.append([pa[i, 0], pa[i, 1], hz[i], pa[j, 0], pa[j, 1], hz[j]])
    return np.array(edges)


def _exact_values(tb: TileBoundaries, px: np.ndarray, py: np.ndarray, pz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact boundary (float64, unquantised edges, the kernel's points) from exact runs: elevation [deg] and
    distance [m] per point and bin (the winning edge's segment at the bin centre, which is its line there)."""
    from shadowmatch.core.tiles.edges import runs_values

    return runs_values(px, py, pz, tb.edges_m, tb.run_counts, tb.run_lengths, tb.run_edges, tb.n_az)


def _check(tb_exact: TileBoundaries, tb_merged: TileBoundaries, px: np.ndarray, py: np.ndarray, pz: np.ndarray,
           tol_el_deg: float, dist_rel: float) -> tuple[float, float]:
    """The stated bounds, on the decoded merged tile (quantised coordinates, float32, the decoder's arctangent),
    against the exact boundary. Returns the largest elevation [deg] and relative distance errors."""
    tb_merged.validate()
    assert np.all(tb_merged.run_counts <= tb_exact.run_counts)  # the runs never increase
    # merged runs are unions of whole exact runs: their starts (as flat bin numbers) are exact runs' starts
    starts_exact = np.cumsum(tb_exact.run_lengths) - tb_exact.run_lengths
    starts_merged = np.cumsum(tb_merged.run_lengths) - tb_merged.run_lengths
    assert np.all(np.isin(starts_merged, starts_exact))
    el_exact, dist_exact = _exact_values(tb_exact, px, py, pz)
    merged = decode_tile(encode_tile(tb_merged, level=1))
    assert np.allclose(merged.east_m, px) and np.allclose(merged.north_m, py)
    el = merged.el_deg.astype(np.float64)
    dist = merged.dist_m.astype(np.float64)
    err = np.abs(el - el_exact)
    assert err.max() <= FORMAT_BOUND_DEG  # docs/tile-format.md §5, merged or not
    be_exact = np.repeat(tb_exact.run_edges, tb_exact.run_lengths).reshape(el.shape)
    be_merged = np.repeat(tb_merged.run_edges, tb_merged.run_lengths).reshape(el.shape)
    changed = be_exact != be_merged
    if changed.any():  # the bins that changed edge: the tolerance plus the decoder's own error
        assert err[changed].max() <= tol_el_deg + DECODER_DEG
    assert np.array_equal(be_exact == OPEN_SKY, be_merged == OPEN_SKY)  # open sky stays open sky, and only it
    fin = np.isfinite(dist_exact)
    assert np.array_equal(fin, np.isfinite(dist))
    rel = np.abs(dist[fin] - dist_exact[fin]) / dist_exact[fin]
    assert rel.max(initial=0.0) <= dist_rel + 1e-5
    return float(err.max()), float(rel.max(initial=0.0))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("tol_el_deg", "dist_rel"), [(DEFAULT_TOL_EL_DEG, DEFAULT_DIST_REL), (0.05, 0.005)])
def test_merged_boundary_within_bound_on_generated_scenes(seed: int, tol_el_deg: float, dist_rel: float) -> None:
    tile, scheme = TileId(20, 0, 0), TileScheme(20, 8)
    _, _, east, north = scheme.point_positions(tile)  # the points where the decoder puts them
    edges = _digitised_scene(seed)
    edges[:, [0, 3]] += east.mean()
    edges[:, [1, 4]] += north.mean()
    px, py = east, north
    ground = np.random.default_rng(seed).uniform(-0.5, 0.5, len(px)).round(3)  # on the quantum, as decoded
    pz = ground + 1.5
    be, _, _ = brute_force_bin_edges(px, py, pz, edges, 360)
    exact = TileBoundaries.from_bin_edges(tile, 8, 1.5, np.ones(64, dtype=bool), ground, edges, be)
    mc, ml, me = merge_runs(px, py, pz, edges, exact.run_counts, exact.run_lengths, exact.run_edges, 360,
                            tol_el_deg=tol_el_deg, dist_rel=dist_rel)
    merged = replace(exact, run_counts=mc, run_lengths=ml, run_edges=me)
    _check(exact, merged, px, py, pz, tol_el_deg, dist_rel)
    assert mc.sum() < exact.run_counts.sum()  # digitised walls: the runs do fall
    assert len(np.unique(me[me >= 0])) <= len(np.unique(exact.run_edges[exact.run_edges >= 0]))


def test_far_end_ties_keep_the_runs_and_leave_more_run_ends_to_format_2s_prediction() -> None:
    """``far_end_ties`` (format 2 builds) only breaks ties between candidates of equal reach: the same run lengths,
    within the same bounds, and more of the merged runs' ends where format 2 predicts them."""
    from shadowmatch.core.tiles import runpredict

    tile, scheme = TileId(20, 0, 0), TileScheme(20, 8)
    _, _, east, north = scheme.point_positions(tile)
    predicted = {False: 0, True: 0}
    for seed in range(6):
        edges = _digitised_scene(seed)
        edges[:, [0, 3]] += east.mean()
        edges[:, [1, 4]] += north.mean()
        ground = np.random.default_rng(seed).uniform(-0.5, 0.5, len(east)).round(3)
        be, _, _ = brute_force_bin_edges(east, north, ground + 1.5, edges, 360)
        exact = TileBoundaries.from_bin_edges(tile, 8, 1.5, np.ones(64, dtype=bool), ground, edges, be)
        runs = {}
        for ties in (False, True):
            mc, ml, me = merge_runs(east, north, ground + 1.5, edges, exact.run_counts, exact.run_lengths,
                                    exact.run_edges, 360, far_end_ties=ties)
            merged = replace(exact, run_counts=mc, run_lengths=ml, run_edges=me)
            _check(exact, merged, east, north, ground + 1.5, DEFAULT_TOL_EL_DEG, DEFAULT_DIST_REL)
            res = runpredict.residuals(*runpredict.tile_inputs(merged), mc, ml, me, 360)
            predicted[ties] += int((res == 0).sum())
            runs[ties] = (mc, ml)
        np.testing.assert_array_equal(runs[True][0], runs[False][0])
        np.testing.assert_array_equal(runs[True][1], runs[False][1])
    assert predicted[True] > predicted[False]


@pytest.mark.parametrize("seed", range(4))
def test_snapped_run_ends_are_where_format_2_predicts_within_the_bound(seed: int) -> None:
    """``snap_runs`` moves run ends to format 2's predictions where the bins between stay within the tolerance.
    The exact runs of a digitised scene are all predicted; every other run end moved by one bin is moved back,
    except next to open sky (which stays as it is); counts and edges stay, and the bins the snap moved decode within
    the tolerance of the exact boundary."""
    from shadowmatch.core.tiles import runpredict
    from shadowmatch.worker.runmerge import snap_runs

    tile, scheme = TileId(20, 0, 0), TileScheme(20, 8)
    _, _, east, north = scheme.point_positions(tile)
    edges = _digitised_scene(seed)
    edges[:, [0, 3]] += east.mean()
    edges[:, [1, 4]] += north.mean()
    ground = np.random.default_rng(seed).uniform(-0.5, 0.5, len(east)).round(3)
    pz = ground + 1.5
    be, _, _ = brute_force_bin_edges(east, north, pz, edges, 360)
    exact = TileBoundaries.from_bin_edges(tile, 8, 1.5, np.ones(64, dtype=bool), ground, edges, be)
    c, ids = exact.run_counts, exact.run_edges
    res0 = runpredict.residuals(*runpredict.tile_inputs(exact), c, exact.run_lengths, ids, 360)
    assert np.all(res0 == 0)
    lengths = exact.run_lengths.copy()
    first = np.cumsum(c) - c
    moved_by_hand, next_to_sky = [], []
    for p in range(len(c)):
        for i in range(first[p], first[p] + c[p] - 1, 2):  # every other end: the shifts do not meet
            if lengths[i] >= 2 and lengths[i + 1] >= 2:
                lengths[i] -= 1
                lengths[i + 1] += 1
                (next_to_sky if min(ids[i], ids[i + 1]) < 0 else moved_by_hand).append(i)
    assert len(moved_by_hand) > 10 and next_to_sky
    off = replace(exact, run_lengths=lengths)
    res = runpredict.residuals(*runpredict.tile_inputs(off), c, lengths, ids, 360)
    sl, moved = snap_runs(east, north, pz, edges, c, exact.run_lengths, ids, c, lengths, ids, res, 360)
    snapped = replace(off, run_lengths=sl)
    snapped.validate()
    assert 0.9 * len(moved_by_hand) <= moved <= len(moved_by_hand)
    res2 = runpredict.residuals(*runpredict.tile_inputs(snapped), c, sl, ids, 360)
    assert int((res2 == 0).sum()) == int((res == 0).sum()) + moved
    keep = np.ones(len(ids), dtype=bool)
    keep[np.cumsum(c) - 1] = False
    run_of_res = np.flatnonzero(keep)  # the run each residual belongs to
    assert np.all(res2[np.isin(run_of_res, next_to_sky)] != 0)  # open sky's ends stay
    el_exact, _ = _exact_values(exact, east, north, pz)
    d = decode_tile(encode_tile(snapped, level=1, version=2))
    np.testing.assert_array_equal(d.boundaries.run_lengths, sl)
    shape = d.el_deg.shape
    by_snap = np.repeat(ids, sl).reshape(shape) != np.repeat(ids, lengths).reshape(shape)
    assert by_snap.sum() >= moved
    assert np.abs(d.el_deg - el_exact)[by_snap].max() <= DEFAULT_TOL_EL_DEG + DECODER_DEG
    with pytest.raises(InputError, match="residuals for"):
        snap_runs(east, north, pz, edges, c, exact.run_lengths, ids, c, lengths, ids, res[:-1], 360)


def test_zero_tolerance_is_the_exact_runs_and_bad_tolerances_are_refused() -> None:
    edges = _digitised_scene(0)
    px, py, pz = np.linspace(-20, 20, 10), np.linspace(20, -20, 10), np.full(10, 1.5)
    be, _, _ = brute_force_bin_edges(px, py, pz, edges, 360)
    c, ln, ids = runs_from_bin_edges(be)
    got = merge_runs(px, py, pz, edges, c, ln, ids, 360, tol_el_deg=0.0)
    assert all(np.array_equal(a, b) for a, b in zip(got, (c, ln, ids), strict=True))
    for bad in (-0.1, float("nan"), 45.0):
        with pytest.raises(InputError, match="run tolerance"):
            merge_runs(px, py, pz, edges, c, ln, ids, 360, tol_el_deg=bad)
    with pytest.raises(InputError, match="distance tolerance"):
        merge_runs(px, py, pz, edges, c, ln, ids, 360, dist_rel=1.5)
    for bad in (0.3, -1.0, float("inf")):
        with pytest.raises(InputError, match="run tolerance"):
            BuildParams(run_tolerance_deg=bad).check()
    with pytest.raises(InputError, match="distance tolerance"):
        BuildParams(run_dist_rel=0.9).check()


def _shinjuku_tile(tmp_path: Path) -> tuple | None:
    """One Shinjuku tile computed as the build computes it (the model: the centre one of the nine PLATEAU MVT
    tiles, linked into a temporary z/x/y tree; never copied into the project); a quarter of its outdoor points."""
    src = shared_data_dir() / "tokyo_plateau" / "shinjuku_lod2_mvt"
    if not src.is_dir():
        return None
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints, edges_to_ecef, plan_tiles, tile_edges, tile_points
    from shadowmatch.worker.loaders import load_model
    from shadowmatch.worker.skymask import skymask

    one = sorted(src.glob("16/*/*.pbf"))[4]
    link = tmp_path / "mvt" / "16" / one.parent.name / one.name
    link.parent.mkdir(parents=True)
    link.symlink_to(one)
    model = load_model(tmp_path / "mvt")
    fps = Footprints(model)
    scheme, tiles = plan_tiles(model, 1.0, footprints=fps)
    ecef = edges_to_ecef(model_edges(model), model.origin_lat_deg, model.origin_lon_deg)
    t = tiles[len(tiles) // 2]
    tp = tile_points(model, scheme, t, footprints=fps)
    o = np.zeros_like(tp.outdoor)
    o[np.flatnonzero(tp.outdoor)[::4]] = True
    px, py, pz = tp.east_m[o], tp.north_m[o], tp.z_m[o]
    es = tile_edges(ecef, scheme, t, px, py, pz)
    res = skymask(px, py, pz, es, 360, values=False, bins=False, tile_cull=False)
    return t, scheme, o, tp.ground_h_m[o], px, py, pz, es.edges_m, res


def shinjuku_exact_tile(tmp_path: Path) -> tuple | None:
    """:func:`_shinjuku_tile` as (exact TileBoundaries, px, py, pz, ground, edges_m, kernel result); None without
    the data."""
    got = _shinjuku_tile(tmp_path)
    if got is None:
        return None
    t, scheme, o, ground, px, py, pz, edges_m, res = got
    exact = TileBoundaries(t, scheme.points_per_side, 360, 1.5, o, ground, edges_m, res.run_counts, res.run_lengths,
                           res.run_edges)
    return exact, px, py, pz, ground, edges_m, res


def test_merged_boundary_within_bound_on_a_real_shinjuku_tile(tmp_path: Path) -> None:
    got = shinjuku_exact_tile(tmp_path)
    if got is None:
        pytest.skip("the Shinjuku PLATEAU tiles are not in the shared data (set SHADOWMATCH_DATA)")
    exact, px, py, pz, ground, edges_m, res = got
    counts, lengths, ids = merge_tile_runs(px, py, pz, ground, edges_m, res.run_counts, res.run_lengths,
                                           res.run_edges, BuildParams(run_tolerance_deg=DEFAULT_TOL_EL_DEG, tile_format=1))
    merged = replace(exact, run_counts=counts, run_lengths=lengths, run_edges=ids)
    _check(exact, merged, px, py, pz, DEFAULT_TOL_EL_DEG, DEFAULT_DIST_REL)
    assert counts.sum() < 0.9 * res.run_counts.sum()  # real LoD2: at least a tenth fewer runs
    assert len(encode_tile(merged, level=9)) < len(encode_tile(exact, level=9))


def test_a_format_2_builds_runs_on_a_real_shinjuku_tile_stay_within_the_bound(tmp_path: Path) -> None:
    """As a format 2 build writes a real LoD2 tile (ties to the far end, repairs, ends snapped to the prediction):
    every bin within the format's bound of the exact boundary, those on another edge than their exact one within
    the tolerance, open sky unchanged; more run ends predicted and fewer bytes than format 2 of format 1's runs."""
    from shadowmatch.core.tiles import runpredict
    from shadowmatch.worker.build import snap_tile_runs, tile_runs

    got = shinjuku_exact_tile(tmp_path)
    if got is None:
        pytest.skip("the Shinjuku PLATEAU tiles are not in the shared data (set SHADOWMATCH_DATA)")
    exact, px, py, pz, ground, edges_m, res = got
    written = {}
    for fmt in (1, 2):
        params = BuildParams(tile_format=fmt, run_tolerance_deg=DEFAULT_TOL_EL_DEG)  # merged, as --run-tolerance-deg 0.2
        c, ln, e, em, _ = tile_runs(px, py, pz, ground, edges_m, res.run_counts, res.run_lengths, res.run_edges, params)
        tb = replace(exact, run_counts=c, run_lengths=ln, run_edges=e, edges_m=em)
        written[fmt] = snap_tile_runs(tb, px, py, pz, res.run_counts, res.run_lengths, res.run_edges, params)
    w2 = written[2]
    w2.validate()
    el_exact, dist_exact = _exact_values(exact, px, py, pz)
    d = decode_tile(encode_tile(w2, level=9, version=2))
    err = np.abs(d.el_deg - el_exact)
    assert err.max() <= FORMAT_BOUND_DEG
    be_exact = np.repeat(exact.run_edges, exact.run_lengths).reshape(err.shape)
    be_w = np.repeat(w2.run_edges, w2.run_lengths).reshape(err.shape)
    assert err[be_exact != be_w].max() <= DEFAULT_TOL_EL_DEG + DECODER_DEG
    assert np.array_equal(be_exact == OPEN_SKY, be_w == OPEN_SKY)
    assert np.array_equal(np.isfinite(dist_exact), np.isfinite(d.dist_m))

    def predicted(tb: TileBoundaries) -> int:
        r = runpredict.residuals(*runpredict.tile_inputs(tb), tb.run_counts, tb.run_lengths, tb.run_edges, tb.n_az)
        return int((r == 0).sum())

    assert predicted(w2) > predicted(written[1])
    assert len(encode_tile(w2, level=9, version=2)) < len(encode_tile(written[1], level=9, version=2))


@pytest.mark.parametrize(("flags", "tol", "fmt"), [([], 0.0, 2), (["--tile-format", "1"], DEFAULT_TOL_EL_DEG, 1),
                                                   (["--exact-runs", "--tile-format", "1"], 0.0, 1),
                                                   (["--run-tolerance-deg", "0.1"], 0.1, 2)])
def test_cli_run_tolerance_is_recorded_in_the_metadata(tmp_path: Path, flags: list[str], tol: float, fmt: int) -> None:
    """The default build is format 2 with the exact runs; format 1 merges by default; either takes a tolerance."""
    from shadowmatch.cli import main
    from shadowmatch.core.tiles.archive import ArchiveReader

    out = tmp_path / "syn.pmtiles"
    assert main(["build", "--synthetic", "--bbox", "114.1698,22.2998,114.1702,22.3002", "-o", str(out),
                 "--workers", "1", "--no-progress", "--json", *flags]) == 0
    with ArchiveReader(out) as ar:
        assert ar.metadata["build_params"]["run_tolerance_deg"] == tol
        assert ar.metadata["build_params"]["tile_format"] == fmt and ar.metadata["format_version"] == fmt
        assert ar.metadata["build_params"]["run_dist_rel"] == DEFAULT_DIST_REL
        assert ar.metadata["quantisation"]["elevation_error_max_deg"] == 0.25  # the bound holds either way


def test_cli_refuses_a_tolerance_beyond_the_format_bound(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from shadowmatch.cli import main

    rc = main(["build", "--synthetic", "-o", str(tmp_path / "x.pmtiles"), "--run-tolerance-deg", "0.5"])
    assert rc != 0
    assert "run tolerance must be in [0, 0.2]" in capsys.readouterr().err
