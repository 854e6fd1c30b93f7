"""What goes over the wire, without the I/O: request bodies, and answers turned into results or errors.

The contract itself (paths, headers, media type) is :mod:`shadowmatch.core.wire`; the JSON shapes are
specified in ``docs/api.md``.
"""

from __future__ import annotations

import json
import math
import time
from typing import TYPE_CHECKING, Any

from shadowmatch.client._cache import check_dataset_id
from shadowmatch.client.errors import (
    AuthError,
    BadRequestError,
    ClientError,
    ConnectError,
    HTTPStatusError,
    IntegrityError,
    NotFoundError,
    ProtocolError,
    RateLimitError,
    ServerError,
    TimeoutError,
    TransportError,
)
from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tiles.archive import etag_of
from shadowmatch.core.tiles.tileformat import verify_tile
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.core.wire import (
    DATASET_PATH,
    DATASETS_PATH,
    ETAG_HEADER,
    MANIFEST_PATH,
    RETRY_AFTER_HEADER,
    TILE_PATH,
    WEAK_ETAG_PREFIX,
)

if TYPE_CHECKING:
    import httpx

    from shadowmatch.core.match.fix import Fix
    from shadowmatch.core.obs.observations import Epoch

__all__ = [
    "BoundedBody",
    "check_tile_response",
    "dataset_path",
    "datasets_of",
    "error_for_status",
    "json_body",
    "manifest_path",
    "match_body",
    "parse_fix",
    "parse_fixes",
    "parse_retry_after",
    "status_error",
    "tile_path",
    "tilejson_of",
    "transport_error",
]


# --- paths ----------------------------------------------------------------------------------------------


def dataset_path(dataset: str) -> str:
    """``/v1/datasets/{dataset}`` (the id checked first)."""
    return DATASET_PATH.format(dataset=check_dataset_id(dataset))


def manifest_path(dataset: str) -> str:
    """``/v1/datasets/{dataset}/tiles``."""
    return MANIFEST_PATH.format(dataset=check_dataset_id(dataset))


def tile_path(dataset: str, t: TileId) -> str:
    """``/v1/datasets/{dataset}/tiles/{z}/{x}/{y}``."""
    return TILE_PATH.format(dataset=check_dataset_id(dataset), z=int(t[0]), x=int(t[1]), y=int(t[2]))


# --- answers → errors -----------------------------------------------------------------------------------


def parse_retry_after(value: str | None) -> float | None:
    """``Retry-After`` as seconds: a number of seconds or an HTTP date; None if absent or unreadable."""
    if not value:
        return None
    v = value.strip()
    try:
        s = float(v)
        return s if math.isfinite(s) and s >= 0 else None
    except ValueError:
        pass
    from email.utils import parsedate_to_datetime  # lazy: 20 ms of import time

    try:
        return max(0.0, parsedate_to_datetime(v).timestamp() - time.time())
    except (TypeError, ValueError, IndexError, OverflowError):
        return None


def transport_error(exc: httpx.RequestError, method: str, url: str) -> ClientError:
    """Our error for an httpx request failure: a :class:`TransportError` (retried) for a transport failure, a
    :class:`ProtocolError` (not retried) for a redirect loop or an answer that does not decode."""
    import httpx

    if isinstance(exc, httpx.TooManyRedirects):
        return ProtocolError(f"{method} {url}: too many redirects (a redirect loop?); check the server's URL")
    if not isinstance(exc, httpx.TransportError):  # httpx.DecodingError: a body its Content-Encoding does not decode
        return ProtocolError(f"{method} {url}: {type(exc).__name__}: {exc}")
    if isinstance(exc, httpx.TimeoutException):
        return TimeoutError(f"{method} {url}: no response within the timeout ({type(exc).__name__})")
    if isinstance(exc, httpx.ConnectError | httpx.NetworkError | httpx.RemoteProtocolError):
        return ConnectError(f"{method} {url}: cannot reach the server ({exc or type(exc).__name__}); is it running?")
    return TransportError(f"{method} {url}: {type(exc).__name__}: {exc}")


def error_for_status(status_code: int, detail: str, url: str, retry_after_s: float | None = None) -> HTTPStatusError:
    """The :class:`HTTPStatusError` subclass for an error status, with a message that says what to do."""
    kw: dict[str, Any] = {"status_code": status_code, "detail": detail, "url": url}
    what = f"{status_code} from {url}" + (f": {detail}" if detail else "")
    if status_code in (401, 403):
        hint = (
            "send a valid API key (Client(..., api_key=KEY) or $SHADOWMATCH_API_KEY)"
            if status_code == 401
            else "this API key is not allowed to do this; ask for a key with that permission"
        )
        return AuthError(f"{what} ({hint})", **kw)
    if status_code == 404:
        return NotFoundError(f"{what} (check the dataset id with Client.datasets())", **kw)
    if status_code == 429:
        wait = f"; retry after {retry_after_s:g} s" if retry_after_s is not None else ""
        return RateLimitError(f"{what} (rate limited{wait})", retry_after_s=retry_after_s, **kw)
    if status_code >= 500:
        return ServerError(f"{what} (the server failed; retried with backoff, try again later)", **kw)
    if status_code in (400, 422):
        return BadRequestError(f"{what} (the request was invalid; it is not retried)", **kw)
    return HTTPStatusError(what, **kw)


