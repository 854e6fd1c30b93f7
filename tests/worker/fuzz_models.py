"""The model fuzzers: KML, CityJSON and CityGML (corpora of :mod:`tests.support.fuzzing`) through the
worker's ``load_model``: no raw error, no hang, no implausible building."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.support.fuzzing import (
    CITYJSON_CRS,
    MODEL_MUTATORS,
    corpus_citygml,
    corpus_cityjson,
    corpus_kml,
    implausible,
)
from tests.support.mutate import FuzzTally, mutants, run_case

__all__ = ["FUZZERS", "fuzz_citygml", "fuzz_cityjson", "fuzz_kml"]


def _model_fuzz(tally: FuzzTally, corpus: dict[str, bytes], n: int, seed: int, suffix: str,
                kwargs: Callable[[str], dict[str, Any]]) -> FuzzTally:
    from shadowmatch.worker.loaders import load_model

    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, data, ops) in enumerate(mutants(corpus, n, seed, MODEL_MUTATORS)):
            p = Path(tmp) / f"m{i}{suffix}"
            p.write_bytes(data)
            r = run_case(lambda p=p, kw=kwargs(name): load_model(p, **kw),
                         skipped=lambda m: bool(m.skipped), check=implausible)
            tally.add(r, f"{name} {'+'.join(ops)}")
            p.unlink()
    return tally


def fuzz_kml(n: int = 300, seed: int = 5) -> FuzzTally:
    """KML models through ``load_model``: no raw error, no hang, no implausible building."""
    return _model_fuzz(FuzzTally("kml"), corpus_kml(), n, seed, ".kml", lambda _name: {})


def fuzz_cityjson(n: int = 300, seed: int = 6) -> FuzzTally:
    """CityJSON models through ``load_model`` (with ``crs=`` for the files that declare none)."""
    return _model_fuzz(FuzzTally("cityjson"), corpus_cityjson(), n, seed, ".json",
                       lambda name: {"crs": CITYJSON_CRS.get(name)})


def fuzz_citygml(n: int = 300, seed: int = 7) -> FuzzTally:
    """CityGML models (written from the CityJSON samples) through ``load_model``."""
    return _model_fuzz(FuzzTally("citygml"), corpus_citygml(), n, seed, ".gml", lambda _name: {})


FUZZERS: dict[str, Callable[..., FuzzTally]] = {"kml": fuzz_kml, "cityjson": fuzz_cityjson, "citygml": fuzz_citygml}
"""The worker's input fuzzers by name: ``fn(n, seed) -> FuzzTally``."""
