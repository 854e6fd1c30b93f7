"""Mutated NMEA and GnssLogger logs (bit flips, truncation, shuffled lines, absurd numbers, ...): each
gives a clean result, a counted skip or the project's own error; never a raw traceback, a call over
5 s or two epochs at one instant."""

from __future__ import annotations

import logging

import pytest

from tests.support.fuzzing import FUZZERS, corpus_android, corpus_nmea
from tests.support.mutate import check_fuzzer

CORPORA = {"nmea": corpus_nmea, "android": corpus_android}


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_mutated_logs_fail_cleanly(name: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)
    check_fuzzer(name, FUZZERS[name], CORPORA[name], n=250)
