"""NMEA 0183 reader: every real log, malformed input, talkers, signal ids, both engines."""

from __future__ import annotations

import itertools
import random
from datetime import UTC, date, datetime

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.nmea import nmea_sat, parse_nmea_lines, read_nmea
from shadowmatch.core.obs.observations import Constellation, ReadStats
from tests.conftest import require
from tests.support.datafiles import DATA, data_files, ids

NMEA_FILES = [p for p in data_files("nmea")] + [p for p in data_files("android") if p.suffix == ".nmea"]


def _ck(body: str) -> str:
    x = 0
    for c in body.encode():
        x ^= c
    return f"${body}*{x:02X}"


GOOD = [
    _ck("GPRMC,120000.00,A,2217.99492,N,11410.66244,E,0.0,,030620,,,A"),
    _ck("GPGGA,120000.00,2217.99492,N,11410.66244,E,1,08,1.2,5.0,M,-2.0,M,,"),
    _ck("GPGSV,2,1,05,01,40,090,45,03,20,180,,07,70,270,38,08,05,010,22"),
    _ck("GPGSV,2,2,05,11,15,300,30"),
    _ck("GLGSV,1,1,02,65,30,045,40,66,10,135,"),
    _ck("GAGSV,1,1,01,05,50,200,41,7"),
    _ck("GBGSV,1,1,01,27,76,202,47,1"),
]


def test_minimal_epoch_talkers_and_untracked() -> None:
    st_ = ReadStats()
    (e,) = parse_nmea_lines(GOOD, stats=st_)
    assert e.utc == datetime(2020, 6, 3, 12, 0, tzinfo=UTC)
    assert e.fix is not None and e.fix.source == "nmea"
    assert e.fix.h_m == pytest.approx(3.0)  # altitude + geoid separation: ellipsoidal
    assert e.fix.accuracy_m == pytest.approx(1.2 * 5.0)
    by = {s.sat_id: s for s in e.satellites}
    assert set(by) == {"G01", "G03", "G07", "G08", "G11", "R01", "R02", "E05", "C27"}
    assert not by["G03"].tracked and by["G03"].cn0_dbhz is None
    assert by["R02"].tracked is False and by["R01"].cn0_dbhz == 40
    assert by["E05"].signal == "1C" and by["C27"].signal == "2I"  # NMEA 4.10 signal ids
    assert by["G01"].signal is None  # pre-4.10 GSV: no signal id
    assert st_.n_skipped == 0 and st_.records == len(GOOD)


def test_malformed_lines_are_skipped_and_counted() -> None:
    bad = [
        GOOD[0][:-2] + "00",  # wrong checksum
        GOOD[1][:30],  # truncated, no checksum
        "\x00\xff\x13garbage\x9c",  # binary garbage
        _ck("GPXYZ,1,2,3"),  # unknown sentence
        _ck("PUBX,00,1,2"),  # proprietary
        _ck("GPGGA,12x000.00,,,,,1,,,,,,,,"),  # unparsable field
        "",
    ]
    st_ = ReadStats()
    eps = parse_nmea_lines(GOOD + bad, stats=st_)
    assert len(eps) == 1
    assert st_.skipped == {"bad_checksum": 1, "truncated": 1, "garbage": 1, "unknown_sentence": 2, "bad_field": 1}
    assert st_.lines == len(GOOD) + len(bad)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.binary(max_size=120), max_size=30))
def test_random_bytes_never_crash(lines: list[bytes]) -> None:
    st_ = ReadStats()
    try:
        parse_nmea_lines(lines, stats=st_, date=date(2020, 1, 1))
    except ObservationError:
        pytest.fail("with a date given, garbage must be skipped, not raised")
    assert st_.lines == len(lines)


