"""A PMTiles mutation corpus, and what must hold for each mutant: read by the reader, by ``shadowmatch
inspect --verify`` and by the server, it gives a clean result or the project's own error (an
:class:`~shadowmatch.core.errors.ArchiveError` naming the file, a :class:`TileFormatError` for a tile, a 503
from ``/readyz``, a 500 ``archive_error``), never another exception and never a hang over
:data:`TIME_LIMIT_S`.

Used by ``tests/server/test_archive_fuzz.py`` (a bounded corpus, fixed seed) and ``benchmarks/fuzz.py``
(a larger one): :func:`run_corpus` returns the counts by outcome and the failures.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import random
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.support.mutate import Hang, time_limit

__all__ = ["TIME_LIMIT_S", "CorpusResult", "mutants", "run_corpus"]

TIME_LIMIT_S = 5.0
"""Longest any one check of one mutant may take."""


def _sections(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of the header, root directory, metadata and leaf directories: where a flip matters most."""
    from pmtiles.tile import deserialize_header

    h = deserialize_header(data[:127])
    out = [(0, 127)]
    for off, n in ((h["root_offset"], h["root_length"]), (h["metadata_offset"], h["metadata_length"]),
                   (h["leaf_directory_offset"], h["leaf_directory_length"])):
        if n:
            out.append((off, off + n))
    return out


def mutants(data: bytes, *, n_flips: int, n_truncations: int, seed: int) -> Iterator[tuple[str, bytes]]:
    """``(label, bytes)`` of mutants of an archive: ``n_flips`` single bit flips (two in three inside the
    header, the directories and the metadata, the rest anywhere), ``n_truncations`` truncations (at each
    section boundary and at random lengths)."""
    rng = random.Random(seed)
    secs = _sections(data)
    for _ in range(n_flips):
        if rng.random() < 2 / 3:
            a, b = rng.choice(secs)
            pos = rng.randrange(a, b)
        else:
            pos = rng.randrange(len(data))
        bit = rng.randrange(8)
        m = bytearray(data)
        m[pos] ^= 1 << bit
        yield f"flip byte {pos} bit {bit}", bytes(m)
    cuts = sorted({0, 1, 7, 126, 127, *(c for a, b in secs for c in (a, b - 1, b)), len(data) - 1})
    cuts = [c for c in cuts if 0 <= c < len(data)]
    while len(cuts) < n_truncations:
        cuts.append(rng.randrange(len(data)))
    for c in cuts[:n_truncations]:
        yield f"truncate to {c} bytes", data[:c]


# --- the checks: each returns its outcome ("clean" or the project's own error), or raises ---------------


def check_reader(path: Path) -> str:
    """Open, list, read and decode every tile."""
    from shadowmatch.core.errors import ArchiveError, TileFormatError
    from shadowmatch.core.tiles.archive import ArchiveReader

    try:
        r = ArchiveReader(path, cache_tiles=2)
    except ArchiveError as exc:
        assert str(path) in str(exc), f"the archive error does not name the file: {exc}"
        return "archive_error"
    with r:
        bad = 0
        for t in r.tile_ids():
            try:
                r.get_decoded(t)
            except TileFormatError:
                bad += 1
        return "tile_error" if bad else "clean"


def check_inspect(path: Path) -> str:
    """``shadowmatch inspect --verify --json``: exit 0 (clean) or 1 with a one-line error, no traceback."""
    from shadowmatch.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["inspect", str(path), "--verify", "--json"])
    text = err.getvalue()
    assert "Traceback" not in text, text
    assert code in (0, 1), (code, text)
    if code == 0:
        return "clean"
    assert text.startswith("shadowmatch inspect:"), text
    return "archive_error" if "error:" in text else "tile_error"


