"""What ``/openapi.json`` says about each operation beyond the models: examples, response headers, and the
errors that operation can answer with (each with an example body).

The routes take their ``responses=`` from :func:`responses` (one table here, :data:`OPERATIONS`);
:func:`custom_openapi` builds the schema once and adjusts it to the configuration: without API keys the
401/403 answers and the security scheme are left out, with a rate limit the ``RateLimit-*`` headers are
declared, with keys ``Vary`` names ``X-API-Key``. ``tests/server/test_conventions.py`` validates every
example against its schema and checks that the declared headers are on real answers.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from shadowmatch.core.wire import (
    API_KEY_HEADER,
    ETAG_HEADER,
    RATELIMIT_HEADERS,
    REQUEST_ID_HEADER,
    RETRY_AFTER_HEADER,
    TILE_MEDIA_TYPE,
)
from shadowmatch.server.errors import ErrorBody
from shadowmatch.server.schemas import BatchRequest, MatchRequest

__all__ = ["OPERATIONS", "Operation", "custom_openapi", "responses"]

_STR = {"type": "string"}
_INT = {"type": "integer"}

H_REQUEST_ID = {"description": "the request's id (the client's own if valid, else a new one)", "schema": _STR,
                "required": True}
H_ETAG_TILE = {"description": 'strong ETag of the payload: "<32 hex>"', "schema": _STR, "required": True}
H_ETAG_JSON = {"description": 'weak ETag of the JSON body: W/"<32 hex>" (send it back in If-None-Match)',
               "schema": _STR, "required": True}
H_CACHE_TILE = {"description": "public, max-age=SHADOWMATCH_TILE_MAX_AGE_S, immutable", "schema": _STR,
                "required": True}
H_CACHE_JSON = {"description": "public, max-age=SHADOWMATCH_METADATA_MAX_AGE_S (revalidate with the ETag)",
                "schema": _STR, "required": True}
H_VARY_JSON = {"description": "Accept-Encoding (and X-API-Key when the server has keys)", "schema": _STR,
               "required": True}
H_VARY_KEY = {"description": "X-API-Key: a shared cache keeps answers per key", "schema": _STR, "required": True}
H_ENCODING = {"description": "gzip when the request accepts it and the body is at least 512 bytes",
              "schema": {"type": "string", "enum": ["gzip"]}}
H_LENGTH = {"description": "payload size [bytes]", "schema": _INT, "required": True}
H_RETRY_AFTER = {"description": "seconds to wait before the next request", "schema": _INT, "required": True}
H_AUTHENTICATE = {"description": f'ApiKey header="{API_KEY_HEADER}"', "schema": _STR, "required": True}
H_RATELIMIT = {
    RATELIMIT_HEADERS[0]: {"description": "requests a full quota holds (SHADOWMATCH_RATE_LIMIT_BURST)", "schema": _INT},
    RATELIMIT_HEADERS[1]: {"description": "requests left in the quota", "schema": _INT},
    RATELIMIT_HEADERS[2]: {"description": "seconds until one more request is allowed (0: the quota is full)",
                           "schema": _INT},
    RATELIMIT_HEADERS[3]: {"description": "<limit>;w=<window seconds>: the quota is refilled over the window",
                           "schema": _STR},
}

_BASE = "http://127.0.0.1:8000"
_BUILD = "3b9f0c2d1e"
_TILE_URL = f"{_BASE}/v1/datasets/hk-tst/tiles/19/428710/228901?v={_BUILD}"

EXAMPLE_DATASETS = {
    "datasets": [{
        "id": "hk-tst", "name": "Tsim Sha Tsui", "build_id": _BUILD, "n_tiles": 42,
        "bounds": [114.170, 22.296, 114.176, 22.301], "zoom": 19, "tilejson_url": f"{_BASE}/v1/datasets/hk-tst",
    }]
}
EXAMPLE_TILEJSON = {
    "tilejson": "3.0.0", "name": "Tsim Sha Tsui", "attribution": "3D model: Lands Department HKSAR", "scheme": "xyz",
    "tiles": [f"{_BASE}/v1/datasets/hk-tst/tiles/{{z}}/{{x}}/{{y}}?v={_BUILD}"], "vector_layers": [],
    "minzoom": 19, "maxzoom": 19, "bounds": [114.170, 22.296, 114.176, 22.301], "center": [114.173, 22.2985, 19],
    "id": "hk-tst", "n_tiles": 42, "tile_media_type": TILE_MEDIA_TYPE, "points_per_side": 64,
    "grid_spacing_m": 0.95, "n_az": 360,
    "quantisation": {"coordinate_quantum_m": 0.001, "elevation_error_max_deg": 0.25,
                     "elevation_error_min_distance_m": 0.3},
    "format_version": 1, "build_id": _BUILD, "build_time": "2025-01-01T00:00:00Z", "height_datum": "msl",
    "model_crs": "EPSG:2326", "manifest_url": f"{_BASE}/v1/datasets/hk-tst/tiles",
}
EXAMPLE_MANIFEST = {
    "dataset": "hk-tst", "build_id": _BUILD, "bbox": [114.171, 22.297, 114.172, 22.298], "zoom": 19, "n_covered": 6,
    "n_tiles": 1, "total_bytes": 100234,
    "tiles": [{"z": 19, "x": 428710, "y": 228901, "size_bytes": 100234, "etag": '"9f1c2e0b7a3d4c5e6f708192a3b4c5d6"',
               "url": _TILE_URL}],
}
EXAMPLE_FIX = {
    "utc": "2021-05-19T02:30:00Z", "gps_millis": 1305426618000.0, "ok": True, "reason": None,
    "lat_deg": 22.29748, "lon_deg": 114.17213, "h_m": None, "cov_en_m2": [[4.1, 0.3], [0.3, 9.2]],
    "sigma_east_m": 2.02, "sigma_north_m": 3.03, "ellipse_semi_major_m": 3.05, "ellipse_semi_minor_m": 2.0,
    "ellipse_azimuth_deg": 12.5, "radius95_m": 6.9, "n_candidates": 2821, "n_top": 7, "n_satellites": 24,
    "score": 31.5, "quality": "good", "scheme": "ss33", "filter": "none", "init_lat_deg": 22.2975,
    "init_lon_deg": 114.172, "street_azimuth_deg": 61.0, "search_radius_m": 30.0,
}
EXAMPLE_EPOCH = {
    "utc": "2021-05-19T02:30:00Z",
    "fix": {"lat_deg": 22.2975, "lon_deg": 114.1720, "accuracy_m": 15.0, "source": "nmea"},
    "satellites": [
        {"constellation": "G", "prn": 5, "az_deg": 123.0, "el_deg": 45.0, "cn0_dbhz": 41.0, "tracked": True},
        {"constellation": "E", "prn": 11, "az_deg": 250.5, "el_deg": 20.0, "tracked": False},
    ],
}
EXAMPLE_MATCH_REQUEST = {"dataset": "hk-tst", "epoch": EXAMPLE_EPOCH, "config": {"radius_m": 30.0, "scheme": "ss33"}}
EXAMPLE_BATCH_REQUEST = {"dataset": "hk-tst", "epochs": [EXAMPLE_EPOCH], "config": {"filter": "grid"},
                         "start_utc": "2021-05-19T02:30:00Z", "end_utc": "2021-05-19T02:40:00Z"}
EXAMPLE_BATCH = {"dataset": "hk-tst", "n_epochs": 1, "n_ok": 1, "fixes": [EXAMPLE_FIX],
                 "nmea_stats": {"lines": 12, "records": 11, "epochs": 1, "skipped": {"bad_checksum": 1}}}
EXAMPLE_NAV_LIST = {
    "files": [{"name": "hksc1180.19n", "size_bytes": 126000, "systems": "G", "first_toe_utc": "2019-04-28T00:00:00Z",
               "last_toe_utc": "2019-04-28T23:59:44Z", "url": f"{_BASE}/v1/nav/hksc1180.19n"}],
    "coverage": "GPS ephemerides from 2019-04-28 00:00 to 2019-04-28 23:59 UTC",
}
EXAMPLE_READY = {"status": "ready", "message": None,
                 "datasets": [{"id": "hk-tst", "n_tiles": 42, "verified": True, "n_corrupt": 0, "problems": []}]}
EXAMPLE_NOT_READY = {"status": "not_ready", "message": "corrupt tiles: hk-tst has 1",
                     "datasets": [{"id": "hk-tst", "n_tiles": 42, "verified": True, "n_corrupt": 1,
                                   "problems": ["tile 19/428710/228901: CRC mismatch"]}]}

# The errors, by status: (error code, description, example message [, detail]).
_E401 = ("unauthorized", "API key missing", "this server needs an API key in the X-API-Key header")
_E403 = ("forbidden", "API key not valid", "the X-API-Key header does not hold a valid API key")
_E429 = ("rate_limited", "rate limited: wait Retry-After seconds",
         "rate limit of 5 requests/s (burst 20) exceeded; retry after 1 s")
_E404_DS = ("not_found", "no such dataset", "no dataset 'nope'; served datasets: hk-tst")
_E413 = ("payload_too_large", "request body over SHADOWMATCH_MAX_BODY_BYTES",
         "request body of 5000000 bytes is over the limit of 4194304 bytes")
_E408 = ("request_timeout", "the body stalled: no data for SHADOWMATCH_READ_TIMEOUT_S (the connection is closed)",
         "the request body stalled: no data for 10 s after 1024 bytes")
_E503 = ("archive_unavailable", "a tile could not be read: its archive's origin failed (archive_unavailable) or the tile "
         "is corrupt (archive_corrupt); another replica may answer", "cannot read bytes 568..3720 of "
         "https://tiles.example.org/city.pmtiles?***: no complete answer within 10 s")


def _field(field: str, message: str) -> tuple[str, str, str, list[dict[str, str]]]:
    return ("validation_error", "a value out of range or of the wrong type (detail names each field)",
            f"1 invalid field: {field}: {message}", [{"field": field, "message": message}])


@dataclass(frozen=True)
class Operation:
    ok_description: str
    ok_example: Any = None
    ok_headers: dict[str, Any] = field(default_factory=dict)
    errors: dict[int, tuple[Any, ...]] = field(default_factory=dict)
    not_modified: dict[str, Any] | None = None
    """headers of a 304, for operations that answer If-None-Match"""
    v1: bool = True
    """under /v1: API key, rate limit"""


_JSON_CACHED = {ETAG_HEADER: H_ETAG_JSON, "Cache-Control": H_CACHE_JSON, "Vary": H_VARY_JSON,
                "Content-Encoding": H_ENCODING}
_AUTH = {401: _E401, 403: _E403, 429: _E429}

OPERATIONS: dict[str, Operation] = {
    "list_datasets": Operation(
        "the datasets (archives) this server serves", EXAMPLE_DATASETS, _JSON_CACHED, {**_AUTH},
        not_modified={ETAG_HEADER: H_ETAG_JSON, "Cache-Control": H_CACHE_JSON, "Vary": H_VARY_JSON},
    ),
    "get_tilejson": Operation(
        "TileJSON 3.0.0 (vector_layers is empty: the tiles are not vector tiles), plus shadowmatch's keys",
        EXAMPLE_TILEJSON, _JSON_CACHED,
        {**_AUTH, 404: _E404_DS, 422: _field("path.dataset", "must have at most 64 items or characters")},
        not_modified={ETAG_HEADER: H_ETAG_JSON, "Cache-Control": H_CACHE_JSON, "Vary": H_VARY_JSON},
    ),
    "get_tile": Operation(
        "the tile payload as stored (docs/tile-format.md): zstd inside, never Content-Encoding", None,
        {ETAG_HEADER: H_ETAG_TILE, "Cache-Control": H_CACHE_TILE, "Content-Length": H_LENGTH},
        {**_AUTH,
         400: ("bad_request", "x or y not below 2**z", "tile 3/9/0: x must be < 8 at zoom 3"),
         404: ("not_found", "no such dataset, or the archive holds no such tile",
               "dataset 'hk-tst' has no tile 19/1/1 (outside the dataset's coverage)"),
         422: _field("path.z", "must be ≤ 30, got 99")},
        not_modified={ETAG_HEADER: H_ETAG_TILE, "Cache-Control": H_CACHE_TILE},
    ),
    "get_tile_manifest": Operation(
        "the tiles of the box that the archive holds: ids, sizes, ETags, URLs", EXAMPLE_MANIFEST, _JSON_CACHED,
        {**_AUTH,
         400: ("bad_request", "the bbox covers more than SHADOWMATCH_MAX_MANIFEST_TILES tiles",
               "the bbox covers 5202 tiles, more than the limit of 4096; ask for a smaller bbox "
               "(SHADOWMATCH_MAX_MANIFEST_TILES = 4096)"),
         404: _E404_DS,
         422: _field("query.bbox", "must be four comma-separated finite numbers min_lon,min_lat,max_lon,max_lat "
                                   "[deg], got 3 values in '1,2,3'")},
        not_modified={ETAG_HEADER: H_ETAG_JSON, "Cache-Control": H_CACHE_JSON, "Vary": H_VARY_JSON},
    ),
    "match_epoch": Operation(
        "a Fix (ok: false with a reason when no fix could be made; that is not an HTTP error)", EXAMPLE_FIX, {},
        {**_AUTH,
         400: ("bad_request", "the dataset is ambiguous: given twice and different, or not given to a server "
               "serving several", "dataset given twice and different: ?dataset='a', body 'b'"),
         404: _E404_DS, 408: _E408, 413: _E413,
         415: ("unsupported_media_type", "a body not application/json",
               "Content-Type 'text/plain' is not read here; send application/json (a MatchRequest)"),
         422: _field("epoch.satellites[3].az_deg", "must be < 360, got 400.0"),
         503: _E503},
    ),
    "match_batch": Operation(
        "one Fix per epoch in the window, in time order", EXAMPLE_BATCH, {},
        {**_AUTH,
         400: ("bad_request", "the dataset is ambiguous", "dataset given twice and different: ?dataset='a', body 'b'"),
         404: _E404_DS, 408: _E408, 413: _E413,
         415: ("unsupported_media_type", "a body neither application/json nor text/plain",
               "Content-Type 'application/xml' is not read here; send application/json (a BatchRequest) or "
               "text/plain (NMEA)"),
         422: _field("epochs", "at most 3600 epochs per batch, got 4000"),
         503: _E503},
    ),
    "list_nav": Operation(
        "the navigation files (name, systems, span of times of ephemeris, URL) and what they cover together",
        EXAMPLE_NAV_LIST, _JSON_CACHED, {**_AUTH},
        not_modified={ETAG_HEADER: H_ETAG_JSON, "Cache-Control": H_CACHE_JSON, "Vary": H_VARY_JSON},
    ),
    "get_nav_file": Operation(
        "the file's bytes as stored (RINEX 2/3 navigation; gzip or Unix compress when stored so)", None,
        {ETAG_HEADER: H_ETAG_TILE, "Cache-Control": H_CACHE_JSON},
        {**_AUTH, 404: ("not_found", "no navigation file of that name",
                        "no navigation file 'brdc0010.24n'; this server holds: hksc1180.19n, hksc1180.19b"),
                   422: _field("path.name", "must have at most 255 items or characters")},
        not_modified={ETAG_HEADER: H_ETAG_TILE, "Cache-Control": H_CACHE_JSON},
    ),
    "healthz": Operation("the process answers", {"status": "ok"}, v1=False),
    "readyz": Operation("every archive open and its tiles verified", EXAMPLE_READY, v1=False),
    "metrics": Operation("Prometheus text exposition (version 0.0.4)", None, v1=False),
}


def _error_response(op_id: str, status: int, spec: tuple[Any, ...]) -> dict[str, Any]:
    code, description, message = spec[:3]
    from http import HTTPStatus

    from shadowmatch.server.errors import PROBLEM_TYPE

    example: dict[str, Any] = {"type": PROBLEM_TYPE + code, "title": HTTPStatus(status).phrase, "status": status,
                               "detail": message, "error": code, "message": message}
    if len(spec) > 3:
        example["errors"] = spec[3]
    example["request_id"] = "5f0c3a1e9b7d4c2a"
    headers: dict[str, Any] = {}
    if status == 429:
        headers[RETRY_AFTER_HEADER] = H_RETRY_AFTER
    if status == 401:
        headers["WWW-Authenticate"] = H_AUTHENTICATE
    out: dict[str, Any] = {"model": ErrorBody, "description": f"`{code}`: {description}",
                           "content": {"application/problem+json": {"example": example}}}
    if headers:
        out["headers"] = headers
    return out


def responses(op_id: str) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` of a route: the 200's example and headers, 304 where it applies, every error."""
    op = OPERATIONS[op_id]
    ok: dict[str, Any] = {"description": op.ok_description}
    if op.ok_example is not None:
        ok["content"] = {"application/json": {"example": op.ok_example}}
    if op_id == "get_tile":
        ok["content"] = {TILE_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}}}
    if op_id == "get_nav_file":
        ok["content"] = {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}
    if op.ok_headers:
        ok["headers"] = dict(op.ok_headers)
    out: dict[int | str, dict[str, Any]] = {200: ok}
    if op.not_modified is not None:
        out[304] = {"description": "not modified: If-None-Match lists the current ETag (no body)",
                    "headers": dict(op.not_modified)}
    for status, spec in sorted(op.errors.items()):
        out[status] = _error_response(op_id, status, spec)
    if op_id == "readyz":
        out[503] = {"description": "not ready: no archives, corrupt tiles, or an archive kept elsewhere that cannot be read now",
                    "content": {"application/json": {"example": EXAMPLE_NOT_READY}}}
    return out


