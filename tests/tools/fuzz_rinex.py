"""The RINEX fuzzers: RINEX 2/3 observation and navigation files (corpora of
:mod:`tests.support.fuzzing`) through the tools' RINEX reader and SPP."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.support.fuzzing import NAV_SETS, corpus_rinex_nav, corpus_rinex_obs, km_off
from tests.support.mutate import FuzzTally, mutants, run_case

__all__ = ["FUZZERS", "fuzz_rinex_nav", "fuzz_rinex_obs"]


_REF_CACHE: dict[str, dict[int, tuple[float, float]]] = {}


def _reference_fixes(name: str, obs: Path, navs: list[Path]) -> dict[int, tuple[float, float]]:
    """The unmutated seed's fixes by GPS millisecond (cached)."""
    from shadowmatch.core.obs.readers.rinex import rinex_epochs

    if name not in _REF_CACHE:
        eps = rinex_epochs(obs, navs) if navs else []
        _REF_CACHE[name] = {int(e.gps_millis): (e.fix.lat_deg, e.fix.lon_deg) for e in eps
                            if e.fix is not None and e.gps_millis is not None}
    return _REF_CACHE[name]


def _rinex_call(obs: Path, navs: list[Path]) -> Callable[[], Any]:
    from shadowmatch.core.gnss.rinexobs import read_obs
    from shadowmatch.core.obs.observations import ReadStats
    from shadowmatch.core.obs.readers.rinex import rinex_epochs

    st = ReadStats()

    def call() -> Any:
        if navs:
            return rinex_epochs(obs, navs, stats=st), st
        return read_obs(obs), st
    return call


def _rinex_skipped(v: Any) -> bool:
    res, st = v
    return st.n_skipped > 0 or getattr(res, "n_skipped", 0) > 0


def fuzz_rinex_obs(n: int = 300, seed: int = 3) -> FuzzTally:
    """RINEX 2/3 observation files through the RINEX reader and SPP (with their navigation files): a
    clean result, a counted skip or the project's error, and no fix moved by kilometres that claims
    metres."""
    tally = FuzzTally("rinex_obs")
    corpus = corpus_rinex_obs()
    with tempfile.TemporaryDirectory() as tmp:
        seeds: dict[str, bytes] = {}
        for name, (data, navs) in corpus.items():
            sp = Path(tmp) / f"seed-{name}"
            sp.write_bytes(data)
            _reference_fixes(name, sp, navs)
            seeds[name] = data
        p = Path(tmp) / "mutant.obs"
        for name, data, ops in mutants(seeds, n, seed):
            p.write_bytes(data)
            navs = corpus[name][1]
            ref = _REF_CACHE[name]
            r = run_case(_rinex_call(p, navs), skipped=_rinex_skipped,
                         check=lambda v, ref=ref: km_off(v[0], ref) if isinstance(v[0], list) else None)
            tally.add(r, f"{name} {'+'.join(ops)}")
    return tally


def fuzz_rinex_nav(n: int = 300, seed: int = 4) -> FuzzTally:
    """RINEX 2/3 navigation files: read alone, or with their observation file through SPP (no fix moved by
    kilometres that claims metres)."""
    from shadowmatch.core.gnss.navdata import read_nav

    tally = FuzzTally("rinex_nav")
    obs_corpus = corpus_rinex_obs()
    with tempfile.TemporaryDirectory() as tmp:
        obs_paths: dict[str, tuple[Path, list[Path]]] = {}
        for name, (data, navs) in obs_corpus.items():
            sp = Path(tmp) / f"seed-{name}"
            sp.write_bytes(data)
            obs_paths[name] = (sp, navs)
            _reference_fixes(name, sp, navs)
        for name, data, ops in mutants(corpus_rinex_nav(), n, seed):
            p = Path(tmp) / f"mutant-{name}"
            p.write_bytes(data)
            obs_name = NAV_SETS[name][1]
            if obs_name is None or obs_name not in obs_paths:
                r = run_case(lambda p=p: read_nav(p))
            else:
                obs, navs = obs_paths[obs_name]
                navs = [p if x.name == name else x for x in navs]
                ref = _REF_CACHE[obs_name]
                r = run_case(_rinex_call(obs, navs), skipped=_rinex_skipped,
                             check=lambda v, ref=ref: km_off(v[0], ref))
            tally.add(r, f"{name} {'+'.join(ops)}")
            p.unlink()
    return tally


FUZZERS: dict[str, Callable[..., FuzzTally]] = {"rinex_obs": fuzz_rinex_obs, "rinex_nav": fuzz_rinex_nav}
"""The tools' input fuzzers by name: ``fn(n, seed) -> FuzzTally``."""
