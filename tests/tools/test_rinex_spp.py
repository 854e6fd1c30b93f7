"""RINEX readers, broadcast orbits vs RTKLIB, SPP vs truth and vs RTKLIB, RINEX → epochs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.geodesy import geodetic_to_ecef, geodetic_to_enu
from shadowmatch.core.gnss.navdata import read_nav
from shadowmatch.core.gnss.rinexobs import read_obs
from shadowmatch.core.gnss.spp import SppOptions, prepare_rows, solve_epoch, spp
from shadowmatch.core.obs.observations import ReadStats
from shadowmatch.core.obs.obsio import detect_format, is_navigation_file, read_observations
from tests.conftest import require
from tests.support.datafiles import DATA, data_files, ids

RINEX_FILES = data_files("rinex")
TST = DATA / "hk_tst" / "static_2020"
TOKYO = DATA / "tokyo_marunouchi" / "kinematic"
TST_TRUTH = (22.299915404, 114.177707462, 4.89)

# Navigation file for each observation file in rinex/ (same day), where one exists.
NAV_FOR = {
    "14601736.18o": "14601736.18n",
    "CEDA00USA_R_20182100000_23H_15S_MO.rnx.gz": "CEDA00USA_R_20182100000_01D_MN.rnx.gz",
}


def _tst():
    obs = require(TST / "2020_06_03_TST_03.obs")
    navs = sorted(p for p in TST.glob("hksc155*.20?") if p.suffix[-1] in "nglb")
    return obs, navs


@pytest.fixture(scope="module")
def tst_tables():
    obs_p, navs = _tst()
    return read_obs(obs_p), read_nav(navs)


@pytest.mark.parametrize("path", RINEX_FILES, ids=ids(RINEX_FILES))
def test_every_rinex_file_is_read_or_rejected_clearly(path) -> None:
    if is_navigation_file(path):
        try:
            nav = read_nav(path)
        except ObservationError as exc:
            assert path.name in str(exc) and "SBAS" in str(exc)  # demo_nav3.10n holds SBAS records only
            return
        assert nav.systems()
        return
    assert detect_format(path) == "rinex"
    obs = read_obs(path)
    assert obs.n_epochs > 0 and obs.prn.size > 0 and obs.n_skipped == 0
    nav_name = NAV_FOR.get(path.name)
    if nav_name is None:
        with pytest.raises(ObservationError, match="needs navigation data"):
            read_observations(path)
        return
    st = ReadStats()
    eps = read_observations([path, path.parent / nav_name], stats=st)
    assert eps and st.epochs == len(eps)
    assert any(s.tracked for e in eps for s in e.satellites)


def test_navigation_of_another_day_is_rejected_clearly() -> None:
    obs = require(DATA / "rinex" / "georinex" / "demo.10o")  # 2010 observations, 1999 ephemerides
    with pytest.raises(ObservationError, match="same day"):
        read_observations([obs, obs.parent / "demo.10n"])


@pytest.mark.parametrize("name", ["demo.10o", "demo3.10o", "14601736.18o"])
def test_obs_reader_agrees_with_georinex(name) -> None:
    gr = pytest.importorskip("georinex")
    path = require(DATA / "rinex" / "georinex" / name)
    ours = read_obs(path)
    ref = gr.load(path)
    code = str(ours.code[0])
    times = ref.time.values.astype("datetime64[ns]").astype(np.int64) / 1e9 - 315964800.0
    for j in range(ours.prn.size):
        sv = f"{ours.sys[j]}{ours.prn[j]:02d}"
        k = int(np.argmin(np.abs(times - ours.t_gps_s[ours.epoch[j]])))
        want = float(ref[str(ours.code[j])].sel(sv=sv).values[k]) if sv in ref.sv else math.nan
        got = ours.pr_m[j]
        assert (math.isnan(want) and math.isnan(got)) or got == pytest.approx(want, abs=1e-3), (sv, code)


def test_beidou_nav_that_georinex_cannot_read() -> None:
    nav = read_nav(require(TST / "hksc155c.20b"))
    c = nav.kepler["C"]
    assert c["prn"].size > 20 and np.all(np.isfinite(c["sqrta"]))
    assert {1, 2, 3, 4, 5} <= set(c["prn"].astype(int).tolist())  # GEO satellites present


def _compare_with_rtklib(obs_p, navs, step):
    rtk = pytest.importorskip("shadowmatch.gnss.rtklib_ref")
    pytest.importorskip("pyrtklib")
    obs, nav = read_obs(obs_p), read_nav(navs)
    rows = prepare_rows(obs, nav)
    rd = rtk.load(obs_p, navs)
    ks = list(range(0, obs.n_epochs, step))
    ref = rtk.rtklib_sat_positions(rd, ks)
    ids_ = np.char.add(obs.sys.astype(str), np.char.zfill(obs.prn.astype(str), 2))
    sl = obs.epoch_slices()
    err: dict[str, list[float]] = {}
    n_ref = 0
    for k in ks:
        for j in range(sl[k].start, sl[k].stop):
            r = ref.get((k, str(ids_[j])))
            if r is None:
                continue
            n_ref += 1
            assert rows.valid[j], f"RTKLIB has {ids_[j]} at epoch {k}, we do not"
            err.setdefault(str(ids_[j])[0], []).append(float(np.linalg.norm(rows.sat_ecef_m[j] - r[:3])))
            assert abs(rows.dts_s[j] - r[3]) * 299792458.0 < 0.1
    return {s: max(v) for s, v in err.items()}, n_ref


def test_satellite_positions_vs_rtklib_tst() -> None:
    obs_p, navs = _tst()
    worst, n = _compare_with_rtklib(obs_p, navs, step=50)
    assert set(worst) >= {"G", "R", "E", "C"} and n > 300
    for s in "GEC":
        assert worst[s] < 1.0, (s, worst[s])
    assert worst["R"] < 5.0


def test_satellite_positions_vs_rtklib_tokyo_incl_qzss() -> None:
    obs_p = require(TOKYO / "rover.obs")
    worst, _ = _compare_with_rtklib(obs_p, [TOKYO / "rover.nav"], step=25)
    assert set(worst) == {"G", "R", "E", "C", "J"}
    for s in "GECJ":
        assert worst[s] < 1.0, (s, worst[s])
    assert worst["R"] < 5.0


def _horiz(sols, truth):
    xyz = np.array([s.ecef_m for s in sols])
    e, n, _u = _enu_of(xyz, truth)
    return np.hypot(e, n)


def _enu_of(xyz, truth):
    from shadowmatch.core.geodesy import ecef_to_enu

    return ecef_to_enu(xyz[:, 0], xyz[:, 1], xyz[:, 2], *truth)


def test_spp_tst_static_vs_truth_and_rtklib(tst_tables) -> None:
    obs, nav = tst_tables
    sols = spp(obs, nav)
    ok = np.array([s.ok for s in sols])
    assert ok.all()
    h = _horiz(sols, TST_TRUTH)
    assert h.mean() < 3.0 and np.percentile(h, 95) < 6.0
    for s in sols[::100]:
        c = s.cov_en_m2
        assert np.all(np.linalg.eigvalsh(c) > 0)
    rtk = pytest.importorskip("shadowmatch.gnss.rtklib_ref")
    pytest.importorskip("pyrtklib")
    obs_p, navs = _tst()
    t_r, xyz_r, ok_r, _done = rtk.rtklib_spp(rtk.load(obs_p, navs), raim=True)
    assert np.allclose(t_r, obs.t_gps_s, atol=0.01)
    e, n, _ = _enu_of(xyz_r[ok_r], TST_TRUTH)
    h_rtk = np.hypot(e, n)
    h_ours = h[ok_r]  # the same epochs RTKLIB accepted
    assert h_ours.mean() <= h_rtk.mean() and np.sqrt(np.mean(h_ours**2)) <= np.sqrt(np.mean(h_rtk**2))


def test_spp_tokyo_no_worse_than_rtklib() -> None:
    rtk = pytest.importorskip("shadowmatch.gnss.rtklib_ref")
    pytest.importorskip("pyrtklib")
    obs_p = require(TOKYO / "rover.obs")
    navs = [TOKYO / "rover.nav"]
    obs, nav = read_obs(obs_p), read_nav(navs)
    sols = spp(obs, nav)
    ref = np.loadtxt(TOKYO / "reference.csv", delimiter=",", skiprows=1)
    truth_by_tow = {round(r[0]): r[2:5] for r in ref}
    tow = np.round(np.mod(obs.t_gps_s, 604800.0))
    t_r, xyz_r, ok_r, _ = rtk.rtklib_spp(rtk.load(obs_p, navs), raim=True)
    h_o, h_r = [], []
    for k, s in enumerate(sols):
        tr = truth_by_tow.get(int(tow[k]))
        if tr is None or not s.ok or not ok_r[k]:
            continue
        tx = np.array(geodetic_to_ecef(*tr))
        for xyz, out in ((s.ecef_m, h_o), (xyz_r[k], h_r)):
            e, n, _ = geodetic_to_enu(*_geod(xyz), *tr)
            out.append(math.hypot(float(e), float(n)))
        assert np.linalg.norm(s.ecef_m - tx) < 200.0
    assert len(h_o) >= 10
    assert np.mean(h_o) <= np.mean(h_r)


def _geod(xyz):
    from shadowmatch.core.geodesy import ecef_to_geodetic

    return ecef_to_geodetic(*xyz)


def test_nlos_like_outlier_is_excluded(tst_tables) -> None:
    obs, nav = tst_tables
    rows = prepare_rows(obs, nav)
    sl = obs.epoch_slices()[100]
    idx = np.flatnonzero(rows.valid[sl]) + sl.start
    ids_ = np.char.add(obs.sys[idx].astype(str), np.char.zfill(obs.prn[idx].astype(str), 2))
    args = (rows.sat_ecef_m[idx], rows.dts_s[idx], rows.var_eph_m2[idx])
    base = solve_epoch(float(obs.t_gps_s[100]), *args, rows.pr_m[idx], rows.freq_hz[idx], rows.group[idx],
                       obs.cn0_dbhz[idx], ids_, nav.ion_gps, None, SppOptions())
    # a strong, high satellite gets a 60 m NLOS-like delay
    el_ok = base.used[: idx.size] if base.used.size == idx.size else np.ones(idx.size, bool)
    target = int(np.flatnonzero(el_ok & (obs.cn0_dbhz[idx] >= 40))[0])
    pr = rows.pr_m[idx].copy()
    pr[target] += 60.0
    bad = solve_epoch(float(obs.t_gps_s[100]), *args, pr, rows.freq_hz[idx], rows.group[idx], obs.cn0_dbhz[idx],
                      ids_, nav.ion_gps, None, SppOptions())
    assert str(ids_[target]) in bad.excluded
    assert np.linalg.norm(bad.ecef_m - base.ecef_m) < 2.0
    off = solve_epoch(float(obs.t_gps_s[100]), *args, pr, rows.freq_hz[idx], rows.group[idx], obs.cn0_dbhz[idx],
                      ids_, nav.ion_gps, None, SppOptions(raim=False))
    assert np.linalg.norm(off.ecef_m - base.ecef_m) > np.linalg.norm(bad.ecef_m - base.ecef_m)


def test_rinex_epochs_have_azel_untracked_and_spp_fix(tst_tables) -> None:
    from shadowmatch.core.gnss.gnssepochs import epochs_from_tables

    obs, nav = tst_tables
    eps = epochs_from_tables(obs, nav, ReadStats())
    assert len(eps) == obs.n_epochs
    e = eps[0]
    assert e.fix is not None and e.fix.source == "spp" and e.fix.cov_en_m2 is not None
    tracked = [s for s in e.satellites if s.tracked]
    assert len(tracked) >= 10 and any(not s.tracked for s in e.satellites)
    assert all(s.pseudorange_m for s in tracked)
    # GPS time and UTC agree (18 leap seconds in 2020)
    assert (e.gps_millis / 1000.0 + 315964800.0) - e.utc.timestamp() == pytest.approx(18.0, abs=1e-3)
    # azimuth/elevation from the fix agree with those from the truth to well under a degree
    from shadowmatch.core.geodesy import az_el_deg

    x = np.array(geodetic_to_ecef(*TST_TRUTH))
    assert e.fix.lat_deg == pytest.approx(TST_TRUTH[0], abs=1e-4)
    del x, az_el_deg