def _epoch_near(bounds: list[float]) -> dict[str, Any]:
    lon, lat = (bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2
    sats = [{"constellation": "G", "prn": i + 1, "az_deg": (i * 37.0) % 360, "el_deg": 10.0 + (i * 7) % 70,
             "cn0_dbhz": 30.0 + i % 20, "tracked": i % 3 != 0} for i in range(12)]
    return {"utc": "2021-05-19T02:30:00Z", "satellites": sats, "fix": {"lat_deg": lat, "lon_deg": lon, "accuracy_m": 10}}


def check_serve(path: Path) -> str:
    """The server over the mutant: refused at start-up with an :class:`ArchiveError`, or every endpoint
    answers without a 500 ``internal_error`` (``/readyz`` 503 and ``archive_error`` are the project's own)."""
    import httpx

    from shadowmatch.core.errors import ArchiveError
    from shadowmatch.server.app import create_app
    from shadowmatch.server.settings import Settings

    try:
        app = create_app(Settings(archives=[f"m={path}"], access_log=False))
    except ArchiveError:
        return "archive_error"
    ds = next(iter(app.state.shadowmatch.datasets))
    tiles = ds.reader.tile_ids()[:8]
    bounds = ds.metadata["bounds"]

    async def go() -> list[tuple[str, int, dict[str, Any] | None]]:
        out = []
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://t") as c:
            reqs: list[tuple[str, str, Any]] = [("GET", "/readyz", None), ("GET", "/v1/datasets", None),
                                                ("GET", "/v1/datasets/m", None)]
            reqs.append(("GET", "/v1/datasets/m/tiles?bbox=" + ",".join(map(str, bounds)), None))
            reqs += [("GET", f"/v1/datasets/m/tiles/{t.z}/{t.x}/{t.y}", None) for t in tiles]
            reqs.append(("POST", "/v1/match", {"epoch": _epoch_near(bounds), "config": {"radius_m": 10}}))
            for method, url, body in reqs:
                r = await c.request(method, url, json=body)
                j = r.json() if r.headers.get("content-type") in ("application/json", "application/problem+json") else None
                out.append((url, r.status_code, j))
        return out

    try:
        answers = asyncio.run(go())
    finally:
        ds.reader.close()
    outcome = "clean"
    for url, status, j in answers:
        if url == "/readyz" and status == 503:
            assert j is not None and j.get("status") == "not_ready", (url, status, j)
            outcome = "tile_error"
        elif status >= 500:
            assert status in (500, 503) and j is not None, (url, status, j)
            assert j.get("error") in ("archive_error", "archive_corrupt", "not_ready"), (url, status, j)
            outcome = "tile_error"
    return outcome


CHECKS: dict[str, Callable[[Path], str]] = {"reader": check_reader, "inspect": check_inspect, "serve": check_serve}


@dataclass
class CorpusResult:
    """Inputs tried and outcomes: ``outcomes[check][kind]`` counts; ``failures`` (label, check, kind, detail)."""

    n_inputs: int = 0
    outcomes: dict[str, Counter[str]] = field(default_factory=dict)
    failures: list[tuple[str, str, str, str]] = field(default_factory=list)
    seconds: float = 0.0
    slowest_s: float = 0.0
    seconds_by_check: dict[str, float] = field(default_factory=dict)

    def failures_by_kind(self) -> Counter[str]:
        return Counter(kind for _, _, kind, _ in self.failures)


def run_corpus(archive: Path, *, n_flips: int, n_truncations: int, seed: int = 0,
               checks: tuple[str, ...] = ("reader", "inspect", "serve"),
               serve_every: int = 1, inspect_every: int = 1) -> CorpusResult:
    """Every mutant of ``archive`` through ``checks`` (``serve`` and ``inspect`` on every ``serve_every``-th and
    ``inspect_every``-th mutant: they are the slowest); failures by kind: ``exception`` (anything but the project's own error), ``hang`` (over
    :data:`TIME_LIMIT_S`), ``wrong`` (an assertion about the outcome)."""
    res = CorpusResult(outcomes={c: Counter() for c in checks})
    data = archive.read_bytes()
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="sm-archive-fuzz-") as tmp:
        for i, (label, blob) in enumerate(mutants(data, n_flips=n_flips, n_truncations=n_truncations, seed=seed)):
            path = Path(tmp) / f"m{i}.pmtiles"
            path.write_bytes(blob)
            res.n_inputs += 1
            for name in checks:
                if (name == "serve" and i % serve_every) or (name == "inspect" and i % inspect_every):
                    continue
                t0 = time.perf_counter()
                try:
                    with time_limit(TIME_LIMIT_S):
                        res.outcomes[name][CHECKS[name](path)] += 1
                except Hang as exc:
                    res.failures.append((label, name, "hang", str(exc)))
                except AssertionError as exc:
                    res.failures.append((label, name, "wrong", str(exc)[:300]))
                except Exception as exc:
                    res.failures.append((label, name, "exception",
                                         "".join(traceback.format_exception_only(exc)).strip()[:300]))
                dt = time.perf_counter() - t0
                res.seconds_by_check[name] = res.seconds_by_check.get(name, 0.0) + dt
                res.slowest_s = max(res.slowest_s, dt)
                if dt > TIME_LIMIT_S:
                    res.failures.append((label, name, "hang", f"took {dt:.1f} s"))
            path.unlink()
    res.seconds = time.perf_counter() - t_all
    return res
