"""Speed of matching: scoring 5,000 candidates × 40 satellites, a whole epoch (tiles in memory), and on
the real drive a batch of 1,000 epochs with the default smoother and one real-time filter epoch.

Targets: scoring ≤ 2 ms on one core; observations → fix ≤ 5 ms (visibility only); a batch of 1,000
epochs with the smoother ≤ 10 s on one core (self-calibration included); one real-time epoch ≤ 10 ms.
The first part runs on a generated box archive (no data needed); its baseline, measured in the same run,
is a plain per-candidate Python loop over the same arrays (sampled on 200 candidates and scaled). The
drive part (``../shared/data/hk_tst/drive_2019``, skipped without it) quotes single-epoch matching of the
same epochs, measured in the same run, as its baseline. CPU time, BLAS on one thread.
Run: ``python benchmarks/match_speed.py [--skip-drive]``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.core.match.candidates import SearchArea, gather_candidates
from shadowmatch.core.match.matching import MatchConfig, match_epoch, score_epoch
from shadowmatch.core.match.schemes import SCHEMES, DiscreteScheme
from shadowmatch.core.match.scoring import (
    observation_classes,
    score_from_masks,
    table_from_matrix,
)
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
from shadowmatch.core.tiles.archive import ArchiveReader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test fixtures' box archives
from tests.support.toyworld import build_box_archive, street_canyon

LAT0, LON0 = 22.3, 114.17


def _best_ms(fn, repeat: int = 200) -> float:
    for _ in range(10):
        fn()
    ts = []
    for _ in range(repeat):  # CPU time: the machines running benchmarks are shared
        t = time.process_time()
        fn()
        ts.append(time.process_time() - t)
    return float(np.median(ts) * 1e3)


def main() -> None:
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as d:
        boxes, _ = street_canyon(width_m=24.0, length_m=200.0, depth_m=30.0)
        path = build_box_archive(Path(d) / "speed.pmtiles", LAT0, LON0, boxes, extent_m=60.0, points_per_side=64)
        src = ArchiveReader(path)
        # candidates: grow the circle until there are at least 5,000, then take exactly 5,000
        radius = 40.0
        while True:
            cands = gather_candidates(src, LAT0, LON0, SearchArea.circle(radius))
            if len(cands) >= 5000:
                break
            radius += 5.0
        cands = cands.subset(np.arange(5000))
        n_sat = 40
        az = rng.uniform(0, 360, n_sat)
        el = rng.uniform(5, 85, n_sat)
        tracked = rng.random(n_sat) < 0.7
        cn0 = np.where(tracked, rng.uniform(25, 50, n_sat), np.nan)
        ss33 = SCHEMES["ss33"]
        assert isinstance(ss33, DiscreteScheme)
        m = ss33.array()
        table = table_from_matrix(m, observation_classes(tracked, cn0, 3, 40.0))

        def score() -> np.ndarray:
            a_red, a_full = cands.masks(az, el)
            return score_from_masks(table, a_red, a_full)

        t_score = _best_ms(score)
        # baseline: per-candidate Python loop on the same data (200 candidates, scaled to 5,000)
        sub = np.arange(200)
        full = [cands.skies[cands.tile_of[i]].full_el_deg[cands.rows[i]] for i in sub]
        red = [cands.skies[cands.tile_of[i]].reduced_el_deg[cands.rows[i]] for i in sub]
        bins = (az // 1.0).astype(int)

        def loop() -> None:
            for f, r in zip(full, red, strict=True):
                s = 0.0
                for k in range(n_sat):
                    code = (el[k] > r[bins[k]]) + (el[k] > f[bins[k]])
                    s += table[k, int(code)]

        t_loop = _best_ms(loop, repeat=5) * 5000 / 200
        # whole epoch: observations -> fix, about 5,000 candidates, tiles in memory (LRU warm)
        lat, lon, _ = enu_to_geodetic(3.0, 2.0, 0.0, LAT0, LON0, 0.0)
        sats = [
            SatelliteObs(constellation=Constellation.GPS if k < 32 else Constellation.GALILEO, prn=k % 32 + 1,
                         az_deg=float(az[k]), el_deg=float(el[k]), cn0_dbhz=None if not tracked[k] else float(cn0[k]),
                         tracked=bool(tracked[k]))
            for k in range(n_sat)
        ]
        epoch = Epoch(utc=datetime(2024, 5, 1, tzinfo=UTC), satellites=sats,
                      fix=InitialFix(lat_deg=float(lat), lon_deg=float(lon), accuracy_m=10.0))
        rows = []
        for scheme in ("ss33", "ss22", "prob", "gn", "ss33"):
            cfg = MatchConfig(scheme=scheme, radius_m=radius, elevation_mask_deg=0.0)
            n = len(score_epoch(epoch, src, cfg).cands)
            rows.append((scheme, n, _best_ms(lambda cfg=cfg: match_epoch(epoch, src, cfg), repeat=50)))
        print("\nmatch speed (median of repeats, one core)")
        print(f"{'what':44s} {'time [ms]':>10s} {'target':>8s}")
        print(f"{'score 5,000 candidates x 40 satellites':44s} {t_score:10.3f} {'<= 2':>8s}")
        print(f"{'  baseline: per-candidate Python loop':44s} {t_loop:10.1f} {'':>8s}  (x{t_loop / t_score:.0f} slower)")
        for scheme, n, t in rows:
            print(f"{'epoch obs -> fix, ' + scheme + f' ({n} candidates)':44s} {t:10.3f} {'<= 5':>8s}")
        src.close()
    if "--skip-drive" not in sys.argv:
        drive()


def drive() -> None:
    from shadowmatch.core.match.filters import GridFilter
    from shadowmatch.core.match.matching import match_epochs
    from shadowmatch.tools.datapaths import shared_data_dir

    d = shared_data_dir(Path(__file__).resolve().parents[1]) / "hk_tst"
    obs = d / "drive_2019" / "COM3_190428_124409.obs"
    kml = d / "model" / "demo_HK_TST_fix.kml"
    if not (obs.exists() and kml.exists()):
        print(f"\nreal drive: skipped ({obs} not found)")
        return
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.worker.build import build_archive
    from shadowmatch.worker.loaders import load_model

    cache = Path(os.environ.get("SHADOWMATCH_BENCH_CACHE", Path(tempfile.gettempdir()) / "shadowmatch-bench"))
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / "hk_tst.pmtiles"
    if not path.exists():
        build_archive(load_model(kml), path, progress=False)
    epochs = read_observations([obs], nav=[d / "drive_2019" / "hksc1180.19n", d / "drive_2019" / "hksc1180.19b"])
    batch = epochs[600:1600]  # the part of the drive inside the model
    base = {"motion": "drive", "height_offset_m": 2.9}

    def cpu(fn) -> float:
        with ArchiveReader(path) as src:  # a fresh source: tile decoding is part of the cost
            t = time.process_time()
            fn(src)
            return time.process_time() - t

    t_single = cpu(lambda src: match_epochs(batch, src, MatchConfig(**base, filter="none", calibrate="off")))
    t_smooth = cpu(lambda src: match_epochs(batch, src, MatchConfig(**base)))
    steps: list[float] = []

    def live(src: ArchiveReader) -> None:
        f = GridFilter(src, MatchConfig(**base, filter="grid"))
        for e in batch:
            t = time.process_time()
            f.step(e)
            steps.append(time.process_time() - t)

    cpu(live)
    print(f"\nreal drive, {len(batch)} epochs inside the TST model (CPU time, one core)")
    print(f"{'baseline: single-epoch matching of the batch':52s} {t_single:8.2f} s")
    print(f"{'default batch: self-calibration + smoother':52s} {t_smooth:8.2f} s  (target <= 10 s; "
          f"x{t_smooth / t_single:.2f} the baseline)")
    print(f"{'real-time grid filter, one epoch: median / p95':52s} {np.median(steps) * 1e3:8.2f} / "
          f"{np.percentile(steps, 95) * 1e3:.2f} ms  (target <= 10 ms)")


if __name__ == "__main__":
    main()