def status_error(r: httpx.Response) -> HTTPStatusError | None:
    """Our error for an error response (status ≥ 400), with the server's message (``docs/api.md``
    §Errors); None for any other status."""
    if r.status_code < 400:
        return None
    detail = ""
    try:
        body = r.json()
        if isinstance(body, dict):
            detail = str(body.get("message") or body.get("detail") or body.get("error") or "")[:1000]
    except (ValueError, UnicodeDecodeError, RecursionError):
        detail = r.text[:300].strip() if r.content else ""
    url = str(r.request.url) if r.request is not None else ""
    return error_for_status(r.status_code, detail, url, parse_retry_after(r.headers.get(RETRY_AFTER_HEADER)))


# --- answers → results ----------------------------------------------------------------------------------


def json_body(r: httpx.Response, what: str) -> Any:
    """The response's JSON; :class:`ProtocolError` if it is not JSON."""
    try:
        return r.json()
    except (ValueError, UnicodeDecodeError):
        raise ProtocolError(f"{what}: the server's answer is not JSON ({r.headers.get('content-type')})") from None
    except RecursionError:
        raise ProtocolError(f"{what}: the server's JSON nests too deep to read") from None


class BoundedBody:
    """An answer's body read to at most ``cap`` bytes: a declared ``Content-Length`` over it is refused before
    a byte is read, a body that grows past it as it arrives (chunked, or decompressed) is refused then
    (:class:`ProtocolError` naming ``what``). :meth:`response` gives the answer back with its body in memory."""

    def __init__(self, r: httpx.Response, cap: int, what: str) -> None:
        self.r, self.cap, self.what = r, cap, what
        self.parts: list[bytes] = []
        self.n = 0
        declared = r.headers.get("content-length")
        if declared is not None and not r.headers.get("content-encoding"):
            try:
                n = int(declared)
            except ValueError:
                n = -1
            if n > cap:
                raise ProtocolError(f"{what}: the server declares {n} bytes, more than the {cap} this answer may "
                                    "have; refused unread")

    def add(self, chunk: bytes) -> None:
        self.n += len(chunk)
        if self.n > self.cap:
            raise ProtocolError(f"{self.what}: the answer grew past the {self.cap} bytes it may have; refused")
        self.parts.append(chunk)

    def response(self) -> httpx.Response:
        import httpx

        r = self.r
        drop = {b"content-encoding", b"content-length", b"transfer-encoding"}
        headers = [(k, v) for k, v in r.headers.raw if k.lower() not in drop]
        return httpx.Response(r.status_code, headers=headers, content=b"".join(self.parts), request=r.request)


def datasets_of(body: Any) -> list[dict[str, Any]]:
    """The list of ``GET /v1/datasets``."""
    if not isinstance(body, dict) or not isinstance(body.get("datasets"), list):
        raise ProtocolError(f"GET {DATASETS_PATH}: expected {{'datasets': [...]}}")
    return list(body["datasets"])


def tilejson_of(dataset: str, info: Any) -> dict[str, Any]:
    """The TileJSON of ``GET /v1/datasets/{id}``."""
    if not isinstance(info, dict):
        raise ProtocolError(f"dataset {dataset!r}: TileJSON is not an object")
    return info


def check_tile_response(tile: TileId, r: httpx.Response, expected_etag: str | None) -> tuple[bytes, str]:
    """The verified payload and its ETag from a tile response; :class:`IntegrityError` if it fails."""
    payload = r.content
    try:
        verify_tile(payload, expect=tile)
    except TileFormatError as exc:
        raise IntegrityError(f"tile {tile} from {r.request.url}: {exc}") from None
    actual = etag_of(payload)
    sent = r.headers.get(ETAG_HEADER)
    if sent is not None and sent.removeprefix(WEAK_ETAG_PREFIX) != actual:
        raise IntegrityError(f"tile {tile}: payload hashes to {actual} but the server's ETag is {sent}")
    if expected_etag is not None and expected_etag != actual:
        raise IntegrityError(f"tile {tile}: payload hashes to {actual} but the manifest says {expected_etag}")
    return payload, actual


def parse_fix(data: Any, what: str) -> Fix:
    """A fix of ``POST /v1/match``; :class:`ProtocolError` if it does not parse."""
    from shadowmatch.core.match.fix import Fix

    try:
        return Fix.model_validate(data)
    except ValueError as exc:
        raise ProtocolError(f"{what}: the server's fix does not parse: {exc}") from None


def parse_fixes(data: Any, what: str) -> list[Fix]:
    """The fixes of ``POST /v1/match/batch``."""
    if not isinstance(data, dict) or not isinstance(data.get("fixes"), list):
        raise ProtocolError(f"{what}: expected {{'fixes': [...]}} from the server")
    return [parse_fix(f, what) for f in data["fixes"]]


# --- request bodies -------------------------------------------------------------------------------------


def match_body(dataset: str | None, epochs: list[Epoch], overrides: dict[str, Any], *, batch: bool) -> dict[str, Any]:
    """The JSON body of ``POST /v1/match`` (one epoch) or, with ``batch``, ``/v1/match/batch``."""
    as_json = [json.loads(e.model_dump_json(exclude_none=True)) for e in epochs]
    body: dict[str, Any] = {"epochs": as_json} if batch else {"epoch": as_json[0]}
    if dataset is not None:
        body["dataset"] = check_dataset_id(dataset)
    if overrides:
        body["config"] = overrides
    return body
