"""Android GnssLogger reader, format detection, JSON Lines round trip, read_observations, CLI."""

from __future__ import annotations

import json

import pytest

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.android import read_android, read_android_raw
from shadowmatch.core.obs.nmea import read_nmea
from shadowmatch.core.obs.observations import Constellation, ReadStats
from shadowmatch.core.obs.obsio import detect_format, read_jsonl, read_observations, write_jsonl
from tests.conftest import require
from tests.support.datafiles import DATA, data_files, ids

ANDROID_FILES = data_files("android")


@pytest.mark.parametrize("path", ANDROID_FILES, ids=ids(ANDROID_FILES))
def test_every_android_folder_file_is_read_or_rejected_clearly(path) -> None:
    try:
        fmt = detect_format(path)
    except ObservationError as exc:
        assert path.name in str(exc) and "unrecognised observation format" in str(exc)
        assert path.suffix == ".csv"  # derived / ground-truth tables, not observation logs
        return
    if fmt == "android":
        st = ReadStats()
        eps = read_android(path, stats=st)
        assert eps and st.epochs == len(eps)
    elif fmt == "nmea":
        assert read_nmea(path)
    else:
        assert fmt == "rinex"
        with pytest.raises(ObservationError, match="needs navigation data"):
            read_observations(path)  # no navigation file given


def test_pixel4_status_epoch() -> None:
    path = require(DATA / "android" / "google_decimeter_2021" / "Pixel4_GnssLog.txt")
    st = ReadStats()
    (e,) = read_android(path, stats=st)
    assert len(e.satellites) == 14
    assert {s.constellation for s in e.satellites} >= {Constellation.GALILEO}
    assert all(s.signal is not None for s in e.satellites)
    assert st.skipped.get("bad_field") == 1  # the corrupted "-29co.199999" Fix line
    assert len(read_android_raw(path)) == 29


def test_pixel6_fix_only_log() -> None:
    path = require(DATA / "android" / "android" / "measurements" / "pixel6.txt")
    eps = read_android(path)
    assert eps and all(e.fix is not None and not e.satellites for e in eps)
    assert all(e.fix.accuracy_m and e.fix.accuracy_m > 0 for e in eps if e.fix)


def test_android_status_versions(tmp_path) -> None:
    # v1-style file with no header comment (default column order), a C/N0 0 signal, a QZSS svid.
    p = tmp_path / "gnss_log.txt"
    p.write_text(
        "Status,1600000000000,3,0,1,5,1575420030,40.0,120.0,45.0,1,1,1\n"
        "Status,1600000000000,3,1,4,194,1575420030,0.0,200.0,30.0,0,1,0\n"
        "Status,1600000000000,3,2,3,99,1602000000,20.0,10.0,10.0,0,1,0\n"
        "Fix,GPS,22.3,114.17,10.0,0,3.5,0,1600000000500,0,0\n"
        "Status,1600000001000,1,0,6,11,1176450050,33.0,90.0,60.0,1,1,1\n"
        "Bogus,1,2\n"
    )
    st = ReadStats()
    e1, e2 = read_android(p, stats=st)
    assert [s.sat_id for s in e1.satellites] == ["G05", "J02"]
    assert e1.satellites[1].tracked is False and e1.fix is not None and e1.fix.accuracy_m == 3.5
    assert e2.satellites[0].signal == "5Q" and e2.fix is not None  # Fix 0.5 s away
    assert st.skipped == {"sat_without_position": 1, "unknown_record": 1}


def test_android_absurd_times_and_repeated_fixes(tmp_path) -> None:
    """Regression: an infinite or out-of-range time raised a raw OverflowError (int(inf),
    datetime.fromtimestamp(1e20)); a repeated Fix line of a fix-only log made two epochs with one UTC."""
    p = tmp_path / "gnss_log.txt"
    p.write_text(
        "Status,inf,1,0,1,5,1575420030,40.0,120.0,45.0,1,1,1\n"
        "Status,1e20,1,0,1,5,1575420030,40.0,120.0,45.0,1,1,1\n"
        "Fix,GPS,22.3,114.17,10.0,0,3.5,0,-1e30,0,0\n"
        "Fix,GPS,22.3,114.17,10.0,0,3.5,0,1600000000500,0,0\n"
        "Fix,GPS,22.3,114.17,10.0,0,3.5,0,1600000000500,0,0\n"
        "Fix,GPS,22.3,114.17,10.0,0,3.5,0,1600000001500,0,0\n"
    )
    st = ReadStats()
    eps = read_android(p, stats=st)
    assert len(eps) == 2 and len({e.utc for e in eps}) == 2
    assert st.skipped == {"bad_field": 3, "repeated_fix": 1}


def test_android_without_records_is_rejected(tmp_path) -> None:
    p = tmp_path / "empty_log.txt"
    p.write_text("# Header Description:\n# Version: v3.0\nAccel,1,2,3,4,5\n")
    with pytest.raises(ObservationError, match="no Status or Fix records"):
        read_android(p)


def test_jsonl_round_trip(tmp_path) -> None:
    path = require(DATA / "nmea" / "MTV.Local1.ublox-F9K.20200206-181434.nmea")
    eps = read_nmea(path)[:50]
    out = tmp_path / "e.jsonl"
    assert write_jsonl(eps, out) == 50
    assert detect_format(out) == "jsonl"
    back = read_jsonl(out)
    assert back == eps
    first = json.loads(out.read_text().splitlines()[0])
    assert set(first) == {"utc", "gps_millis", "satellites", "fix", "source", "velocity_enu_mps", "velocity_sigma_mps"}
    assert read_observations(out) == eps


def test_jsonl_bad_line_names_file_and_line(tmp_path) -> None:
    p = tmp_path / "bad.jsonl"
    p.write_text('{"utc": "2020-06-03T03:00:00Z", "satellites": []}\n{"utc": "2020-06-03T03:00:01Z", '
                 '"satellites": [{"constellation": "G", "prn": 5, "az_deg": 400, "el_deg": 3, "tracked": true}]}\n')
    with pytest.raises(ObservationError, match=r"bad.jsonl line 2: .*az_deg"):
        read_jsonl(p)
    st = ReadStats()
    assert len(read_jsonl(p, strict=False, stats=st)) == 1 and st.skipped == {"bad_epoch": 1}


def test_unknown_and_missing_files(tmp_path) -> None:
    p = tmp_path / "x.bin"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(ObservationError, match="unrecognised"):
        read_observations(p)
    with pytest.raises(ObservationError, match="no such file"):
        read_observations(tmp_path / "nope.nmea")
    with pytest.raises(ObservationError, match="unknown format"):
        read_observations(p, format="ubx")
