"""Phones' raw measurements on real data, across parts: the Pixel 6 GnssLogger file against its RINEX
file, against gnss_lib_py, the CLI on a GnssLogger file with ``--nav``, and the Hong Kong drive sent to a
real server as raw-measurement JSON against the CLI's RINEX path (``../shared/data``; skips without it)."""

from __future__ import annotations

import json
import math
import warnings
from collections import defaultdict
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.gnss.orbits import CLIGHT_MPS
from shadowmatch.core.obs.android import read_android_raw_epochs
from shadowmatch.core.obs.rawgnss import raw_pseudoranges
from tests.conftest import require
from tests.support.datafiles import DATA
from tests.support.rawfixture import epoch_times_s, table_to_raw_epochs
from tests.support.tooling import need

PIXEL6 = DATA / "android" / "android"
DRIVE = DATA / "hk_tst" / "drive_2019"


def _raw_signals(path: Path) -> dict[int, tuple[float, dict[tuple[str, int, str], tuple]]]:
    """Raw epochs by whole GPS second: (receive time [GPS s], {(sys, prn, band): (pr, rate [m/s])}); the
    pseudoranges with the inter-signal bias left in, as GnssLogger's RINEX writer leaves it."""
    raw = read_android_raw_epochs(path)
    out = {}
    for ep, prs in zip(raw, raw_pseudoranges(raw, inter_signal_bias=False), strict=True):
        t = (ep.clock.TimeNanos - ep.clock.FullBiasNanos - ep.clock.BiasNanos) / 1e9
        sig = {}
        for m, r in zip(ep.measurements, prs, strict=True):
            if r.reason is None:
                sig[(r.sys, r.prn, r.code[1])] = (r.pr_m, m.PseudorangeRateMetersPerSecond)
        out[round(t)] = (t, sig)
    return out


def _rinex_signals(path: Path) -> dict[int, tuple[float, dict[tuple[str, int, str], tuple]]]:
    """The Pixel 6 RINEX file, read by georinex (an independent reader): the same shape."""
    georinex = pytest.importorskip("georinex")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = georinex.load(path)
    t0 = datetime(1980, 1, 6)
    out = {}
    for i, tt in enumerate(d.time.values):
        t = (tt.astype("datetime64[us]").astype(datetime) - t0).total_seconds()
        sig = {}
        for j, sv in enumerate(d.sv.values):
            for band, code in (("1", "C1C"), ("5", "C5Q")):
                if code not in d or not math.isfinite(float(d[code].values[i, j])):
                    continue
                f = {"1": 1602e6 if sv[0] == "R" else 1575.42e6, "5": 1176.45e6}[band]
                if sv[0] == "R":  # the header's slot/frequency table
                    f = 1602e6 + _GLO_FCN[int(sv[1:])] * 0.5625e6
                dop = float(d["D" + code[1:]].values[i, j])
                sig[(sv[0], int(sv[1:]), band)] = (float(d[code].values[i, j]), -dop * CLIGHT_MPS / f)
        out[round(t)] = (t, sig)
    return out


_GLO_FCN = {1: 1, 2: -4, 3: 5, 12: -1, 13: -2, 21: 4}
"""The Pixel 6 RINEX header's GLONASS SLOT / FRQ # line."""


@pytest.mark.shared_data
def test_pixel6_gnsslogger_and_rinex_give_the_same_pseudoranges() -> None:
    """The two files were logged together but thinned differently: Raw epochs every 18 s on even GPS
    seconds, RINEX epochs every 12 s on odd ones, so *no* epoch is in both (0 overlaps); 15 Raw epochs have
    a RINEX epoch 1.0 s after them. Over that second the RINEX pseudorange is carried back with the mean
    of the two Doppler range rates, and the receiver clock's change (common to every signal of the epoch) is
    removed as the median difference. What is left is the code noise of two instants a second apart; the
    mean per signal shows whether the two conversions differ systematically (a millisecond, a time-scale or
    week error would be ≥ 300 km; so would a ``FullInterSignalBiasNanos`` one side applies and the other
    not: the RINEX writer leaves it in, so it is left in here). Measured (n, mean ± standard error, RMS): GPS L1
    149, +0.39 ± 0.38 m, 4.7 m; L5 81, +0.30 ± 0.12 m, 1.1 m; GLONASS G1 90, −0.79 ± 1.02 m, 9.6 m; Galileo
    E1 60, +0.16 ± 0.45 m, 3.4 m; E5a 52, +0.12 ± 0.10 m, 0.7 m."""
    raw = _raw_signals(require(PIXEL6 / "measurements" / "pixel6.txt"))
    rin = _rinex_signals(require(PIXEL6 / "rinex_obs" / "pixel6.23o"))
    exact = [t for t in raw if any(abs(raw[t][0] - rin[u][0]) < 1e-3 for u in rin)]
    assert exact == []  # no epoch in both files
    pairs = [(t, t + 1) for t in raw if t + 1 in rin]
    assert len(pairs) == 15
    diffs: dict[str, list[float]] = defaultdict(list)
    for t2, t1 in pairs:
        (ta, a), (tb, b) = raw[t2], rin[t1]
        common = sorted(a.keys() & b.keys())
        assert len(common) >= 0.9 * min(len(a), len(b))  # the same signals in both
        d = np.array([a[k][0] - (b[k][0] + 0.5 * (a[k][1] + b[k][1]) * (ta - tb)) for k in common])
        d -= np.median(d)  # the receiver clock's change over the second
        assert np.abs(d).max() < 50.0
        for k, x in zip(common, d, strict=True):
            diffs[f"{k[0]}{k[2]}"].append(float(x))
    assert set(diffs) == {"G1", "G5", "R1", "E1", "E5"}
    for sig, v in diffs.items():
        x = np.asarray(v)
        se = x.std(ddof=1) / math.sqrt(x.size)
        assert abs(x.mean()) < 3.0 * se + 0.1, (sig, x.mean(), se)
        assert np.sqrt(np.mean(x**2)) < 10.0, sig


