"""Mutated RINEX 2/3 observation and navigation files through the reader and SPP: a clean result, a
counted skip or the project's own error; never a raw traceback, a call over 5 s, or a fix that the
corruption moved by kilometres while its covariance claims metres."""

from __future__ import annotations

import logging

import pytest

from tests.support.fuzzing import corpus_rinex_nav, corpus_rinex_obs
from tests.tools.fuzz_rinex import FUZZERS

CORPORA = {"rinex_obs": corpus_rinex_obs, "rinex_nav": corpus_rinex_nav}


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_mutated_rinex_fails_cleanly(name: str, caplog: pytest.LogCaptureFixture) -> None:
    if not CORPORA[name]():
        pytest.skip(f"no {name} files in the shared data")
    caplog.set_level(logging.ERROR)
    tally = FUZZERS[name](n=120)
    assert tally.tried == 120
    assert tally.failures == {}, tally.summary()
    assert tally.kinds["ok"] > 0, tally.summary()
