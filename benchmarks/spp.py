"""GNSS inputs benchmark: satellite positions vs RTKLIB, SPP accuracy vs RTKLIB, NMEA and SPP speed.

Run: ``python benchmarks/spp.py``. Data from ``$SHADOWMATCH_DATA`` (default ``../shared/data`` beside the repo); each
section is skipped with a message when its files are absent (and the RTKLIB columns when pyrtklib is not
installed). Prints Markdown tables.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from shadowmatch.core.obs.observations import SECONDS_PER_WEEK
from shadowmatch.tools.datapaths import shared_data_dir

DATA = shared_data_dir(Path(__file__).resolve().parents[1])

TST = DATA / "hk_tst" / "static_2020"
TOKYO = DATA / "tokyo_marunouchi" / "kinematic"
F9K = DATA / "nmea" / "MTV.Local1.ublox-F9K.20200206-181434.nmea"


def datasets() -> list[tuple[str, Path, list[Path], str]]:
    out = []
    if (TST / "2020_06_03_TST_03.obs").exists():
        navs = sorted(p for p in TST.glob("hksc155*.20?") if p.suffix[-1] in "nglb")
        out.append(("TST static (HK)", TST / "2020_06_03_TST_03.obs", navs, "tst"))
    else:
        print(f"skip TST: {TST} absent")
    if (TOKYO / "rover.obs").exists():
        out.append(("Tokyo kinematic", TOKYO / "rover.obs", [TOKYO / "rover.nav"], "tokyo"))
    else:
        print(f"skip Tokyo: {TOKYO} absent")
    return out


def truth_for(kind: str, t_gps_s: np.ndarray) -> np.ndarray:
    """(n, 3) lat_deg, lon_deg, h_m of the truth at each epoch (NaN where none)."""
    out = np.full((t_gps_s.size, 3), np.nan)
    tow = np.mod(t_gps_s, SECONDS_PER_WEEK)
    if kind == "tst":
        a = np.loadtxt(TST / "groundTruth_TST.csv", delimiter=",", ndmin=2)
        ref = {round(r[0]): r[2:5] for r in a}
        static = a[0, 2:5]
        for i, t in enumerate(tow):
            out[i] = ref.get(round(t), static)  # one static point: the same truth at every epoch
    else:
        a = np.loadtxt(TOKYO / "reference.csv", delimiter=",", skiprows=1)
        ref = {round(r[0], 1): r[2:5] for r in a}
        for i, t in enumerate(tow):
            r = ref.get(round(round(t), 1))
            if r is not None and abs(t - round(t)) < 0.02:
                out[i] = r
    return out


def horiz_err(xyz: np.ndarray, truth: np.ndarray) -> np.ndarray:
    from shadowmatch.core.geodesy import geodetic_to_ecef

    tx, ty, tz = geodetic_to_ecef(truth[:, 0], truth[:, 1], truth[:, 2])
    d = xyz - np.stack([tx, ty, tz], axis=1)
    lat, lon = np.radians(truth[:, 0]), np.radians(truth[:, 1])
    e = -np.sin(lon) * d[:, 0] + np.cos(lon) * d[:, 1]
    n = -np.sin(lat) * np.cos(lon) * d[:, 0] - np.sin(lat) * np.sin(lon) * d[:, 1] + np.cos(lat) * d[:, 2]
    return np.hypot(e, n)


def stats(h: np.ndarray) -> str:
    return f"{h.mean():.2f} | {np.sqrt(np.mean(h**2)):.2f} | {np.percentile(h, 95):.2f}"


def main() -> int:
    try:
        import pyrtklib  # noqa: F401

        from shadowmatch.gnss import rtklib_ref

        have_rtk = True
    except ImportError:
        have_rtk = False
        print("pyrtklib not installed: RTKLIB columns skipped")
    from shadowmatch.core.gnss.navdata import read_nav
    from shadowmatch.core.gnss.rinexobs import read_obs
    from shadowmatch.core.gnss.spp import SppOptions, prepare_rows, spp

    sets = datasets()
    # --- 1. satellite positions -------------------------------------------------------------------
    if have_rtk and sets:
        print("\n### Satellite position and clock at transmission time vs RTKLIB satposs\n")
        print("| data | system | sat-epochs | max Δpos [m] | RMS Δpos [m] | max Δclk·c [m] |")
        print("|---|---|---|---|---|---|")
        for name, obs_p, navs, _kind in sets:
            obs, nav = read_obs(obs_p), read_nav(navs)
            rows = prepare_rows(obs, nav)
            rd = rtklib_ref.load(obs_p, navs)
            ks = list(range(0, obs.n_epochs, 10))
            ref = rtklib_ref.rtklib_sat_positions(rd, ks)
            ids = np.char.add(obs.sys.astype(str), np.char.zfill(obs.prn.astype(str), 2))
            errs: dict[str, list[tuple[float, float]]] = {}
            for k, sl in zip(ks, [obs.epoch_slices()[k] for k in ks], strict=True):
                for j in range(sl.start, sl.stop):
                    r = ref.get((k, str(ids[j])))
                    if r is not None and rows.valid[j]:
                        errs.setdefault(str(ids[j])[0], []).append(
                            (float(np.linalg.norm(rows.sat_ecef_m[j] - r[:3])),
                             abs(float(rows.dts_s[j] - r[3])) * 299792458.0))
            for s in "GRECJ":
                if s in errs:
                    a = np.array(errs[s])
                    print(f"| {name} | {s} | {len(a)} | {a[:, 0].max():.4f} | {np.sqrt(np.mean(a[:, 0] ** 2)):.4f} "
                          f"| {a[:, 1].max():.4f} |")
    # --- 2. SPP accuracy ----------------------------------------------------------------------------
    if sets:
        print("\n### SPP horizontal error [m] on the same epochs (elevation mask 15°)\n")
        print("| data | solver | fixes/epochs | common: mean | RMS | 95 % | own fixes: mean | RMS | 95 % |")
        print("|---|---|---|---|---|---|---|---|---|")
    speed = []
    for name, obs_p, navs, kind in sets:
        obs, nav = read_obs(obs_p), read_nav(navs)
        truth = truth_for(kind, obs.t_gps_s)
        variants = {
            "ours (C/N0 + el weights, NLOS exclusion)": SppOptions(),
            "ours, no exclusion": SppOptions(raim=False),
            "ours, elevation weights only, no exclusion": SppOptions(raim=False, cn0_weighting=False),
        }
        res = {}
        for label, opt in variants.items():
            sols = spp(obs, nav, opt)
            res[label] = (np.array([s.ecef_m for s in sols]), np.array([s.ok for s in sols]))
        if have_rtk:
            rd = rtklib_ref.load(obs_p, navs)
            for raim, tag in ((False, "defaults"), (True, "RAIM FDE on")):
                t_r, xyz_r, ok_r, done_r = rtklib_ref.rtklib_spp(rd, raim=raim)
                pos = {round(float(t), 2): i for i, t in enumerate(t_r)}
                xr = np.full((obs.n_epochs, 3), np.nan)
                okr = np.zeros(obs.n_epochs, dtype=bool)
                doner = np.zeros(obs.n_epochs, dtype=bool)
                for i, t in enumerate(obs.t_gps_s):
                    j = pos.get(round(float(t), 2))
                    if j is not None:
                        xr[i], okr[i], doner[i] = xyz_r[j], ok_r[j], done_r[j]
                res[f"RTKLIB pntpos ({tag}), validated fixes"] = (xr, okr)
                res[f"RTKLIB pntpos ({tag}), all converged LSQ"] = (xr, doner)
        have_truth = np.isfinite(truth[:, 0])
        common = have_truth.copy()
        for _xyz, ok in res.values():
            common &= ok
        print(f"| {name} | *epochs where every solver has a fix: {int(common.sum())}* | | | | | | | |")
        for label, (xyz, ok) in res.items():
            h = horiz_err(xyz[common], truth[common])
            sel = ok & have_truth
            h_all = horiz_err(xyz[sel], truth[sel])
            print(f"| {name} | {label} | {int(sel.sum())}/{int(have_truth.sum())} | {stats(h)} | {stats(h_all)} |")
            if label.startswith("RTKLIB") and label.endswith("validated fixes"):
                ours_xyz = res["ours (C/N0 + el weights, NLOS exclusion)"][0]
                h_same = horiz_err(ours_xyz[sel], truth[sel])
                print(f"| {name} | → ours on exactly these {int(sel.sum())} epochs | | | | | {stats(h_same)} |")
        # speed: whole SPP (satellite states + per-epoch solution), best of 3
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            spp(obs, nav, SppOptions())
            best = min(best, time.perf_counter() - t0)
        speed.append((name, obs.n_epochs, best))
    # --- 3. speed -------------------------------------------------------------------------------------
    print("\n### Speed (one core)\n")
    print("| task | size | time [s] | rate |")
    print("|---|---|---|---|")
    for name, n, dt in speed:
        print(f"| SPP {name} (incl. satellite states) | {n} epochs | {dt:.3f} | {n / dt:.0f} epochs/s |")
    if F9K.exists():
        from shadowmatch.core.obs.nmea import read_nmea

        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            ep = read_nmea(F9K)
            best = min(best, time.perf_counter() - t0)
        span_s = (ep[-1].utc - ep[0].utc).total_seconds() + 1.0
        print(f"| NMEA F9K log, fast engine | {len(ep)} epochs, {span_s / 60:.1f} min | {best:.3f} | "
              f"{best * 3600.0 / span_s:.2f} s per hour of 1 Hz data |")
        t0 = time.perf_counter()
        read_nmea(F9K, engine="pynmeagps")
        dt = time.perf_counter() - t0
        print(f"| NMEA F9K log, pynmeagps engine | same | {dt:.3f} | {dt * 3600.0 / span_s:.2f} s per hour |")
    else:
        print(f"skip NMEA speed: {F9K} absent")
    return 0


if __name__ == "__main__":
    sys.exit(main())
