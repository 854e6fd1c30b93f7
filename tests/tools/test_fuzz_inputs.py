"""Mutated RINEX 2/3 observation and navigation files through the reader and SPP: a clean result, a
counted skip or the project's own error; never a raw traceback, a call over 5 s, or a fix that the
corruption moved by kilometres while its covariance claims metres."""

from __future__ import annotations

import logging

import pytest

from tests.support.fuzzing import corpus_rinex_nav, corpus_rinex_obs
from tests.support.mutate import check_fuzzer
from tests.tools.fuzz_rinex import FUZZERS

CORPORA = {"rinex_obs": corpus_rinex_obs, "rinex_nav": corpus_rinex_nav}


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_mutated_rinex_fails_cleanly(name: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)
    check_fuzzer(name, FUZZERS[name], CORPORA[name], n=120, reached=("ok",))
