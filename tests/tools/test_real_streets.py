"""Real streets: Doppler velocity, 3D-mapping-aided ranging, self-calibration and the smoother on the real
Tsim Sha Tsui drive (skips without ../shared/data), and self-calibration on simulated data."""

from __future__ import annotations

import math
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.calibration import Calibration, calibrate
from shadowmatch.core.match.matching import MatchConfig, match_epochs
from shadowmatch.core.match.street import StreetFrame
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.evaluation.simulation import SimParams, simulate
from tests.support.canyon import LAT0, LON0


def _truth_velocity(gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e, n, _ = geodetic_to_enu(gt[:, 2], gt[:, 3], 0.0 * gt[:, 2], gt[0, 2], gt[0, 3], 0.0)
    return np.gradient(e), np.gradient(n)


@pytest.mark.shared_data
def test_rinex_gives_corrected_pseudoranges_and_a_doppler_velocity(drive: dict) -> None:
    eps = [drive["epochs"][j] for j in drive["idx"]]
    ve, vn = _truth_velocity(drive["gt"])
    err = np.array([(e.velocity_enu_mps[0] - a, e.velocity_enu_mps[1] - b)
                    for e, a, b in zip(eps, ve, vn, strict=True) if e.velocity_enu_mps is not None])
    assert len(err) >= 110
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 1.2  # m/s per axis (measured: 0.78 / 0.68)
    ranged = [s for e in eps for s in e.satellites if s.pr_corrected_m is not None]
    assert len(ranged) > 10 * len(eps) and all(s.sat_ecef_m is not None and s.tracked for s in ranged)


@pytest.mark.slow
@pytest.mark.shared_data
def test_drive_beats_conventional_gnss(drive: dict, tst_archive: ArchiveReader) -> None:
    """The default batch (ranging + self-calibration + smoother) on the drive about the truth: the issue's
    targets, cross-street RMS ≤ 3.5 m, ≥ 90 % within 5 m across, horizontal RMS ≤ 0.4 × SPP's."""
    idx = drive["idx"]
    lo, hi = int(idx[0]) - 60, int(idx[-1]) + 61
    eps = drive["epochs"][lo:hi]
    fixes = match_epochs(eps, tst_archive, MatchConfig(motion="drive", height_offset_m=2.9))
    gt = drive["gt"]
    ve, vn = _truth_velocity(gt)
    moving = np.hypot(ve, vn) > 0.3
    mv = np.flatnonzero(moving)
    heading = np.degrees(np.arctan2(ve, vn))
    h, cr, h_spp = [], [], []
    for k, j in enumerate(idx):
        f = fixes[j - lo]
        assert f.ok and f.filter == "smoother"
        de, dn, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, gt[k, 2], gt[k, 3], 0.0)
        ax = float(heading[mv[np.argmin(np.abs(mv - k))]])
        h.append(math.hypot(float(de), float(dn)))
        cr.append(float(StreetFrame(ax).to_along_across(float(de), float(dn))[1]))
        se, sn, _ = geodetic_to_enu(f.init_lat_deg, f.init_lon_deg, 0.0, gt[k, 2], gt[k, 3], 0.0)
        h_spp.append(math.hypot(float(se), float(sn)))
    h_a, c_a = np.array(h), np.abs(np.array(cr))
    rms = lambda x: float(np.sqrt(np.mean(np.asarray(x) ** 2)))  # noqa: E731
    assert rms(c_a) <= 3.5, rms(c_a)
    assert np.mean(c_a <= 5.0) >= 0.90
    assert rms(h_a) <= 0.4 * rms(h_spp), (rms(h_a), rms(h_spp))