def test_mutated_real_lines_never_crash() -> None:
    rng = random.Random(4)
    lines = list(GOOD) * 20
    out = []
    for ln in lines:
        b = bytearray(ln.encode())
        for _ in range(rng.randint(0, 3)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        out.append(bytes(b[: rng.randint(1, len(b))]) if rng.random() < 0.2 else bytes(b))
    st_ = ReadStats()
    parse_nmea_lines(out, stats=st_, date=date(2020, 6, 3))
    assert st_.n_skipped > 0


def test_no_date_is_rejected_with_message_then_read_with_date() -> None:
    lines = [GOOD[1], GOOD[2]]
    with pytest.raises(ObservationError, match="no date"):
        parse_nmea_lines(lines, source="x.nmea")
    (e,) = parse_nmea_lines(lines, date=date(2020, 6, 3))
    assert e.utc.date() == date(2020, 6, 3)


def test_nmea_sat_ranges() -> None:
    assert nmea_sat("GP", 5) == (Constellation.GPS, 5)
    assert nmea_sat("GP", 70) == (Constellation.GLONASS, 6)
    assert nmea_sat("GP", 40) == (Constellation.SBAS, 127)
    assert nmea_sat("GN", 305) == (Constellation.GALILEO, 5)
    assert nmea_sat("GB", 401) == (Constellation.BEIDOU, 1)
    assert nmea_sat("GQ", 194) == (Constellation.QZSS, 2)
    assert nmea_sat("GL", 97) is None


@pytest.mark.parametrize("path", NMEA_FILES, ids=ids(NMEA_FILES))
def test_every_nmea_file_is_read_or_rejected_clearly(path) -> None:
    st_ = ReadStats()
    try:
        eps = read_nmea(path, stats=st_)
    except ObservationError as exc:
        assert path.name in str(exc) and "date" in str(exc)
        eps = read_nmea(path, stats=ReadStats(), date=date(2020, 1, 1), check_checksum=False)
        assert eps, f"{path}: no epochs even with a date"
        return
    assert st_.lines == len(path.read_bytes().splitlines())
    assert st_.records + st_.n_skipped >= st_.lines - sum(1 for ln in path.read_bytes().splitlines() if not ln.strip())
    for e in eps:
        for s in e.satellites:
            assert 0 <= s.az_deg < 360 and -90 <= s.el_deg <= 90
            assert (s.cn0_dbhz is not None) == s.tracked


@pytest.mark.parametrize("path", [p for p in NMEA_FILES if p.stat().st_size < 300_000 and p.name != "pygpsdata-nmeafoo2.log"],
                         ids=ids([p for p in NMEA_FILES if p.stat().st_size < 300_000 and p.name != "pygpsdata-nmeafoo2.log"]))
def test_fast_engine_matches_pynmeagps(path) -> None:
    def run(engine: str):
        try:
            return read_nmea(path, engine=engine, date=date(2020, 1, 1))
        except ObservationError as exc:
            return str(exc)

    a, b = run("fast"), run("pynmeagps")
    if isinstance(a, str) or isinstance(b, str):
        assert a == b
        return
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x.utc, x.satellites) == (y.utc, y.satellites)
        assert (x.fix is None) == (y.fix is None)
        if x.fix is not None and y.fix is not None:  # pynmeagps rounds lat/lon to 1e-10 deg
            assert x.fix.lat_deg == pytest.approx(y.fix.lat_deg, abs=1e-8)
            assert x.fix.lon_deg == pytest.approx(y.fix.lon_deg, abs=1e-8)
            assert (x.fix.h_m, x.fix.accuracy_m, x.fix.cov_en_m2) == (y.fix.h_m, y.fix.accuracy_m, y.fix.cov_en_m2)


def test_f9k_log() -> None:
    path = require(DATA / "nmea" / "MTV.Local1.ublox-F9K.20200206-181434.nmea")
    st_ = ReadStats()
    eps = read_nmea(path, stats=st_)
    assert len(eps) == 1653
    assert st_.skipped.get("bad_checksum", 0) < 20
    e = eps[0]
    consts = {s.constellation for s in e.satellites}
    assert consts == {Constellation.GPS, Constellation.GLONASS, Constellation.GALILEO, Constellation.BEIDOU}
    sigs = {(s.constellation, s.signal) for s in e.satellites}
    assert (Constellation.GPS, "2L") in sigs and (Constellation.GALILEO, "7Q") in sigs
    assert any(not s.tracked for s in e.satellites)
    assert e.fix is not None and e.fix.lat_deg == pytest.approx(37.4264, abs=1e-3)
    assert all(b.gps_millis > a.gps_millis for a, b in itertools.pairwise(eps))


def test_span_log_rmc_checksums_are_wrong() -> None:
    """The SPAN truth log alternates GGA and RMC; the GGA checksums are valid, every RMC checksum is wrong:
    by default the RMCs (and the date they carry) are skipped, so the log has no date (docs/gnss.md)."""
    path = require(DATA / "nmea" / "MTV.Local1.SPAN.20200206-181434.gga")
    with pytest.raises(ObservationError, match="no date"):
        read_nmea(path)
    stats = ReadStats()
    by_date = read_nmea(path, date=date(2020, 2, 7), stats=stats)  # the GGAs alone, with the date given
    assert stats.skipped == {"bad_checksum": 1748} and stats.records == 1748
    stats = ReadStats()
    unchecked = read_nmea(path, check_checksum=False, stats=stats)  # the RMCs read: their date is used
    assert stats.skipped == {} and stats.records == 3496
    assert len(by_date) == len(unchecked) == 1748 and all(e.fix is not None for e in unchecked)
    assert [e.utc for e in by_date] == [e.utc for e in unchecked]
    assert unchecked[0].utc.date() == date(2020, 2, 7)


def test_reordered_sentences_give_one_epoch_per_instant() -> None:
    """Regression: sentences out of order (a late RMC after the next second's GGA, a shuffled block)
    used to open a second epoch with the same UTC; now they join the first epoch of that instant."""
    second = [ln.replace("120000.00", "120001.00") for ln in GOOD[:2]]
    second = [_ck(ln[1:-3]) for ln in second]
    lines = [GOOD[1], *GOOD[2:], second[1], GOOD[0], second[0]]  # RMC of 12:00:00 arrives after 12:00:01's GGA
    st_ = ReadStats()
    eps = parse_nmea_lines(lines, stats=st_)
    utcs = [e.utc for e in eps]
    assert len(utcs) == len(set(utcs)) == 2
    first = eps[0]
    assert first.utc == datetime(2020, 6, 3, 12, 0, tzinfo=UTC)
    assert first.fix is not None and first.fix.accuracy_m == pytest.approx(6.0)  # GGA's fix kept
    assert {s.sat_id for s in first.satellites} >= {"G01", "R01", "C27"}
    assert st_.skipped.get("out_of_order") == 2  # 12:00:00 and 12:00:01 each reopened once
    rng = random.Random(7)
    for _ in range(50):
        block = [*GOOD, *second, *GOOD[2:]]
        rng.shuffle(block)
        eps = parse_nmea_lines(block, date=date(2020, 6, 3))
        assert len({e.utc for e in eps}) == len(eps)
