"""Phones' raw measurements: accuracy against Google's derived values and the RINEX path, and speed.

Run: ``python benchmarks/android.py [--hk]``. Data from ``$SHADOWMATCH_DATA`` (default ``../shared/data``
beside the repo). Prints Markdown tables:

1. Pixel 4 (2020-05-14, GSDC 2021) with ``brdc1350.20n``: our satellite positions, clocks, ionosphere and
   troposphere against Google's ``Pixel4_derived.csv``, per term (RMS, max);
2. SPP from ``rawPrM`` with our corrections against the same WLS on Google's fully corrected
   pseudoranges, horizontal error against ``Pixel4_ground_truth.csv``, per epoch;
3. Pixel 4XL (Sunnyvale, 2021-01-05): the same WLS on Google's corrections, consistency (residuals, HDOP);
4. per-signal pseudorange noise of the HK u-blox drive (RINEX) and of the Pixel 4 (raw);
5. speed: the HK drive's 1,760 epochs built from raw-measurement JSON (``raw_epochs_to_epochs``) as a ratio
   of the same epochs built from the RINEX table, measured in the same run (the machine is shared and noisy);
6. with ``--hk``: the drive through a real server's ``/v1/match`` as raw JSON against ``shadowmatch match`` on
   the RINEX file (builds the TST archive: about a minute).
"""

from __future__ import annotations

import csv
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shadowmatch.core.geodesy import az_el_deg, geodetic_to_ecef
from shadowmatch.core.gnss.corrections import klobuchar_m, tropo_saastamoinen_m
from shadowmatch.core.gnss.navdata import read_nav
from shadowmatch.core.gnss.orbits import CLIGHT_MPS
from shadowmatch.core.gnss.signalnoise import signal_noise
from shadowmatch.core.gnss.spp import prepare_rows
from shadowmatch.core.obs.android import read_android
from shadowmatch.core.obs.observations import ReadStats
from shadowmatch.tools.datapaths import shared_data_dir

DATA = shared_data_dir(Path(__file__).resolve().parents[1])
GSDC = DATA / "android" / "google_decimeter_2021"
BRDC = DATA / "rinex" / "nav" / "brdc1350.20n"
DRIVE = DATA / "hk_tst" / "drive_2019"


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def pixel4_terms() -> None:
    from tests.core.test_rawgnss import _derived_table

    derived = list(csv.DictReader((GSDC / "Pixel4_derived.csv").open()))
    gt = {int(r["millisSinceGpsEpoch"]): r for r in csv.DictReader((GSDC / "Pixel4_ground_truth.csv").open())}
    nav = read_nav(BRDC)
    obs, eps = _derived_table(derived)
    rows = prepare_rows(obs, nav)
    v = np.flatnonzero(rows.valid)
    g = [derived[i] for i in v]
    pos = np.array([[float(r[c]) for c in ("xSatPosM", "ySatPosM", "zSatPosM")] for r in g])
    clk = CLIGHT_MPS * rows.dts_s[v] - (obs.pr_m[v] - rows.pr_m[v])
    io, tr = [], []
    for i in v:
        r = gt[eps[obs.epoch[i]] - 1000]
        lat, lon, h = float(r["latDeg"]), float(r["lngDeg"]), float(r["heightAboveWgs84EllipsoidM"])
        x = np.array(geodetic_to_ecef(lat, lon, h))
        az, el = az_el_deg(x[None, :], rows.sat_ecef_m[i][None, :])
        io.append(float(klobuchar_m(nav.ion_gps, float(obs.t_gps_s[obs.epoch[i]]), lat, lon, az, el)[0])
                  * (1575.42e6 / rows.freq_hz[i]) ** 2)
        tr.append(float(tropo_saastamoinen_m(lat, h, el)[0]))
    terms = {
        "satellite position (3D)": np.linalg.norm(rows.sat_ecef_m[v] - pos, axis=1),
        "satellite clock + group delay": clk - np.array([float(r["satClkBiasM"]) for r in g]),
        "ionosphere (Klobuchar)": np.array(io) - np.array([float(r["ionoDelayM"]) for r in g]),
        "troposphere (Saastamoinen vs EGNOS)": np.array(tr) - np.array([float(r["tropoDelayM"]) for r in g]),
    }
    print(f"\n### Pixel 4, {len(eps)} epochs, {v.size} GPS L1/L5 signals: ours − Google's (target ≤ 1 m RMS)\n")
    print("| term | RMS [m] | max [m] |\n|---|---|---|")
    for k, d in terms.items():
        print(f"| {k} | {rms(d):.4f} | {np.abs(d).max():.4f} |")


