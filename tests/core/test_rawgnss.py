"""Android raw measurements → pseudoranges (State bits, time scales, rollover, biases), and with broadcast
navigation data → satellite states, corrections and SPP, checked against Google's own derived values for
the Pixel 4 of the Google Smartphone Decimeter Challenge 2021 (``../shared/data/android``)."""

from __future__ import annotations

import csv
import math
from datetime import UTC, datetime

import numpy as np
import pytest
from pydantic import ValidationError

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.geodesy import az_el_deg, geodetic_to_ecef, geodetic_to_enu
from shadowmatch.core.gnss.corrections import klobuchar_m, tropo_saastamoinen_m
from shadowmatch.core.gnss.navdata import read_nav
from shadowmatch.core.gnss.obstable import ObsTable
from shadowmatch.core.gnss.orbits import CLIGHT_MPS
from shadowmatch.core.gnss.signalnoise import signal_noise
from shadowmatch.core.gnss.spp import GAMMA_L1_L5, N_BAND_GROUPS, SppOptions, prepare_rows, solve_epoch
from shadowmatch.core.obs.android import read_android, read_android_raw_epochs
from shadowmatch.core.obs.observations import ReadStats, utc_to_gps_millis
from shadowmatch.core.obs.rawgnss import (
    GnssClock,
    GnssMeasurement,
    RawEpoch,
    ephemeris_gaps,
    pixel4_example,
    raw_epochs_to_epochs,
    raw_pseudoranges,
    raw_table,
)
from tests.conftest import require
from tests.support.datafiles import DATA

GSDC = DATA / "android" / "google_decimeter_2021"
BRDC = DATA / "rinex" / "nav" / "brdc1350.20n"
LETTER = {1: "G", 3: "R", 4: "J", 5: "C", 6: "E"}
CODE = {"GPS_L1": "C1C", "GPS_L5": "C5Q", "GAL_E1": "C1C", "GAL_E5A": "C5Q", "GLO_G1": "C1C", "BDS_B1I": "C2I",
        "QZS_J1": "C1C", "QZS_J5": "C5Q"}


# --- pseudoranges from raw measurements (no navigation data) -------------------------------------------

def _clock(t_gps_ns: int, **kw) -> GnssClock:
    hw = 5_000_000_000_000
    return GnssClock(TimeNanos=hw, FullBiasNanos=hw - t_gps_ns, **kw)


def _meas(const: int, svid: int, sv_ns: int, state: int = 16399, **kw) -> GnssMeasurement:
    return GnssMeasurement(Svid=svid, ConstellationType=const, State=state, ReceivedSvTimeNanos=sv_ns, Cn0DbHz=35.0,
                           **kw)


T0_NS = round(utc_to_gps_millis(datetime(2021, 5, 19, 2, 30, tzinfo=UTC)) * 1e6)
TRAVEL_NS = 72_345_678  # 21,688 km


def test_gps_galileo_beidou_glonass_time_scales() -> None:
    week = 604_800 * 10**9
    day = 86_400 * 10**9
    sv_gps = (T0_NS - TRAVEL_NS) % week
    sv_bds = (T0_NS - 14 * 10**9 - TRAVEL_NS) % week
    sv_glo = (T0_NS - 18 * 10**9 + 3 * 3600 * 10**9 - TRAVEL_NS) % day
    ep = RawEpoch(clock=_clock(T0_NS), measurements=[
        _meas(1, 5, sv_gps), _meas(6, 11, sv_gps, state=8 | 1024 | 16384), _meas(5, 20, sv_bds),
        _meas(3, 7, sv_glo, state=1 | 128), _meas(4, 194, sv_gps)])
    prs = raw_pseudoranges([ep])[0]
    want = TRAVEL_NS * 1e-9 * CLIGHT_MPS
    assert [(r.sys, r.prn, r.code) for r in prs] == [("G", 5, "C1C"), ("E", 11, "C1C"), ("C", 20, "C2I"),
                                                      ("R", 7, "C1C"), ("J", 2, "C1C")]
    assert all(r.reason is None and abs(r.pr_m - want) < 1e-6 for r in prs)
    # the clock's own LeapSecond is used when given (a wrong one puts GLONASS a second off: no pseudorange)
    for leap, ok in ((18, True), (17, False)):
        ep2 = RawEpoch(clock=_clock(T0_NS, LeapSecond=leap), measurements=[_meas(3, 7, sv_glo, state=1 | 128)])
        r = raw_pseudoranges([ep2])[0][0]
        assert (r.reason is None and abs(r.pr_m - want) < 1e-6) if ok else r.reason == "pr_out_of_range"


