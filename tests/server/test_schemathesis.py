"""Fuzzing HTTP: a property-based run over the whole OpenAPI schema (schemathesis, from the ASGI app), once
against the app with the tile fast path and once against the same app without it. No 5xx anywhere,
responses that conform to the documented schemas, status codes and content types, invalid input rejected,
and the two apps answer every request alike (status, headers, body; only request ids and the metrics
differ). Bounded: at most 30 examples per GET operation and 12 per POST in the fuzzing phase, derandomized;
schemathesis adds its coverage phase (about 1,000 boundary cases per POST operation): ~30 s in all.

Left out: ``positive_data_acceptance`` — the server enforces limits that are not in the core models'
schema (at most 200 satellites, ``config.search.max_tiles`` ≤ the tile cache, a time window in order,
one dataset when two are named), so some schema-valid requests are rightly refused with a 4xx.
"""

from __future__ import annotations

import atexit
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.specs.openapi.checks import positive_data_acceptance  # noqa: E402

from shadowmatch.server.app import create_app  # noqa: E402
from shadowmatch.server.settings import Settings  # noqa: E402

from .conftest import make_test_archive  # noqa: E402

_TMP = tempfile.mkdtemp(prefix="sm-schemathesis-")
atexit.register(shutil.rmtree, _TMP, True)
_ARCHIVE = make_test_archive(Path(_TMP) / "street.pmtiles")
apps = {fast: create_app(Settings(archives=[f"street={_ARCHIVE}"], access_log=False, max_body_bytes=256 * 1024,
                                  max_batch_epochs=8, tile_fast_path=fast)) for fast in (True, False)}
schema = schemathesis.openapi.from_asgi("/openapi.json", apps[True])

_PER_APP_HEADERS = {"x-request-id", "date", "content-length"}


def comparable(r: Any, path: str) -> tuple[int, dict[str, str], Any]:
    """What must be equal between the two apps' answers (``/metrics``: each app counts its own requests)."""
    headers = {k.lower(): v for k, v in r.headers.items() if k.lower() not in _PER_APP_HEADERS}
    if path == "/metrics":
        return r.status_code, {}, None
    body: Any = r.content
    ctype = headers.get("content-type", "")
    ctype = ctype[0] if isinstance(ctype, list) and ctype else str(ctype)
    if ctype.startswith(("application/json", "application/problem+json")):
        body = json.loads(r.content)
        if isinstance(body, dict):
            body.pop("request_id", None)
    return r.status_code, headers, body


def _check(case: schemathesis.Case) -> None:
    fast = case.call_and_validate(excluded_checks=[positive_data_acceptance])
    route = case.call(app=apps[False])
    case.validate_response(route, excluded_checks=[positive_data_acceptance])
    assert fast.status_code < 500 and route.status_code < 500
    assert comparable(fast, case.operation.path) == comparable(route, case.operation.path), case.as_curl_command()


@schema.include(method="GET").parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_get_never_fails_and_both_paths_answer_alike(case: schemathesis.Case) -> None:
    _check(case)


@schema.include(method="POST").parametrize()
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_post_never_fails_and_both_apps_answer_alike(case: schemathesis.Case) -> None:
    """Fewer examples: generating an epoch body is slow; ``tests/server/test_inputs.py`` covers the hostile ones."""
    _check(case)