def test_self_calibration_learns_the_simulated_receiver(canyon: ArchiveReader) -> None:
    """On simulated static sites (LOS 42–50 dB-Hz, reflections 8–20 dB weaker, pseudoranges with 0.5 m
    LOS noise): the learnt P(LOS | C/N0) separates LOS from reflections, σ0 is near the truth, and the
    calibration round-trips through JSON."""
    from shadowmatch.core.geodesy import enu_to_geodetic

    sites = []
    for n in (-20.0, -8.0, 4.0, 16.0):
        for side in (-1, 1):
            lat, lon, _ = enu_to_geodetic(side * 8.5, n, 0.0, LAT0, LON0, 0.0)
            sites.append((float(lat), float(lon)))
    sim = simulate(canyon, [[s] * 10 for s in sites], datetime(2024, 5, 1, 2, 0, tzinfo=UTC), 30.0, seed=4,
                   params=SimParams(init_report="covariance"))
    cal = calibrate(sim.epochs, canyon, MatchConfig(motion="static", elevation_mask_deg=5.0))
    p = cal.cn0_model.p_los(np.array([30.0, 48.0]), np.array([40.0, 40.0]))
    assert p[1] > 0.7 and p[0] < 0.5, p
    assert 0.25 < cal.pr_sigma0_m < 1.0
    assert Calibration.model_validate_json(cal.model_dump_json()) == cal
    cfg = cal.apply(MatchConfig())
    assert cfg.ranging.pr_sigma0_m == cal.pr_sigma0_m and cfg.scoring.cn0_model == cal.cn0_model


def test_smoother_beats_single_epochs_on_a_simulated_walk(canyon: ArchiveReader) -> None:
    from shadowmatch.core.geodesy import enu_to_geodetic
    from shadowmatch.evaluation.simulation import walk_path

    def ll(e: float, n: float) -> tuple[float, float]:
        lat, lon, _ = enu_to_geodetic(e, n, 0.0, LAT0, LON0, 0.0)
        return float(lat), float(lon)

    tracks, heads = [], []
    for side, (n0, n1) in ((-1, (-25.0, 25.0)), (1, (25.0, -25.0))):
        pos, _ = walk_path([ll(side * 8.5, n0), ll(side * 8.5, n1)], 1.4, 1.0)
        tracks.append(pos)
        heads.append([0.0] * len(pos))
    sim = simulate(canyon, tracks, datetime(2024, 5, 1, 3, 0, tzinfo=UTC), 1.0, seed=5, headings_deg=heads,
                   params=SimParams(init_corr_time_s=10.0))
    groups: dict[int, list[int]] = defaultdict(list)
    for i, t in enumerate(sim.truth):
        groups[t.site].append(i)

    def cross_errors(cfg: MatchConfig) -> np.ndarray:
        out = np.full(len(sim.epochs), np.nan)
        for g in groups.values():
            for i, f in zip(g, match_epochs([sim.epochs[i] for i in g], canyon, cfg), strict=True):
                t = sim.truth[i]
                if f.ok:
                    out[i] = float(geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, t.lat_deg, t.lon_deg, 0.0)[0])
        return out

    single = cross_errors(MatchConfig(filter="none", calibrate="off"))
    smooth = cross_errors(MatchConfig(filter="smoother", calibrate="off"))
    rms = lambda x: float(np.sqrt(np.nanmean(x**2)))  # noqa: E731
    assert rms(smooth) < rms(single), (rms(smooth), rms(single))
    assert np.nanmean(np.abs(smooth) <= 2.0) >= np.nanmean(np.abs(single) <= 2.0)


def test_calibration_is_saved_by_fit_cn0_and_used_by_match(tmp_path: Path, canyon_path: Path, canyon: ArchiveReader) -> None:
    from shadowmatch.cli import main
    from shadowmatch.core.geodesy import enu_to_geodetic
    from shadowmatch.core.obs.obsio import write_jsonl

    sites = []
    for n in (-15.0, 0.0, 15.0):
        for side in (-1, 1):
            lat, lon, _ = enu_to_geodetic(side * 8.5, n, 0.0, LAT0, LON0, 0.0)
            sites.append((float(lat), float(lon)))
    sim = simulate(canyon, [[s] * 12 for s in sites], datetime(2024, 5, 1, 2, 0, tzinfo=UTC), 30.0, seed=9)
    obs = tmp_path / "sim.jsonl"
    write_jsonl(sim.epochs, obs)
    cal_path = tmp_path / "receiver.json"
    assert main(["fit-cn0", "--archive", str(canyon_path), str(obs), "-o", str(cal_path)]) == 0
    cal = Calibration.model_validate_json(cal_path.read_text())
    assert cal.provenance["n_epochs"] > 0
    out = tmp_path / "fixes.csv"
    assert main(["match", "--archive", str(canyon_path), str(obs), "--calibration", str(cal_path), "-o", str(out)]) == 0
    assert len(out.read_text().splitlines()) == len(sim.epochs) + 1
