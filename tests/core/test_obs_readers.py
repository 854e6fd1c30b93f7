"""The observation-reader registry (shadowmatch.core.obs.readers): every reader follows the protocol, detection
and reading go through the registry, and a file no reader recognises gets an error naming the readable formats."""

from __future__ import annotations

import pytest

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.core.obs.obsio import detect_format, is_navigation_file, read_observations, write_jsonl
from shadowmatch.core.obs.readers import READERS, ObservationReader
from tests.conftest import require
from tests.support.datafiles import DATA
from tests.support.fakereader import FakeReader


def test_every_reader_follows_the_protocol() -> None:
    assert list(READERS) == ["rinex", "jsonl", "android", "nmea"]
    for name, r in READERS.items():
        assert isinstance(r, ObservationReader)
        assert r.name == name and r.title
        assert r.uses_nav or not r.needs_nav  # a reader that needs navigation data uses it
        assert isinstance(r.options, frozenset)


SAMPLES = {
    "nmea": ("nmea", "MTV.Local1.ublox-F9K.20200206-181434.nmea"),
    "android": ("android", "google_decimeter_2021", "Pixel4_GnssLog.txt"),
    "rinex": ("rinex", "georinex", "demo.10o"),
    "rinex gzip": ("rinex", "georinex", "CEDA00USA_R_20182100000_23H_15S_MO.rnx.gz"),
    "rinex hatanaka": ("rinex", "georinex", "P43300USA_R_20190012056_17M_15S_MO.crx"),
}


@pytest.mark.parametrize("sample", sorted(SAMPLES))
def test_detection_of_a_sample_of_each_format(sample: str) -> None:
    path = require(DATA.joinpath(*SAMPLES[sample]))
    assert detect_format(path) == sample.split()[0]
    assert not is_navigation_file(path)


def test_detection_of_json_lines(tmp_path) -> None:
    from datetime import UTC, datetime

    p = tmp_path / "e.txt"
    write_jsonl([Epoch(utc=datetime(2024, 1, 1, tzinfo=UTC))], p)
    assert detect_format(p) == "jsonl" and READERS["jsonl"].sniff(p.read_bytes(), p)


def test_navigation_files_are_recognised_not_read_as_observations() -> None:
    nav = require(DATA / "rinex" / "georinex" / "demo.10n")
    assert is_navigation_file(nav)
    with pytest.raises(ObservationError, match="RINEX navigation file, not observations"):
        detect_format(nav)
    with pytest.raises(ObservationError, match="only navigation files given"):
        read_observations([nav])


def test_an_unsupported_format_names_the_readable_ones(tmp_path) -> None:
    p = tmp_path / "log.ubx"
    p.write_bytes(b"\xb5b\x01\x07" + bytes(range(200)))
    with pytest.raises(ObservationError) as exc:
        read_observations(p)
    msg = str(exc.value)
    assert str(p) in msg and "unrecognised observation format" in msg and "readable formats:" in msg
    for r in READERS.values():
        assert f"{r.name} ({r.title})" in msg
    with pytest.raises(ObservationError, match="unknown format 'ubx'; valid: rinex, jsonl, android, nmea"):
        read_observations(p, format="ubx")
    with pytest.raises(TypeError, match="unknown reader options"):
        read_observations(p, min_el=5.0)




def test_one_registry_entry_makes_a_format_readable(tmp_path, monkeypatch) -> None:
    p = tmp_path / "x.fake"
    p.write_text("FAKE 1700000001\nFAKE 1700000000\n")
    with pytest.raises(ObservationError, match="unrecognised"):
        detect_format(p)
    monkeypatch.setitem(READERS, "fake", FakeReader())
    assert detect_format(p) == "fake"
    st = ReadStats()
    eps = read_observations([p], stats=st)
    assert [e.utc.timestamp() for e in eps] == [1700000000, 1700000001] and st.epochs == 2  # sorted by time
    assert len(read_observations(p, format="fake")) == 2
    other = tmp_path / "y.bin"
    other.write_bytes(b"\x00" * 10)
    with pytest.raises(ObservationError, match=r"fake \(the test's fake format\)"):
        detect_format(other)


def test_a_format_that_needs_navigation_data_says_so() -> None:
    obs = require(DATA / "rinex" / "georinex" / "14601736.18o")
    with pytest.raises(ObservationError, match="needs navigation data"):
        read_observations(obs)
    eps = read_observations([obs, obs.with_suffix(".18n")])  # the navigation file among the inputs
    assert eps and eps[0].fix is not None
    assert read_observations([obs], "rinex", nav=[obs.with_suffix(".18n")]) == eps