@pytest.mark.shared_data
def test_pseudoranges_agree_with_gnss_lib_py() -> None:
    """gnss_lib_py's AndroidRawGnss on the Pixel 6 log (it uses the first epoch's FullBiasNanos, as GPS
    Measurement Tools does: ``bias='first'`` here, and leaves the inter-signal bias in) against ours, signal by
    signal. Two artefacts of gnss_lib_py 1.1 are taken out before comparing: it sums ``TimeNanos −
    FullBiasNanos`` (~1.4e18 ns) in float64, whose spacing there is 256 ns, so all its pseudoranges share one
    offset of up to ±38 m (here 55 ns, 16.49 m: a receiver clock term, harmless to a fix); and its GLONASS
    pseudoranges are a whole day (86,400 s × c) too long (the day is counted from one epoch's bias, the time
    of day from another's). After that: within 1 cm for all 897 signals with a pseudorange. gnss_lib_py is a
    test-only dependency (.ci/run installs it without its own pins, which do not fit ours)."""
    try:
        import pandas as pd

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pd.set_option("future.infer_string", False)  # gnss_lib_py 1.1 predates pandas 3's string dtype
            import gnss_lib_py as glp
        ok = True
    except Exception:
        ok = False
    need("gnsslib", ok, "gnss_lib_py is not installed (pip install --no-deps gnss-lib-py 'plotly<6' pynmea2)")
    path = require(PIXEL6 / "measurements" / "pixel6.txt")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nd = glp.AndroidRawGnss(input_path=str(path), filter_measurements=False)
    theirs, system = np.asarray(nd["raw_pr_m"], dtype=np.float64), np.asarray(nd["gnss_id"]).astype(str)
    raw = read_android_raw_epochs(path)
    ours = [r for ep in raw_pseudoranges(raw, bias="first", inter_signal_bias=False) for r in ep]
    assert len(ours) == theirs.size == 930
    use = np.array([r.reason is None for r in ours])
    d = np.array([r.pr_m for r in ours]) - theirs
    glo = system == "glonass"
    offset = float(np.median(d[use & ~glo]))
    assert abs(offset) < 0.5 * 256e-9 * CLIGHT_MPS  # half the float64 spacing at 1.4e18 ns
    day_m = 86_400.0 * CLIGHT_MPS
    resid = d - offset
    resid[glo] -= np.round(resid[glo] / day_m) * day_m
    assert use.sum() == 897 and np.abs(resid[use]).max() < 0.01


@pytest.mark.shared_data
def test_cli_converts_a_gnsslogger_log_with_nav(tmp_path: Path) -> None:
    from shadowmatch.cli import main
    from shadowmatch.core.obs.obsio import read_jsonl

    log = require(DATA / "android" / "google_decimeter_2021" / "Pixel4_GnssLog.txt")
    nav = require(DATA / "rinex" / "nav" / "brdc1350.20n")
    out = tmp_path / "p4.jsonl"
    assert main(["obs", "convert", str(log), "--nav", str(nav), "-o", str(out)]) == 0
    (e,) = read_jsonl(out)
    assert e.fix is not None and e.fix.source == "spp"
    assert sum(s.pr_corrected_m is not None for s in e.satellites) == 10