REQUEST_EXAMPLES: dict[str, Any] = {"match_epoch": EXAMPLE_MATCH_REQUEST, "match_batch": EXAMPLE_BATCH_REQUEST}

DESCRIPTION = """GNSS shadow matching: skymask tiles for devices, and matching on the server. The human version
of this schema, with every shape and setting, is docs/api.md.

Conventions: HEAD is answered wherever GET is (same status and headers, no body). JSON answers are gzipped when
the request accepts gzip. TileJSON, manifests and the dataset list carry a weak ETag and Cache-Control
(If-None-Match gets 304); tiles a strong ETag and immutable caching. With API keys configured, /v1 answers say
Vary: X-API-Key. With a rate limit, /v1 answers carry RateLimit-Limit, -Remaining, -Reset and -Policy, and a
429 Retry-After. Every answer carries X-Request-ID; every error is an ErrorBody, an RFC 9457 problem details
object (application/problem+json)."""


def custom_openapi(app: FastAPI, *, auth_enabled: bool, rate_limited: bool) -> Any:
    """``app.openapi`` for this configuration (built once, then kept)."""
    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        # deep copy: FastAPI copies the routes' response dicts shallowly, and they are shared by every app
        schema = copy.deepcopy(get_openapi(title=app.title, version=app.version, description=DESCRIPTION,
                                           routes=app.routes))
        # /v1/match and /v1/match/batch read their bodies through shadowmatch.server.inputs (JSON, or NMEA
        # text): add the schemas their requestBody names.
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in (MatchRequest, BatchRequest):
            extra = model.model_json_schema(ref_template="#/components/schemas/{model}")
            for name, sub in extra.pop("$defs", {}).items():
                comps.setdefault(name, sub)
            comps[model.__name__] = extra
        if not auth_enabled:  # no keys configured: the schema must not claim that a key is needed
            schema["components"].pop("securitySchemes", None)
        for item in schema.get("paths", {}).values():
            for op in item.values():
                spec = OPERATIONS.get(op.get("operationId", ""))
                if not auth_enabled:
                    op.pop("security", None)
                    for code in ("401", "403"):
                        op.get("responses", {}).pop(code, None)
                example = REQUEST_EXAMPLES.get(op.get("operationId", ""))
                body = op.get("requestBody", {}).get("content", {}).get("application/json")
                if example is not None and body is not None:
                    body["example"] = example
                for status, resp in op.get("responses", {}).items():
                    content = resp.get("content", {})
                    if "application/problem+json" in content and "application/json" in content:
                        # errors are RFC 9457 problem details: their schema goes with that media type
                        content["application/problem+json"].setdefault("schema", content.pop("application/json").get("schema"))
                    headers = resp.setdefault("headers", {})
                    headers[REQUEST_ID_HEADER] = H_REQUEST_ID
                    if spec is None or not spec.v1:
                        continue
                    if rate_limited and status not in ("401", "403"):
                        headers.update(H_RATELIMIT)
                    if auth_enabled and "Vary" not in headers:
                        headers["Vary"] = H_VARY_KEY
        app.openapi_schema = schema
        return schema

    return openapi
