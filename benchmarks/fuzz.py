"""Fuzzers: for each corpus, the inputs tried and the failures by kind (all must be zero).

::

    python benchmarks/fuzz.py                     # every section
    python benchmarks/fuzz.py --only http archives
    python benchmarks/fuzz.py --scale 4           # four times the inputs

One function per corpus, each returning a :class:`FuzzResult`; :data:`SECTIONS` lists them and
:func:`print_table` prints the common table. To add a corpus, write ``def fuzz_NAME(scale: int) ->
FuzzResult`` and add it to :data:`SECTIONS`.

Sections:

- ``http``: schemathesis's generator over every operation of the OpenAPI schema, each case sent to the app
  with the tile fast path and to the app without it (in process, ASGI). Failures: ``5xx``,
  ``nonconforming`` (the answer breaks the documented schema, status or content type), ``disagree`` (the
  two apps answer differently), ``exception``.
- ``http-hostile``: the reliability issue's inputs (dates beyond UTC's years, 3,000 ``[``, 5,000-digit
  integers, ±1e308 score matrices, NaN/Infinity/1e400 anywhere, non-ASCII digits, long ``If-None-Match``,
  repeated ``X-API-Key``) and random mutations of a valid match body (a number swapped for one of those,
  brackets inserted, bytes flipped). Failures: ``5xx``, ``no_error_body`` (a 4xx without the project's JSON
  error), ``disagree`` (fast path and route on tile requests).
- ``archives``: PMTiles mutants (bit flips, truncations) of two archives through the reader,
  ``shadowmatch inspect --verify`` and the server (``tests/server/archive_fuzz.py``). Failures:
  ``exception`` (anything but the project's own error), ``wrong``, ``hang`` (over 5 s).

- ``nmea``, ``android``, ``rinex_obs``, ``rinex_nav``, ``kml``, ``cityjson``, ``citygml``: mutants of
  the real files in ``../shared/data`` (500 each at scale 1) through their readers, SPP and the model
  loader (:data:`INPUT_SECTIONS`); the sections are empty when the data is absent.

The HTTP and archive sections make their own data; needs the dev install (schemathesis, hypothesis).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import sys
import tempfile
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


@dataclass
class FuzzResult:
    """One corpus: inputs tried, failures by kind, time taken, and a few failing inputs to look at."""

    corpus: str
    inputs: int = 0
    failures: Counter[str] = field(default_factory=Counter)
    seconds: float = 0.0
    note: str = ""
    examples: list[str] = field(default_factory=list)

    def fail(self, kind: str, what: str) -> None:
        self.failures[kind] += 1
        if len(self.examples) < 5:
            self.examples.append(f"{kind}: {what[:300]}")


def _apps(tmp: Path, **settings: Any) -> tuple[dict[bool, Any], Path]:
    from tests.server.conftest import make_test_archive

    from shadowmatch.server.app import create_app
    from shadowmatch.server.settings import Settings

    path = make_test_archive(tmp / "street.pmtiles")
    return {fast: create_app(Settings(archives=[f"street={path}"], access_log=False, tile_fast_path=fast, **settings))
            for fast in (True, False)}, path


# --- http: schemathesis over the OpenAPI --------------------------------------------------------------


def fuzz_http(scale: int) -> FuzzResult:
    import schemathesis
    from hypothesis import HealthCheck, given, settings
    from hypothesis.errors import Unsatisfiable
    from schemathesis.config import GenerationConfig
    from schemathesis.generation import GenerationMode
    from schemathesis.specs.openapi.checks import positive_data_acceptance
    from tests.server.test_schemathesis import comparable

    res = FuzzResult("http", note="schemathesis (valid, invalid and coverage cases), every operation, "
                                    "fast path on and off")
    with tempfile.TemporaryDirectory() as tmp:
        apps, _ = _apps(Path(tmp), max_body_bytes=256 * 1024, max_batch_epochs=8)
        schema = schemathesis.openapi.from_asgi("/openapi.json", apps[True])
        def check(case: Any) -> None:
            res.inputs += 1
            try:
                fast = case.call()
                route = case.call(app=apps[False])
            except Exception as exc:
                res.fail("exception", f"{case.operation.label}: {exc!r}")
                return
            if fast.status_code >= 500 or route.status_code >= 500:
                res.fail("5xx", f"{case.as_curl_command()} -> {fast.status_code}/{route.status_code}")
            for r in (fast, route):
                try:
                    case.validate_response(r, excluded_checks=[positive_data_acceptance])
                except Exception as exc:
                    res.fail("nonconforming", f"{case.operation.label}: {str(exc)[:200]}")
            if comparable(fast, case.operation.path) != comparable(route, case.operation.path):
                res.fail("disagree", case.as_curl_command())

        for result in schema.get_all_operations():
            op = result.ok()
            n = 100 * scale if op.method.upper() == "GET" else 25 * scale
            for mode in GenerationMode:  # valid inputs, then invalid ones

                @given(case=op.as_strategy(generation_mode=mode))
                @settings(max_examples=n, deadline=None, suppress_health_check=list(HealthCheck), database=None,
                          derandomize=True)
                def run(case: Any) -> None:
                    check(case)

                try:
                    run()
                except Unsatisfiable:  # no invalid input exists (e.g. /healthz: no parameters)
                    pass
            # schemathesis's coverage phase: boundary values and each constraint broken, one at a time
            for i, case in enumerate(schema.iter_coverage_cases(op, generation_modes=list(GenerationMode),
                                                                generation_config=GenerationConfig())):
                if i >= 1000 * scale:
                    break
                check(case)
        from schemathesis.python import asgi

        asgi.shutdown_lifespans()
    return res


# --- http-hostile: the inputs and mutations of a valid body -------------------------------------

_HOSTILE_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "1" * 5000, "-" + "9" * 401, "1e308",
                    "-1e308", "0", "-0.0", "1e-400", "true", "null", '"1"', "[]", "{}"]
_HOSTILE_DATES = ["0001-01-01T00:00:00+01:00", "9999-12-31T23:30:00-01:00", "0000-01-01T00:00:00Z",
                  "2021-02-30T00:00:00Z", "2021-05-19T24:00:00Z", "2021-05-19T02:30:00+24:00", "1e9", "", "Z"]


def _valid_bodies() -> list[tuple[str, str]]:
    from tests.server.test_app import epoch_json

    e = epoch_json()
    return [("/v1/match", json.dumps({"epoch": e, "config": {"radius_m": 20, "scheme": "ss33"}})),
            ("/v1/match/batch", json.dumps({"epochs": [e, {**e, "utc": "2021-05-19T02:30:01Z"}],
                                            "config": {"filter": "particle", "n_particles": 50},
                                            "start_utc": "2021-05-19T02:00:00Z"}))]


def _mutate(text: str, rng: random.Random) -> str:
    """One random, hostile edit of a JSON text."""
    import re

    kind = rng.randrange(5)
    if kind == 0:  # a number (or a date) becomes a hostile literal
        spots = [m.span() for m in re.finditer(r"-?\d+(\.\d+)?([eE][-+]?\d+)?", text)]
        a, b = rng.choice(spots)
        return text[:a] + rng.choice(_HOSTILE_NUMBERS) + text[b:]
    if kind == 1:
        spots = [m.span(1) for m in re.finditer(r'"(\d{4}-\d\d-\d\dT[^"]*)"', text)]
        a, b = rng.choice(spots)
        return text[:a] + rng.choice(_HOSTILE_DATES) + text[b:]
    if kind == 2:  # deep nesting somewhere
        i = rng.randrange(len(text))
        n = rng.choice([70, 1000, 3000])
        return text[:i] + "[" * n + "1" + "]" * (n if rng.random() < 0.5 else 0) + text[i:]
    if kind == 3:  # a byte flipped
        i = rng.randrange(len(text))
        return text[:i] + chr(ord(text[i]) ^ (1 << rng.randrange(7))) + text[i + 1:]
    # a score matrix, a C/N0 model or a seed out of range
    extra = rng.choice(['"score_matrix": [[1e308, -1e308, 1e308], [-1e308, 1e308, -1e308], [1e308, 1e308, 1e308]]',
                        '"cn0_model": {"coefficients": [1e308, -1e308, 1e308]}', '"seed": -5', '"seed": 1e30',
                        '"cn0_model": {"coefficients": [0.1], "cn0_range_dbhz": [NaN, 1]}',
                        '"filter_reset_gap_s": Infinity', '"max_tiles": 99999999999999999999999'])
    return text.replace('"config": {', '"config": {' + extra + ", ", 1)


def fuzz_http_hostile(scale: int) -> FuzzResult:
    import httpx
    from tests.server.test_app import _comparable

    from shadowmatch.core.tiles.archive import ArchiveReader

    res = FuzzResult("http-hostile", note="the issue's inputs, mutated match bodies, odd tile requests")
    rng = random.Random(20261217)
    with tempfile.TemporaryDirectory() as tmp:
        apps, path = _apps(Path(tmp), api_keys=["good"])
        with ArchiveReader(path) as r:
            t = r.tile_ids()[0]

        async def go() -> None:
            clients = {fast: httpx.AsyncClient(transport=httpx.ASGITransport(app=a), base_url="http://t")
                       for fast, a in apps.items()}
            key = {"X-API-Key": "good"}
            try:
                bodies = _valid_bodies()
                for i in range(400 * scale):
                    url, text = bodies[i % len(bodies)]
                    body = _mutate(text, rng)
                    ctype = "application/json" if rng.random() < 0.9 else rng.choice(["text/plain", "", "app/x"])
                    r = await clients[True].post(url, content=body.encode("utf-8", "surrogatepass"),
                                                 headers={**key, "content-type": ctype})
                    res.inputs += 1
                    _judge(res, r, f"POST {url} {body[:200]!r}")
                digits = ["{}", "0{}", "+{}", "{}.0", " {}", "１２", "١٢", "१२", "99999999999", "-1", "1_0", ""]
                for _ in range(200 * scale):
                    zxy = [rng.choice(digits).format(v) if rng.random() < 0.4 else str(v) for v in t]
                    headers = [("X-API-Key", k) for k in rng.choice([["good"], ["good"], ["bad", "good"], [], ["x"]])]
                    headers += [("If-None-Match", rng.choice(['"x"', "*", "x" * rng.choice([10, 2048, 2049, 5000])]))
                                for _ in range(rng.randrange(3))]
                    url = f"/v1/datasets/street/tiles/{zxy[0]}/{zxy[1]}/{zxy[2]}"
                    a = await clients[True].get(url, headers=headers)
                    b = await clients[False].get(url, headers=headers)
                    res.inputs += 1
                    _judge(res, a, f"GET {url} {headers}")
                    if _comparable(a) != _comparable(b):
                        res.fail("disagree", f"GET {url} {headers}: {a.status_code} vs {b.status_code}")
            finally:
                for c in clients.values():
                    await c.aclose()

        asyncio.run(go())
    return res


def _judge(res: FuzzResult, r: Any, what: str) -> None:
    if r.status_code >= 500:
        res.fail("5xx", f"{what} -> {r.status_code} {r.text[:120]}")
    elif r.status_code >= 400:
        try:
            body = r.json()
            ok = isinstance(body, dict) and {"error", "message", "request_id"} <= set(body)
        except ValueError:
            ok = False
        if not ok:
            res.fail("no_error_body", f"{what} -> {r.status_code} {r.text[:120]}")


# --- archives: the PMTiles mutation corpus ---------------------------------------------------------------


def fuzz_archives(scale: int) -> FuzzResult:
    from tests.server.archive_fuzz import run_corpus
    from tests.server.conftest import make_test_archive

    res = FuzzResult("archives", note="bit flips and truncations; reader, inspect --verify, serve")
    outcomes: Counter[str] = Counter()
    slowest = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        archives = [make_test_archive(Path(tmp) / "street.pmtiles"),
                    make_test_archive(Path(tmp) / "fine.pmtiles", points_per_side=32, n_az=72, n_tiles_x=3,
                                      n_tiles_y=3, seed=3)]
        for i, a in enumerate(archives):
            r = run_corpus(a, n_flips=400 * scale, n_truncations=60 * scale, seed=i, serve_every=2)
            res.inputs += r.n_inputs
            for label, check, kind, detail in r.failures:
                res.fail(kind, f"{a.name} {label} [{check}]: {detail}")
            for check, c in r.outcomes.items():
                outcomes.update({f"{check}:{k}": v for k, v in c.items()})
            slowest = max(slowest, r.slowest_s)
    res.note += f"; outcomes {dict(sorted(outcomes.items()))}; slowest check {slowest:.2f} s"
    return res


# --- input files: observations and city models -----------------------------------------------------------


def _input_fuzzers() -> dict[str, Callable[..., Any]]:
    from tests.support.fuzzing import FUZZERS as CORE
    from tests.tools.fuzz_rinex import FUZZERS as TOOLS
    from tests.worker.fuzz_models import FUZZERS as WORKER

    return {**CORE, **TOOLS, **WORKER}


def _input_section(name: str) -> Callable[[int], FuzzResult]:
    def run(scale: int) -> FuzzResult:
        tally = _input_fuzzers()[name](n=500 * scale)
        res = FuzzResult(name, inputs=tally.tried, note=(
            "outcomes " + ", ".join(f"{k} {tally.kinds[k]}" for k in ("ok", "skip", "error") if tally.kinds[k])
            + f"; slowest {tally.slowest_s:.2f} s"))
        for kind, n in tally.failures.items():
            res.failures[kind] += n
            if kind in tally.examples and len(res.examples) < 5:
                res.examples.append(f"{kind}: {tally.examples[kind][:300]}")
        return res

    run.__doc__ = f"{name} mutants (bit flips, truncation, line shuffles, absurd numbers, ...) through its reader"
    return run


INPUT_SECTIONS = ("nmea", "android", "rinex_obs", "rinex_nav", "kml", "cityjson", "citygml")
"""Input-file corpora built from ``../shared/data`` (``tests/support/fuzzing.py``). Failures: ``raw:*`` (an
exception other than the project's own error), ``slow`` (over 5 s), ``dup_utc`` (two epochs at one instant),
``km_off`` (an SPP fix moved by over 1 km that claims a quarter of that), ``implausible`` (a building
outside the plausible bounds)."""

SECTIONS: dict[str, Callable[[int], FuzzResult]] = {
    "http": fuzz_http,
    "http-hostile": fuzz_http_hostile,
    "archives": fuzz_archives,
    **{name: _input_section(name) for name in INPUT_SECTIONS},
}
"""Every corpus, in the order run. Add new ones here (one function per corpus)."""


def print_table(results: list[FuzzResult]) -> None:
    print(f"\n{'corpus':<14} {'inputs':>8} {'failures':>9}  {'by kind':<40} {'time':>8}")
    print("-" * 84)
    for r in results:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(r.failures.items())) or "-"
        print(f"{r.corpus:<14} {r.inputs:>8} {sum(r.failures.values()):>9}  {kinds:<40} {r.seconds:>7.1f}s")
    for r in results:
        if r.note:
            print(f"  {r.corpus}: {r.note}")
        for e in r.examples:
            print(f"    {e}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=sorted(SECTIONS), help="run only these corpora")
    ap.add_argument("--scale", type=int, default=1, help="multiply the number of inputs (default 1)")
    args = ap.parse_args(argv)
    import logging

    logging.disable(logging.WARNING)  # the fuzzers provoke warnings by the thousand
    warnings.simplefilter("ignore")
    results = []
    for name in args.only or list(SECTIONS):
        t0 = time.perf_counter()
        r = SECTIONS[name](args.scale)
        r.seconds = time.perf_counter() - t0
        print(f"{name}: {r.inputs} inputs, {sum(r.failures.values())} failures in {r.seconds:.1f} s", flush=True)
        results.append(r)
    print_table(results)
    return 1 if any(r.failures for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