def test_rinex_table_round_trips_through_raw_json() -> None:
    """The fixture generator (tests/support/rawfixture.py) is exact: raw JSON back to pseudoranges and times."""
    from shadowmatch.core.gnss.obstable import ObsTable
    from shadowmatch.core.obs.rawgnss import RawEpoch, raw_table

    t = np.array([1240577061.0, 1240577062.003])
    obs = ObsTable(t, np.array([0, 0, 1, 1]), np.array(["G", "C", "G", "R"], dtype="<U1"), np.array([5, 7, 5, 3]),
                   np.array([2.1e7 + 0.123456, 3.7e7 + 0.5, 2.1000123e7, np.nan]), np.array([40.0, 33.0, 41.0, 30.0]),
                   np.array(["C1C", "C2I", "C1C", "C1C"], dtype="<U3"), doppler_hz=np.array([100.0, -5.0, 99.0, np.nan]))
    raw = [RawEpoch.model_validate_json(e.model_dump_json()) for e in table_to_raw_epochs(obs)]
    np.testing.assert_allclose(epoch_times_s(raw), t, rtol=0, atol=1e-9)
    back = raw_table(raw)
    assert back.sys.tolist() == ["G", "C", "G", "R"]
    np.testing.assert_allclose(back.pr_m[:3], obs.pr_m[:3], rtol=0, atol=1e-6)
    assert math.isnan(back.pr_m[3]) and back.cn0_dbhz[3] == 30.0  # tracked, no pseudorange
    np.testing.assert_allclose(back.doppler_hz[:3], obs.doppler_hz[:3], rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.shared_data
def test_hk_drive_through_the_api_as_raw_json_matches_the_cli_rinex_path(tmp_path: Path) -> None:
    """The TST drive's RINEX file as Android raw-measurement JSON (generated here from the RINEX table), sent
    epoch by epoch to ``POST /v1/match`` of a real server whose navigation data is a watched directory, and
    as one ``/v1/match/batch``: the same fixes as ``shadowmatch match`` on the RINEX file with the same
    calibration, single epoch (target: cross RMS within 0.1 m; measured: every fix within 3 mm)."""
    import httpx

    from shadowmatch.cli import main
    from shadowmatch.core.geodesy import geodetic_to_enu
    from shadowmatch.core.gnss.rinexobs import read_obs
    from shadowmatch.server.app import create_app
    from shadowmatch.server.launch import ThreadedServer
    from shadowmatch.server.settings import Settings

    obs_path = require(DRIVE / "COM3_190428_124409.obs")
    nav_files = [require(DRIVE / "hksc1180.19n"), require(DRIVE / "hksc1180.19b")]
    kml = require(DATA / "hk_tst" / "model" / "demo_HK_TST_fix.kml")
    pytest.importorskip("shadowmatch.worker.build")
    archive = tmp_path / "tst.pmtiles"
    assert main(["build", str(kml), "-o", str(archive), "-q"]) == 0
    cal = tmp_path / "cal.json"
    nav_args = ["--nav", *map(str, nav_files)]
    assert main(["fit-cn0", "--archive", str(archive), str(obs_path), *nav_args, "-o", str(cal), "-q"]) == 0
    ref_path = tmp_path / "rinex.jsonl"
    assert main(["match", "--archive", str(archive), str(obs_path), *nav_args, "--filter", "none", "--calibration",
                 str(cal), "--height-offset-m", "2.9", "-o", str(tmp_path / "rinex.csv"), "--jsonl", str(ref_path)]) == 0
    ref = {round(json.loads(ln)["gps_millis"]): json.loads(ln) for ln in ref_path.read_text().splitlines()}
    c = json.loads(cal.read_text())
    cfg = {k: c[k] for k in ("cn0_model", "p_untracked", "pr_sigma0_m", "pr_sigma_factors", "nlos_delay_m")}
    cfg |= {"filter": "none", "calibrate": "off", "height_offset_m": 2.9}

    raw = table_to_raw_epochs(read_obs(obs_path))
    assert len(raw) == 1760
    watched = tmp_path / "nav"
    watched.mkdir()
    (watched / nav_files[0].name).symlink_to(nav_files[0])
    app = create_app(Settings(archives=[f"tst={archive}"], nav=[str(watched)], nav_rescan_s=0.0, access_log=False))
    diffs, n_ok = [], 0
    with ThreadedServer(app) as srv, httpx.Client(base_url=srv.url, timeout=120) as http:
        assert http.get("/v1/nav").json()["files"][0]["systems"] == "G"
        (watched / nav_files[1].name).symlink_to(nav_files[1])  # the next file dropped in: used without a restart
        assert {f["systems"] for f in http.get("/v1/nav").json()["files"]} == {"G", "C"}
        fixes = []
        for e in raw[::4]:
            r = http.post("/v1/match", json={"raw": json.loads(e.model_dump_json(exclude_none=True)), "config": cfg})
            assert r.status_code == 200, r.text[:300]
            fixes.append(r.json())
        batch = raw[600:700]
        r = http.post("/v1/match/batch", json={"raw_epochs": [json.loads(e.model_dump_json(exclude_none=True))
                                                              for e in batch], "config": cfg})
        assert r.status_code == 200 and r.json()["n_epochs"] == 100
        fixes += r.json()["fixes"]
    for f in fixes:
        g = ref[round(f["gps_millis"])]
        assert f["ok"] == g["ok"], (f["utc"], f["reason"], g["reason"])
        if f["ok"]:
            n_ok += 1
            de, dn, _ = geodetic_to_enu(f["lat_deg"], f["lon_deg"], 0.0, g["lat_deg"], g["lon_deg"], 0.0)
            diffs.append(math.hypot(float(de), float(dn)))
    assert n_ok > 150
    assert math.sqrt(np.mean(np.square(diffs))) < 0.1 and max(diffs) < 0.1