def pixel4_spp() -> None:
    from tests.core.test_rawgnss import _wls_horizontal_errors

    derived = list(csv.DictReader((GSDC / "Pixel4_derived.csv").open()))
    gt = {int(r["millisSinceGpsEpoch"]): r for r in csv.DictReader((GSDC / "Pixel4_ground_truth.csv").open())}
    ours, google = _wls_horizontal_errors(derived, read_nav(BRDC), gt)
    print("\n### Pixel 4 SPP, horizontal error against the truth [m] (same WLS, same satellites)\n")
    print("| epoch | rawPrM + our corrections | Google's corrected pseudoranges |\n|---|---|---|")
    for k, (a, b) in enumerate(zip(ours, google, strict=True)):
        print(f"| {k} | {a:.2f} | {b:.2f} |")
    print(f"| mean | {np.mean(ours):.2f} | {np.mean(google):.2f} |")
    print(f"\nratio ours / Google's: {np.mean(ours) / np.mean(google):.3f} (target ≤ 1.2)")


def pixel4xl() -> None:
    from tests.core.test_rawgnss import _xl_stats

    s = _xl_stats(list(csv.DictReader((GSDC / "Pixel4XL_derived.csv").open())))
    print("\n### Pixel 4XL (Sunnyvale, no truth): WLS on Google's corrected pseudoranges\n")
    print("| epochs | solved | median HDOP | median residual RMS [m] | χ² consistent |\n|---|---|---|---|---|")
    print(f"| {s['n_epochs']} | {s['solved']} | {s['hdop_median']:.2f} | {s['resid_rms_median_m']:.2f} | "
          f"{100 * s['consistent_frac']:.1f} % |")


def noise_tables() -> None:
    print("\n### Pseudorange noise per signal (SPP residuals; σ0: zenith, strong signal)\n")
    print("| receiver | signal | n | σ0 [m] | 68 % of |residual| [m] | median C/N0 [dB-Hz] |\n|---|---|---|---|---|---|")
    sets = []
    if (DRIVE / "COM3_190428_124409.obs").exists():
        from shadowmatch.core.obs.obsio import read_observations

        sets.append(("u-blox, HK drive", read_observations([DRIVE / "COM3_190428_124409.obs"],
                                                           nav=[DRIVE / "hksc1180.19n", DRIVE / "hksc1180.19b"])))
    if BRDC.exists():
        sets.append(("Pixel 4 (one epoch)", read_android(GSDC / "Pixel4_GnssLog.txt", nav=read_nav(BRDC))))
    for name, eps in sets:
        rep = signal_noise(eps)
        if not rep:
            print(f"| {name} | (fewer than 10 residuals per signal) | | | | |")
        for k, v in rep.items():
            print(f"| {name} | {k} | {v.n} | {v.sigma0_m:.2f} | {v.p68_m:.2f} | {v.cn0_median_dbhz:.0f} |")


def speed() -> None:
    from tests.support.rawfixture import table_to_raw_epochs

    from shadowmatch.core.gnss.gnssepochs import epochs_from_tables
    from shadowmatch.core.gnss.rinexobs import read_obs
    from shadowmatch.core.obs.rawgnss import RawEpoch, raw_epochs_to_epochs

    obs = read_obs(DRIVE / "COM3_190428_124409.obs")
    nav = read_nav([DRIVE / "hksc1180.19n", DRIVE / "hksc1180.19b"])
    text = [e.model_dump_json(exclude_none=True) for e in table_to_raw_epochs(obs)]
    best = {"rinex": math.inf, "raw": math.inf, "raw+json": math.inf}
    for _ in range(3):
        t0 = time.perf_counter()
        epochs_from_tables(obs, nav, ReadStats())
        best["rinex"] = min(best["rinex"], time.perf_counter() - t0)
        t0 = time.perf_counter()
        raw = [RawEpoch.model_validate_json(t) for t in text]
        t1 = time.perf_counter()
        raw_epochs_to_epochs(raw, nav)
        t2 = time.perf_counter()
        best["raw+json"] = min(best["raw+json"], t2 - t0)
        best["raw"] = min(best["raw"], t2 - t1)
    n = obs.n_epochs
    print(f"\n### Speed: the HK drive's {n} epochs (best of 3, this run)\n")
    print("| path | epochs/s | × the RINEX table's time |\n|---|---|---|")
    for k, v in best.items():
        print(f"| {k} | {n / v:.0f} | {v / best['rinex']:.2f} |")


def hk_api() -> None:
    from tests.tools.test_android_raw import (
        test_hk_drive_through_the_api_as_raw_json_matches_the_cli_rinex_path,
    )

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        test_hk_drive_through_the_api_as_raw_json_matches_the_cli_rinex_path(Path(d))
        print(f"\n### HK drive through /v1/match as raw JSON: same fixes as the CLI's RINEX path "
              f"(within 0.1 m, checked) in {time.perf_counter() - t0:.0f} s")


def main() -> int:
    if not GSDC.is_dir() or not BRDC.exists():
        print(f"skip: {GSDC} or {BRDC} absent")
        return 0
    pixel4_terms()
    pixel4_spp()
    pixel4xl()
    noise_tables()
    if (DRIVE / "COM3_190428_124409.obs").exists():
        speed()
        if "--hk" in sys.argv:
            hk_api()
    else:
        print(f"skip the HK drive: {DRIVE} absent")

    return 0


if __name__ == "__main__":
    sys.exit(main())