def test_week_rollover_between_transmission_and_reception() -> None:
    week = 604_800 * 10**9
    t_rx = (T0_NS // week + 1) * week + 30_000_000  # 30 ms into a new week: sent in the previous one
    ep = RawEpoch(clock=_clock(t_rx), measurements=[_meas(1, 3, (t_rx - TRAVEL_NS) % week)])
    (r,) = raw_pseudoranges([ep])[0]
    assert r.reason is None and abs(r.pr_m - TRAVEL_NS * 1e-9 * CLIGHT_MPS) < 1e-6


def test_state_bits_decide_which_measurements_have_a_pseudorange() -> None:
    sv = (T0_NS - TRAVEL_NS) % (604_800 * 10**9)
    cases = {
        "no_tow": _meas(1, 1, sv, state=1 | 2),  # code lock, bit sync: no TOW
        "ambiguous": _meas(1, 2, sv, state=16399 | 16),  # MSEC_AMBIGUOUS
        "glo_no_tod": _meas(3, 3, sv % (86_400 * 10**9), state=1 | 64),  # string sync only
        "gal_2nd_code": _meas(6, 4, sv % 100_000_000, state=1 | 1024 | 2048),  # E1C secondary code: 100 ms
        "sbas": _meas(2, 120, sv),  # SBAS: no ephemerides used
        "glo_fcn": _meas(3, 101, sv % (86_400 * 10**9), state=1 | 128),  # FCN + 100: slot unknown
        "uncertain": _meas(1, 6, sv, ReceivedSvTimeUncertaintyNanos=900.0),
        "l2": _meas(1, 7, sv, CarrierFrequencyHz=1227.6e6),  # GPS L2: not a band read
    }
    ep = RawEpoch(clock=_clock(T0_NS), measurements=list(cases.values()))
    got = dict(zip(cases, raw_pseudoranges([ep])[0], strict=True))
    assert got["no_tow"].reason == "state_no_tow" and math.isnan(got["no_tow"].pr_m)
    assert got["ambiguous"].reason == "state_msec_ambiguous"
    assert got["glo_no_tod"].reason == "state_no_tod"
    assert got["gal_2nd_code"].reason is None  # Galileo travel times (67–90 ms) are within one 100 ms period
    assert abs(got["gal_2nd_code"].pr_m - TRAVEL_NS * 1e-9 * CLIGHT_MPS) < 1e-6
    assert got["sbas"].reason == "constellation_not_used" and got["glo_fcn"].reason == "glonass_slot_unknown"
    assert got["uncertain"].reason == "sv_time_uncertain" and got["l2"].reason == "band_not_used"
    # in the table, tracked signals without a pseudorange stay (their C/N0), the others go; reasons counted
    st = ReadStats()
    tab = raw_table([ep], stats=st)
    assert sorted(zip(tab.sys.tolist(), tab.prn.tolist(), strict=True)) == [("E", 4), ("G", 1), ("G", 2), ("G", 6),
                                                                            ("R", 3)]
    assert int(np.isfinite(tab.pr_m).sum()) == 1
    assert st.skipped == {"state_no_tow": 1, "state_msec_ambiguous": 1, "state_no_tod": 1, "constellation_not_used": 1,
                          "glonass_slot_unknown": 1, "sv_time_uncertain": 1, "band_not_used": 1}


def test_l5_isb_multipath_rate_and_integer_precision() -> None:
    sv = (T0_NS - TRAVEL_NS) % (604_800 * 10**9)
    ep = RawEpoch(clock=_clock(T0_NS, BiasNanos=0.25), measurements=[
        _meas(1, 6, sv, TimeOffsetNanos=0.5, PseudorangeRateMetersPerSecond=-120.0),
        _meas(1, 6, sv, CarrierFrequencyHz=1176.45e6, CodeType="I", FullInterSignalBiasNanos=3.0, MultipathIndicator=1),
        _meas(6, 13, sv, CarrierFrequencyHz=1176.45e6)])
    l1, l5, e5 = raw_pseudoranges([ep])[0]
    # the sub-nanosecond parts survive next to a FullBiasNanos of ~1.3e18 (no float64 sum of them)
    assert abs(l1.pr_m - (TRAVEL_NS + 0.5 - 0.25) * 1e-9 * CLIGHT_MPS) < 1e-6
    assert l5.code == "C5I" and e5.code == "C5Q"
    assert abs(l5.pr_m - (TRAVEL_NS - 0.25 - 3.0) * 1e-9 * CLIGHT_MPS) < 1e-6  # ISB removed
    tab = raw_table([ep])
    assert tab.code.tolist() == ["C1C", "C5I", "C5Q"] and tab.var_factor.tolist() == [1.0, 4.0, 1.0]
    assert abs(tab.doppler_hz[0] - 120.0 * 1575.42e6 / CLIGHT_MPS) < 1e-9  # approaching: positive Doppler
    assert tab.freq_hz.tolist() == [1575.42e6, 1176.45e6, 1176.45e6]


def test_bias_per_epoch_or_from_the_first_until_a_discontinuity() -> None:
    sv0 = (T0_NS - TRAVEL_NS) % (604_800 * 10**9)
    hw = 5_000_000_000_000
    eps = []
    for k, (disc, drift_ns) in enumerate([(7, 0), (7, 120), (8, 250)]):
        t = T0_NS + k * 10**9
        c = GnssClock(TimeNanos=hw + k * 10**9 - drift_ns, FullBiasNanos=hw - T0_NS - drift_ns,
                      HardwareClockDiscontinuityCount=disc)
        eps.append(RawEpoch(clock=c, measurements=[_meas(1, 9, (t - TRAVEL_NS) % (604_800 * 10**9))]))
    assert sv0 == eps[0].measurements[0].ReceivedSvTimeNanos
    per_epoch = [r[0].pr_m for r in raw_pseudoranges(eps)]
    first = [r[0].pr_m for r in raw_pseudoranges(eps, bias="first")]
    want = TRAVEL_NS * 1e-9 * CLIGHT_MPS
    assert all(abs(p - want) < 1e-6 for p in per_epoch)  # each epoch's own bias: the clock is out
    assert abs(first[1] - want + 120e-9 * CLIGHT_MPS) < 1e-6  # the first epoch's: the drift stays in
    assert abs(first[2] - want) < 1e-6  # a discontinuity starts again from that epoch's bias
    st = ReadStats()
    raw_table(eps, stats=st)
    assert st.skipped == {"clock_discontinuity": 1}


def test_schema_rejects_what_android_never_sends() -> None:
    good = pixel4_example()
    RawEpoch.model_validate(good)
    for path, value, needle in [
        (("clock", "FullBiasNanos"), 5, "less than 0"),
        (("clock", "FullBiasNanos"), -1.5e18, "valid integer"),  # a double: not exact, refused
        (("clock", "TimeNanos"), -1, "greater than or equal"),
        (("measurements", 0, "Svid"), 0, "greater than or equal"),
        (("measurements", 0, "ConstellationType"), 9, "less than or equal"),
        (("measurements", 0, "Cn0DbHz"), 140.0, "less than or equal"),
        (("measurements", 0, "Unknown"), 1, "Extra inputs"),
    ]:
        bad = {**good, "clock": dict(good["clock"]), "measurements": [dict(m) for m in good["measurements"]]}
        target = bad[path[0]] if len(path) == 2 else bad[path[0]][path[1]]
        target[path[-1]] = value
        with pytest.raises(ValidationError, match=needle):
            RawEpoch.model_validate(bad)
    with pytest.raises(ValidationError, match="at least 1"):
        RawEpoch.model_validate({**good, "measurements": []})
    with pytest.raises(ValidationError, match="not a GPS time between 2000 and 2100"):
        GnssClock(TimeNanos=10, FullBiasNanos=-5)


# --- the Pixel 4 of 2020-05-14 (GSDC 2021) ----------------------------------------------------------------

@pytest.fixture(scope="module")
def pixel4_log() -> list[RawEpoch]:
    return read_android_raw_epochs(require(GSDC / "Pixel4_GnssLog.txt"))


@pytest.fixture(scope="module")
def derived() -> list[dict[str, str]]:
    return list(csv.DictReader(require(GSDC / "Pixel4_derived.csv").open()))


@pytest.mark.shared_data
def test_pixel4_log_raw_epoch_matches_googles_raw_pseudoranges(pixel4_log, derived) -> None:
    """Every measurement of the log's Raw epoch whose State allows a pseudorange gets one (29 of 29), and
    each equals Google's ``rawPrM`` to a millimetre. (Google's derived ``millisSinceGpsEpoch`` is one second
    after the raw epoch's receive time: its epoch 1273529464442 is this one, 1273529463442.)"""
    (ep,) = pixel4_log
    ex = RawEpoch.model_validate(pixel4_example())  # the OpenAPI example is this epoch
    assert len(ep.measurements) == 29 and ex.clock == ep.clock
    for a, b in zip(ex.measurements, ep.measurements, strict=True):
        assert a.model_dump(exclude_none=True).items() <= b.model_dump(exclude_none=True).items()
    prs = raw_pseudoranges(pixel4_log)[0]
    assert all(r.reason is None for r in prs)
    ours = {(r.sys, r.prn, r.code[1]): r.pr_m for r in prs}
    rows = [r for r in derived if r["millisSinceGpsEpoch"] == "1273529464442"]
    assert len(rows) == 28
    for r in rows:
        key = (LETTER[int(r["constellationType"])], int(r["svid"]), CODE[r["signalType"]][1])
        assert abs(ours[key] - float(r["rawPrM"])) < 1e-3, key
    t_rx = ep.clock.gps_time_ns() / 1e9
    assert abs(t_rx - 1273529463.442) < 1e-3


def _derived_table(rows: list[dict[str, str]]) -> tuple[ObsTable, list[int]]:
    eps = sorted({int(r["millisSinceGpsEpoch"]) for r in rows})
    t, ep, sy, pn, pr, cd = [], [], [], [], [], []
    for k, m in enumerate(eps):
        rr = [r for r in rows if int(r["millisSinceGpsEpoch"]) == m]
        t.append(float(rr[0]["receivedSvTimeInGpsNanos"]) * 1e-9 + float(rr[0]["rawPrM"]) / CLIGHT_MPS)
        for r in rr:
            ep.append(k)
            sy.append(LETTER[int(r["constellationType"])])
            pn.append(int(r["svid"]))
            pr.append(float(r["rawPrM"]))
            cd.append(CODE[r["signalType"]])
    obs = ObsTable(np.array(t), np.array(ep), np.array(sy, dtype="<U1"), np.array(pn), np.array(pr),
                   np.full(len(pr), np.nan), np.array(cd, dtype="<U3"))
    return obs, eps


@pytest.mark.shared_data
def test_pixel4_satellites_clocks_iono_tropo_match_googles(derived) -> None:
    """With the day's GPS broadcast file: for the same satellites (GPS L1 and L5, 71 signals over 7 epochs),
    our satellite positions, clocks (with group delay), Klobuchar and Saastamoinen terms against Google's
    ``xSatPosM…``, ``satClkBiasM``, ``ionoDelayM``, ``tropoDelayM`` (target ≤ 1 m RMS each; measured 9 mm,
    0.3 mm, 0.3 mm and 0.14 m: Google's troposphere is the EGNOS model)."""
    nav = read_nav(require(BRDC))
    gt = {int(r["millisSinceGpsEpoch"]): r for r in csv.DictReader(require(GSDC / "Pixel4_ground_truth.csv").open())}
    obs, eps = _derived_table(derived)
    rows = prepare_rows(obs, nav)
    v = np.flatnonzero(rows.valid)
    assert v.size == 71 and set(obs.sys[v]) == {"G"}
    g = [derived[i] for i in v]
    pos = np.array([[float(r[c]) for c in ("xSatPosM", "ySatPosM", "zSatPosM")] for r in g])
    clk = CLIGHT_MPS * rows.dts_s[v] - (obs.pr_m[v] - rows.pr_m[v])  # clock minus group delay
    io, tr = [], []
    for i in v:
        r = gt[eps[obs.epoch[i]] - 1000]
        lat, lon, h = float(r["latDeg"]), float(r["lngDeg"]), float(r["heightAboveWgs84EllipsoidM"])
        x = np.array(geodetic_to_ecef(lat, lon, h))
        az, el = az_el_deg(x[None, :], rows.sat_ecef_m[i][None, :])
        io.append(float(klobuchar_m(nav.ion_gps, float(obs.t_gps_s[obs.epoch[i]]), lat, lon, az, el)[0])
                  * (1575.42e6 / rows.freq_hz[i]) ** 2)
        tr.append(float(tropo_saastamoinen_m(lat, h, el)[0]))

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    assert rms(np.linalg.norm(rows.sat_ecef_m[v] - pos, axis=1)) < 0.05
    assert rms(clk - np.array([float(r["satClkBiasM"]) for r in g])) < 0.01
    assert rms(np.array(io) - np.array([float(r["ionoDelayM"]) for r in g])) < 0.01
    assert rms(np.array(tr) - np.array([float(r["tropoDelayM"]) for r in g])) < 0.3
    assert abs(GAMMA_L1_L5 - 1.7933) < 1e-3


def _wls_horizontal_errors(derived: list[dict[str, str]], nav, gt) -> tuple[list[float], list[float]]:
    obs, eps = _derived_table(derived)
    rows = prepare_rows(obs, nav)
    gpr = np.array([float(r["rawPrM"]) + float(r["satClkBiasM"]) - float(r["isrbM"]) - float(r["ionoDelayM"])
                    - float(r["tropoDelayM"]) for r in derived])
    gsat = np.array([[float(r[c]) for c in ("xSatPosM", "ySatPosM", "zSatPosM")] for r in derived])
    ids = np.array([f"{a}{b:02d}/{c}" for a, b, c in zip(obs.sys, obs.prn, obs.code, strict=True)])
    ours, google = [], []
    for k, m in enumerate(eps):
        r = gt[m - 1000]
        lat, lon, h = float(r["latDeg"]), float(r["lngDeg"]), float(r["heightAboveWgs84EllipsoidM"])
        i = np.flatnonzero(rows.valid & (obs.epoch == k))
        common = (float(obs.t_gps_s[k]), rows.var_eph_m2[i])
        a = solve_epoch(common[0], rows.sat_ecef_m[i], rows.dts_s[i], common[1], rows.pr_m[i], rows.freq_hz[i],
                        rows.group[i], np.full(i.size, np.nan), ids[i], nav.ion_gps, None, SppOptions())
        b = solve_epoch(common[0], gsat[i], np.zeros(i.size), common[1], gpr[i], rows.freq_hz[i], rows.group[i],
                        np.full(i.size, np.nan), ids[i], nav.ion_gps, None, SppOptions(atmosphere=False))
        for sol, out in ((a, ours), (b, google)):
            assert sol.ok
            e, n, _ = geodetic_to_enu(sol.lat_deg, sol.lon_deg, sol.h_m, lat, lon, h)
            out.append(float(np.hypot(e, n)))
    return ours, google


@pytest.mark.shared_data
def test_pixel4_spp_from_raw_pseudoranges_is_as_good_as_on_googles_corrections(derived) -> None:
    """SPP on ``rawPrM`` with our corrections vs the same WLS (same satellites, weights and clock groups) on
    Google's fully corrected pseudoranges and satellite positions, on the 7 epochs, against the truth:
    horizontal error no worse than 1.2× (measured: 11.68 m vs 11.68 m, ratio 1.000; GPS only, as the
    shared broadcast file is GPS only)."""
    nav = read_nav(require(BRDC))
    gt = {int(r["millisSinceGpsEpoch"]): r for r in csv.DictReader(require(GSDC / "Pixel4_ground_truth.csv").open())}
    ours, google = _wls_horizontal_errors(derived, nav, gt)
    assert len(ours) == 7
    assert np.mean(ours) <= 1.2 * np.mean(google)
    assert max(abs(a - b) for a, b in zip(ours, google, strict=True)) < 0.1


@pytest.mark.shared_data
def test_pixel4_log_with_nav_gives_ranging_epochs(pixel4_log) -> None:
    nav = read_nav(require(BRDC))
    st = ReadStats()
    (e,) = read_android(GSDC / "Pixel4_GnssLog.txt", nav=nav, stats=st)
    assert e.fix is not None and e.fix.source == "spp"
    truth = (37.4235759540, -122.0941320350)  # Pixel4_ground_truth.csv at this epoch
    de, dn, _ = geodetic_to_enu(e.fix.lat_deg, e.fix.lon_deg, 0.0, truth[0], truth[1], 0.0)
    assert math.hypot(float(de), float(dn)) < 15.0  # 9.0 m: 8 GPS L1 + 2 L5 signals, phone code noise
    ranged = [s for s in e.satellites if s.pr_corrected_m is not None]
    assert {s.signal for s in ranged} == {"1C", "5Q"} and len(ranged) == 10
    assert all(s.pseudorange_m is not None and s.sat_ecef_m is not None for s in ranged)
    # an L5 signal's corrected pseudorange sits on the L1 clock: within metres of its L1 twin's
    l1 = {s.prn: s.pr_corrected_m for s in ranged if s.signal == "1C"}
    for s in ranged:
        if s.signal == "5Q":
            assert abs(s.pr_corrected_m - l1[s.prn]) < 15.0
    # without navigation data: the Status epoch, and no pseudorange (the Raw epoch is 58 s away)
    (s_ep,) = read_android(GSDC / "Pixel4_GnssLog.txt")
    assert all(s.pseudorange_m is None for s in s_ep.satellites)


def test_status_epochs_take_the_pseudoranges_of_a_raw_epoch_at_the_same_time(tmp_path) -> None:
    ex = pixel4_example()
    c = ex["clock"]
    m = ex["measurements"][0]
    utc_ms = int((c["TimeNanos"] - c["FullBiasNanos"]) / 1e6) + 315_964_800_000 - 18_000
    raw_cols = ["utcTimeMillis", "TimeNanos", "FullBiasNanos", "BiasNanos", "Svid", "TimeOffsetNanos", "State",
                "ReceivedSvTimeNanos", "ReceivedSvTimeUncertaintyNanos", "Cn0DbHz", "CarrierFrequencyHz",
                "ConstellationType"]
    vals = [utc_ms, c["TimeNanos"], c["FullBiasNanos"], c["BiasNanos"], m["Svid"], 0.0, m["State"],
            m["ReceivedSvTimeNanos"], 7, 37.9, 1.57542003e9, 1]
    p = tmp_path / "gnss_log.txt"
    p.write_text(
        "# Raw," + ",".join(raw_cols) + "\n"
        + "Raw," + ",".join(str(v) for v in vals) + "\n"
        + f"Status,{utc_ms},1,0,1,2,1575420030,37.9,51.1,72.0,1,1,1\n"
    )
    (e,) = read_android(p)
    assert e.satellites[0].sat_id == "G02" and abs(e.satellites[0].pseudorange_m - 21036594.820) < 1e-2


@pytest.mark.shared_data
def test_navigation_of_another_day_leaves_the_epoch_uncovered(pixel4_log) -> None:
    other = read_nav(require(DATA / "hk_tst" / "drive_2019" / "hksc1180.19n"))
    tab = raw_table(pixel4_log)
    assert ephemeris_gaps(tab, other) == [(0, 29, 0)]
    assert ephemeris_gaps(tab, read_nav(require(BRDC))) == []  # 10 GPS signals covered; GLONASS/Galileo not
    with pytest.raises(ObservationError, match="no satellite has a valid broadcast ephemeris"):
        raw_epochs_to_epochs(pixel4_log, other)


@pytest.mark.shared_data
def test_pixel4xl_wls_on_googles_corrections_is_consistent() -> None:
    """The Sunnyvale drive (no truth or nav here): the same WLS on Google's corrected pseudoranges, every
    epoch; the solutions are consistent: post-fit residual RMS and HDOP in the ranges a phone's WLS gives."""
    rows = list(csv.DictReader(require(GSDC / "Pixel4XL_derived.csv").open()))
    stats = _xl_stats(rows)
    assert stats["n_epochs"] == 286 and stats["solved"] >= 0.95 * stats["n_epochs"]
    assert stats["hdop_median"] < 2.0 and stats["resid_rms_median_m"] < 10.0
    assert stats["consistent_frac"] > 0.3


def _xl_stats(rows: list[dict[str, str]]) -> dict[str, float]:
    eps = sorted({int(r["millisSinceGpsEpoch"]) for r in rows})
    by: dict[int, list[dict[str, str]]] = {}
    for r in rows:
        by.setdefault(int(r["millisSinceGpsEpoch"]), []).append(r)
    group0 = {"G": 0, "J": 0, "R": 1, "E": 2, "C": 3}
    solved, res, hdop, cons = 0, [], [], 0
    for m in eps:
        rr = by[m]
        sys = [LETTER[int(r["constellationType"])] for r in rr]
        band5 = [CODE[r["signalType"]][1] == "5" for r in rr]
        grp = np.array([group0[s] + (N_BAND_GROUPS if b else 0) for s, b in zip(sys, band5, strict=True)])
        freq = np.where(band5, 1176.45e6, 1575.42e6)
        pr = np.array([float(r["rawPrM"]) + float(r["satClkBiasM"]) - float(r["isrbM"]) - float(r["ionoDelayM"])
                       - float(r["tropoDelayM"]) for r in rr])
        sat = np.array([[float(r[c]) for c in ("xSatPosM", "ySatPosM", "zSatPosM")] for r in rr])
        ids = np.array([f"{s}{r['svid']}/{r['signalType']}" for s, r in zip(sys, rr, strict=True)])
        sol = solve_epoch(m / 1000.0, sat, np.zeros(len(rr)), np.ones(len(rr)), pr, freq, grp,
                          np.full(len(rr), np.nan), ids, None, None, SppOptions(atmosphere=False))
        if not sol.ok:
            continue
        solved += 1
        u = sol.used
        res.append(float(np.sqrt(np.mean(sol.residuals_m[u] ** 2))))
        d = sat[u] - sol.ecef_m
        los = d / np.linalg.norm(d, axis=1)[:, None]
        from shadowmatch.core.geodesy import enu_rotation

        enu = los @ enu_rotation(sol.lat_deg, sol.lon_deg).T
        gu = np.unique(grp[u])
        h = np.concatenate([-enu, (grp[u][:, None] == gu[None, :]).astype(float)], axis=1)
        q = np.linalg.inv(h.T @ h)
        hdop.append(float(np.sqrt(q[0, 0] + q[1, 1])))
        cons += int(sol.consistent)
    return {"n_epochs": len(eps), "solved": solved, "hdop_median": float(np.median(hdop)),
            "resid_rms_median_m": float(np.median(res)), "consistent_frac": cons / max(solved, 1)}


def test_signal_noise_reports_each_signal() -> None:
    """On made-up epochs with known noise per signal: the report finds each σ0."""
    from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs

    rng = np.random.default_rng(1)
    lat, lon, h = 22.3, 114.17, 10.0
    x = np.array(geodetic_to_ecef(lat, lon, h))
    eps = []
    for _ in range(60):
        sats = []
        for prn in range(1, 13):
            az, el = rng.uniform(0, 360), rng.uniform(20, 85)
            rot = np.radians([az, el])
            d_enu = np.array([np.cos(rot[1]) * np.sin(rot[0]), np.cos(rot[1]) * np.cos(rot[0]), np.sin(rot[1])])
            from shadowmatch.core.geodesy import enu_rotation

            sat = x + enu_rotation(lat, lon).T @ d_enu * 2.2e7
            shape = math.sqrt(1 + 1 / math.sin(math.radians(el)) ** 2)
            for sig, s0 in (("1C", 3.0), ("5Q", 0.6)):
                pr = 2.2e7 + 50.0 + rng.normal(0.0, s0 * shape)
                sats.append(SatelliteObs(constellation=Constellation.GPS, prn=prn, signal=sig, az_deg=az, el_deg=el,
                                         cn0_dbhz=45.0, tracked=True, pr_corrected_m=pr, sat_ecef_m=tuple(sat)))
        eps.append(Epoch(utc=datetime(2021, 5, 19, tzinfo=UTC), satellites=sats,
                         fix=InitialFix(lat_deg=lat, lon_deg=lon, h_m=h, source="spp")))
    rep = signal_noise(eps)
    assert set(rep) == {"G 1C", "G 5Q"}
    assert abs(rep["G 1C"].sigma0_m - 3.0) < 0.3 and abs(rep["G 5Q"].sigma0_m - 0.6) < 0.06
