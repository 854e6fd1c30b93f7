"""Mutated NMEA and GnssLogger logs (bit flips, truncation, shuffled lines, absurd numbers, ...): each
gives a clean result, a counted skip or the project's own error; never a raw traceback, a call over
5 s or two epochs at one instant."""

from __future__ import annotations

import logging

import pytest

from tests.support.fuzzing import FUZZERS, corpus_android, corpus_nmea

CORPORA = {"nmea": corpus_nmea, "android": corpus_android}


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_mutated_logs_fail_cleanly(name: str, caplog: pytest.LogCaptureFixture) -> None:
    if not CORPORA[name]():
        pytest.skip(f"no {name} recordings in the shared data")
    caplog.set_level(logging.ERROR)
    tally = FUZZERS[name](n=250)
    assert tally.tried == 250
    assert tally.failures == {}, tally.summary()
    assert tally.kinds["ok"] + tally.kinds["skip"] > 0, tally.summary()  # the corpus reaches the reader
