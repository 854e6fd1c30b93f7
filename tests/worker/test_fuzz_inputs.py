"""Mutated KML, CityJSON and CityGML models through ``load_model``: a model, a counted skip or a
ModelError; never a raw traceback, a load over 5 s, or a building outside the plausible bounds."""

from __future__ import annotations

import logging

import pytest

from tests.support.fuzzing import corpus_citygml, corpus_cityjson, corpus_kml
from tests.worker.fuzz_models import FUZZERS

CORPORA = {"kml": corpus_kml, "cityjson": corpus_cityjson, "citygml": corpus_citygml}


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_mutated_models_fail_cleanly(name: str, caplog: pytest.LogCaptureFixture) -> None:
    if not CORPORA[name]():
        pytest.skip(f"no {name} models in the shared data")
    caplog.set_level(logging.ERROR)
    tally = FUZZERS[name](n=200)
    assert tally.tried == 200
    assert tally.failures == {}, tally.summary()
    assert tally.kinds["ok"] + tally.kinds["skip"] > 0, tally.summary()
