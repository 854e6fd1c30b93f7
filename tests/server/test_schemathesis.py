"""Property-based run over the OpenAPI schema (schemathesis, from the ASGI app): no 5xx anywhere,
responses that conform to the documented schemas, status codes and content types, invalid input
rejected. Bounded: at most 30 examples per operation.

Left out: ``positive_data_acceptance`` — the server enforces limits that are not in the core models'
schema (at most 200 satellites, ``config.max_tiles`` ≤ the tile cache, a time window in order,
one dataset when two are named), so some schema-valid requests are rightly refused with a 4xx.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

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
app = create_app(Settings(archives=[f"street={_ARCHIVE}"], access_log=False, max_body_bytes=256 * 1024,
                          max_batch_epochs=50))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_api_never_fails(case: schemathesis.Case) -> None:
    case.call_and_validate(excluded_checks=[positive_data_acceptance])
