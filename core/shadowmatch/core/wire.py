"""The HTTP contract of the v1 API, written down once for the server and the client (``docs/api.md``).

Path templates (``str.format`` them: ``TILE_PATH.format(dataset="hk-tst", z=19, x=428710, y=228901)``),
header names, the tile payload's media type and the dataset id pattern. The server routes and answers
with these; the client SDK builds its requests and reads the answers with them.

Constants and string formatting only: no I/O, standard library only.
"""

from __future__ import annotations

__all__ = [
    "API_KEY_HEADER",
    "API_PREFIX",
    "DATASETS_PATH",
    "DATASET_ID_PATTERN",
    "DATASET_PATH",
    "ETAG_HEADER",
    "HEALTHZ_PATH",
    "IF_NONE_MATCH_HEADER",
    "MANIFEST_PATH",
    "MATCH_BATCH_PATH",
    "MATCH_PATH",
    "METRICS_PATH",
    "NAV_FILE_PATH",
    "NAV_PATH",
    "RATELIMIT_HEADERS",
    "READYZ_PATH",
    "REQUEST_ID_HEADER",
    "RETRY_AFTER_HEADER",
    "TILE_MEDIA_TYPE",
    "TILE_PATH",
    "WEAK_ETAG_PREFIX",
]

# --- paths --------------------------------------------------------------------------------------------

API_PREFIX = "/v1"
"""Every endpoint except the health checks and the metrics lives under this prefix."""

DATASETS_PATH = f"{API_PREFIX}/datasets"
"""``GET``: the datasets (archives) a server serves."""
DATASET_PATH = f"{DATASETS_PATH}/{{dataset}}"
"""``GET``: one dataset's TileJSON."""
MANIFEST_PATH = f"{DATASET_PATH}/tiles"
"""``GET …?bbox=min_lon,min_lat,max_lon,max_lat``: the tiles of a bounding box (ids, sizes, ETags)."""
TILE_PATH = f"{MANIFEST_PATH}/{{z}}/{{x}}/{{y}}"
"""``GET``: one tile's payload, as stored in the archive."""
MATCH_PATH = f"{API_PREFIX}/match"
"""``POST``: one epoch → one fix."""
MATCH_BATCH_PATH = f"{MATCH_PATH}/batch"
"""``POST``: many epochs (JSON, or a raw NMEA body) → fixes."""
NAV_PATH = f"{API_PREFIX}/nav"
"""``GET``: the broadcast navigation files the server holds (for raw measurements; the SDK caches them)."""
NAV_FILE_PATH = f"{NAV_PATH}/{{name}}"
"""``GET``: one of those files, as stored."""
HEALTHZ_PATH = "/healthz"
"""``GET``: liveness (no API key)."""
READYZ_PATH = "/readyz"
"""``GET``: readiness: archives open and verified (no API key)."""
METRICS_PATH = "/metrics"
"""``GET``: Prometheus text format (no API key)."""

DATASET_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
"""A dataset id: 1 to 64 letters, digits, ``_ . -``, starting with a letter or digit."""

# --- media type and headers ---------------------------------------------------------------------------

TILE_MEDIA_TYPE = "application/vnd.shadowmatch.tile"
"""Content-Type of a tile payload (``docs/tile-format.md``)."""

API_KEY_HEADER = "X-API-Key"
"""The API key, on every ``/v1`` request when the server is configured with keys."""
REQUEST_ID_HEADER = "X-Request-ID"
"""The request's id: the client's own if valid, else a new one; on every response."""
ETAG_HEADER = "ETag"
"""A tile's strong ETag, ``"<32 hex>"`` (:func:`shadowmatch.core.tiles.archive.etag_of`)."""
IF_NONE_MATCH_HEADER = "If-None-Match"
"""ETags the requester holds; a tile answers 304 when one of them (or ``*``) matches."""
WEAK_ETAG_PREFIX = "W/"
"""Prefix of a weak ETag; comparisons ignore it (RFC 9110 §13.1.2: weak comparison)."""
RETRY_AFTER_HEADER = "Retry-After"
"""Seconds to wait, on 429 answers (and, from other servers, possibly an HTTP date)."""
RATELIMIT_HEADERS = ("RateLimit-Limit", "RateLimit-Remaining", "RateLimit-Reset", "RateLimit-Policy")
"""The caller's quota on every ``/v1`` answer when a rate limit is set (draft-ietf-httpapi-ratelimit-headers,
separate fields): requests per window, requests left, seconds until one more is allowed (0: full),
``<limit>;w=<window seconds>``."""
