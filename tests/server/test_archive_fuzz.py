"""Fuzzing archives: a PMTiles mutation corpus (bit flips in the header, directories, metadata and tiles;
truncations) through the reader, ``shadowmatch inspect --verify`` and the server. Each mutant gives a clean
result or the project's own error, never a raw traceback, never a hang over 5 s
(``tests/server/archive_fuzz.py``; ``benchmarks/fuzz.py`` runs a larger corpus).

Bounded for CI: 150 flips and 30 truncations with a fixed seed (~10 s); inspect and the server on every
third mutant (they cost ~50 ms each, the reader ~7 ms).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from .archive_fuzz import run_corpus
from .conftest import make_test_archive


@pytest.mark.slow
def test_archive_mutants_give_clean_results_or_our_errors(tmp_path: Path) -> None:
    archive = make_test_archive(tmp_path / "street.pmtiles")
    res = run_corpus(archive, n_flips=150, n_truncations=30, seed=20261217, serve_every=3, inspect_every=3)
    assert res.n_inputs == 180
    assert not res.failures, "\n".join(map(str, res.failures[:10]))
    reader = res.outcomes["reader"]
    # the corpus reaches every part: refused archives, corrupt tiles found, and mutants that still read cleanly
    assert reader["archive_error"] > 30 and reader["tile_error"] > 10 and reader["clean"] > 0, reader
    assert res.slowest_s < 5.0
