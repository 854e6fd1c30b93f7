"""Mutated KML, CityJSON and CityGML models through ``load_model``: a model, a counted skip or a
ModelError; never a raw traceback, a load over 5 s, or a building outside the plausible bounds."""

from __future__ import annotations

import logging

import pytest

from tests.support.fuzzing import corpus_citygml, corpus_cityjson, corpus_kml
from tests.support.mutate import check_fuzzer
from tests.worker.fuzz_models import FUZZERS

CORPORA = {"kml": corpus_kml, "cityjson": corpus_cityjson, "citygml": corpus_citygml}


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_mutated_models_fail_cleanly(name: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)
    check_fuzzer(name, FUZZERS[name], CORPORA[name], n=200)
