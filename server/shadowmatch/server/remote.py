"""Archives where a fleet keeps them: byte sources over HTTP(S) range requests and fsspec, with a block cache.

The core reads archives through a :class:`~shadowmatch.core.bytesource.ByteSource` and does no network I/O;
this module gives it the network ones, so that replicas can share one archive in object storage or behind
a CDN::

    SHADOWMATCH_ARCHIVES='city=https://tiles.example.org/city-3b9f0c.pmtiles'
    SHADOWMATCH_ARCHIVES='city=s3://bucket/city-3b9f0c.pmtiles'     # needs fsspec + s3fs

- :class:`HttpRangeSource`: ``http://`` and ``https://`` with ``Range`` requests (stdlib ``http.client``, one
  kept-alive connection per thread). The ETag (or, without one, Last-Modified) and the size seen when the
  archive was opened are checked on every answer, and sent as ``If-Match``: an archive replaced under
  a running server is an error, never a mix of two builds.
- :class:`FsspecSource`: any other URL fsspec knows (``s3://``, ``gs://``, ``memory://``…), when fsspec
  (and the filesystem's package, e.g. s3fs) is installed: the optional extra ``shadowmatch-server[remote]``.
- :class:`BlockCache`: both read through a bounded LRU of aligned blocks (``SHADOWMATCH_REMOTE_BLOCK_KIB``,
  ``SHADOWMATCH_REMOTE_CACHE_MB``), so a tile read twice is fetched once and neighbouring tiles
  (PMTiles stores tiles in Hilbert order) often share a fetch.

Every failure (server down, an error status, ``Range`` ignored, a short answer, the file changed) is an
:class:`~shadowmatch.core.errors.ArchiveSourceError` naming the URL and the bytes (503 ``archive_unavailable``
over HTTP).
"""

from __future__ import annotations

import contextlib
import http.client
import re
import ssl
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit

from shadowmatch.core.bytesource import ByteSource, FileSource
from shadowmatch.core.errors import ArchiveError, ArchiveSourceError

__all__ = [
    "DEFAULT_BLOCK_BYTES",
    "DEFAULT_CACHE_BYTES",
    "BlockCache",
    "FsspecSource",
    "HttpRangeSource",
    "is_url",
    "open_source",
]

DEFAULT_BLOCK_BYTES = 64 * 1024
"""Block size of the remote cache [bytes]: one range request fetches whole blocks."""
DEFAULT_CACHE_BYTES = 32 * 1024 * 1024
"""Blocks kept per remote archive [bytes]."""

_URL_RE = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_CONTENT_RANGE_RE = re.compile(r"^bytes (\d+)-(\d+)/(\d+|\*)$")


def is_url(text: str) -> bool:
    """True when ``text`` names an archive by URL (``scheme://…``) rather than a local path."""
    return bool(_URL_RE.match(text))


class BlockCache:
    """A bounded LRU of aligned blocks in front of ``fetch(offset, length) -> bytes`` (thread-safe).

    ``read(offset, length)`` fetches the missing blocks of a request in one call per contiguous gap; a
    request larger than a quarter of the cache goes straight to ``fetch`` and is not kept.
    """

    def __init__(self, fetch: Callable[[int, int], bytes], size: int, *, block_bytes: int = DEFAULT_BLOCK_BYTES,
                 cache_bytes: int = DEFAULT_CACHE_BYTES) -> None:
        if block_bytes < 512:
            raise ArchiveError(f"remote block size must be at least 512 bytes, got {block_bytes}")
        self._fetch = fetch
        self.size = size
        self.block_bytes = block_bytes
        self.cache_bytes = max(0, cache_bytes)
        self._blocks: OrderedDict[int, bytes] = OrderedDict()
        self._held = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0
        self.fetches = 0
        self.bytes_fetched = 0

    @property
    def held_bytes(self) -> int:
        return self._held

    def peek(self, offset: int, length: int) -> bytes | None:
        """The bytes if every block is cached (no I/O), else None."""
        b = self.block_bytes
        first, last = offset // b, (offset + length - 1) // b if length else offset // b
        with self._lock:
            parts = []
            for i in range(first, last + 1):
                blk = self._blocks.get(i)
                if blk is None:
                    return None
                self._blocks.move_to_end(i)
                parts.append(blk)
            self.hits += 1
        return _slice(parts, offset - first * b, length)

    def read(self, offset: int, length: int) -> bytes:
        if length <= 0:
            return b""
        hit = self.peek(offset, length)
        if hit is not None:
            return hit
        if length > self.cache_bytes // 4:
            self._count(length)
            return self._fetch(offset, length)
        b = self.block_bytes
        first, last = offset // b, (offset + length - 1) // b
        with self._lock:
            have = {i: self._blocks[i] for i in range(first, last + 1) if i in self._blocks}
            self.misses += 1
        i = first
        while i <= last:  # fetch each run of missing blocks with one request
            if i in have:
                i += 1
                continue
            j = i
            while j + 1 <= last and j + 1 not in have:
                j += 1
            start = i * b
            end = min(self.size, (j + 1) * b)
            self._count(end - start)
            data = self._fetch(start, end - start)
            for k in range(i, j + 1):
                have[k] = data[(k - i) * b : (k - i + 1) * b]
            i = j + 1
        with self._lock:
            for k in range(first, last + 1):
                if k not in self._blocks:
                    self._blocks[k] = have[k]
                    self._held += len(have[k])
            while self._held > self.cache_bytes and self._blocks:
                _, blk = self._blocks.popitem(last=False)
                self._held -= len(blk)
        return _slice([have[k] for k in range(first, last + 1)], offset - first * b, length)

    def _count(self, n: int) -> None:
        with self._lock:
            self.fetches += 1
            self.bytes_fetched += n

    def clear(self) -> None:
        with self._lock:
            self._blocks.clear()
            self._held = 0


def _slice(parts: list[bytes], start: int, length: int) -> bytes:
    if len(parts) == 1:
        return parts[0][start : start + length]
    return b"".join(parts)[start : start + length]


class _CachedSource:
    """What the remote byte sources share: the ByteSource interface over a :class:`BlockCache` (``url``,
    ``_size``, ``_closed`` and ``cache`` set by the subclass)."""

    url: str
    _size: int
    _closed: bool
    cache: BlockCache

    @property
    def name(self) -> str:
        return self.url

    @property
    def size(self) -> int:
        return self._size

    @property
    def closed(self) -> bool:
        return self._closed

    def read(self, offset: int, length: int) -> bytes:
        if self._closed:
            raise ArchiveError(f"{self.url}: the archive is closed")
        return self.cache.read(offset, length)

    def read_cached(self, offset: int, length: int) -> bytes | None:
        """The bytes when the block cache holds them all (no I/O: safe on an event loop), else None."""
        return None if self._closed else self.cache.peek(offset, length)


class HttpRangeSource(_CachedSource):
    """An archive on an HTTP(S) server, read with ``Range`` requests through a :class:`BlockCache`.

    Opening fetches the first block (the PMTiles header and, usually, the root directory) and records the
    archive's size (``Content-Range``), ETag and Last-Modified. Every later answer must be a ``206`` for
    exactly the bytes asked, of a file of that size with that validator; requests carry ``If-Match`` with a
    strong ETag (a changed file then answers ``412``).
    """

    def __init__(self, url: str, *, block_bytes: int = DEFAULT_BLOCK_BYTES, cache_bytes: int = DEFAULT_CACHE_BYTES,
                 timeout_s: float = 10.0) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ArchiveError(f"archive URL {url!r}: expected http://host/path or https://host/path")
        self.url = url
        self._https = parts.scheme == "https"
        self._host = parts.hostname
        try:
            self._port = parts.port
        except ValueError:
            raise ArchiveError(f"archive URL {url!r}: the port is not a number in [0, 65535]") from None
        self._target = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
        self.timeout_s = timeout_s
        self._local = threading.local()
        self._conns: list[http.client.HTTPConnection] = []
        self._conns_lock = threading.Lock()
        self._closed = False
        self.etag: str | None = None
        self.last_modified: str | None = None
        self._size = -1
        head = self._get(0, block_bytes, opening=True)  # sets size, etag, last_modified
        self.cache = BlockCache(self._fetch, self._size, block_bytes=block_bytes, cache_bytes=cache_bytes)
        with self.cache._lock:  # keep what opening fetched
            for k in range(0, len(head), block_bytes):
                blk = head[k : k + block_bytes]
                if len(blk) == block_bytes or k + len(blk) == self._size:
                    self.cache._blocks[k // block_bytes] = blk
                    self.cache._held += len(blk)

    def close(self) -> None:
        self._closed = True
        with self._conns_lock:
            for c in self._conns:
                c.close()
            self._conns.clear()
        if hasattr(self, "cache"):
            self.cache.clear()

    # -- HTTP ---------------------------------------------------------------------------------------
    def _conn(self) -> http.client.HTTPConnection:
        c: http.client.HTTPConnection | None = getattr(self._local, "conn", None)
        if c is None:
            if self._https:
                c = http.client.HTTPSConnection(self._host, self._port, timeout=self.timeout_s,
                                                context=ssl.create_default_context())
            else:
                c = http.client.HTTPConnection(self._host, self._port, timeout=self.timeout_s)
            self._local.conn = c
            with self._conns_lock:
                self._conns.append(c)
        return c

    def _drop_conn(self) -> None:
        c = getattr(self._local, "conn", None)
        if c is not None:
            c.close()
            self._local.conn = None
            with self._conns_lock, contextlib.suppress(ValueError):
                self._conns.remove(c)

    def _fetch(self, offset: int, length: int) -> bytes:
        if self._closed:
            raise ArchiveError(f"{self.url}: the archive is closed")
        return self._get(offset, length)

    def _get(self, offset: int, length: int, *, opening: bool = False) -> bytes:
        what = f"bytes {offset}..{offset + length} of {self.url}"
        headers = {"Range": f"bytes={offset}-{offset + length - 1}", "Accept-Encoding": "identity"}
        if self.etag and not self.etag.startswith("W/"):
            headers["If-Match"] = self.etag
        for attempt in (0, 1):  # a kept-alive connection the server closed meanwhile: once more on a new one
            conn = self._conn()
            reused = getattr(conn, "sock", None) is not None
            try:
                conn.request("GET", self._target, headers=headers)
                resp = conn.getresponse()
                body = resp.read()
            except (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError) as exc:
                self._drop_conn()
                if attempt == 0 and reused:
                    continue
                raise ArchiveSourceError(f"cannot read {what}: the connection was closed ({type(exc).__name__})") from None
            except http.client.IncompleteRead as exc:
                self._drop_conn()
                raise ArchiveSourceError(f"cannot read {what}: the answer was truncated after {len(exc.partial)} "
                                         f"bytes of {len(exc.partial) + (exc.expected or 0)}") from None
            except TimeoutError:
                self._drop_conn()
                raise ArchiveSourceError(f"cannot read {what}: no answer within {self.timeout_s:g} s") from None
            except (OSError, http.client.HTTPException) as exc:
                self._drop_conn()
                reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
                raise ArchiveSourceError(f"cannot read {what}: {reason}") from None
            if resp.will_close:
                self._drop_conn()
            return self._check(resp, body, offset, length, what, opening)
        raise AssertionError("unreachable")

    def _check(self, resp: http.client.HTTPResponse, body: bytes, offset: int, length: int, what: str,
               opening: bool) -> bytes:
        status = resp.status
        if status == 412:
            raise ArchiveSourceError(f"{self.url} changed on the server since it was opened (ETag {self.etag} no "
                                     "longer matches): restart the server on the new archive")
        if status == 416 and opening:
            raise ArchiveSourceError(f"{self.url} is empty, not a PMTiles archive")
        if status == 200:
            raise ArchiveSourceError(f"{self.url}: the server ignored the Range request (200 with the whole file, "
                                     f"{len(body)} bytes): serve the archive from a server that answers byte ranges "
                                     "(206)")
        if status != 206:
            reason = resp.reason or ""
            raise ArchiveSourceError(f"cannot read {what}: HTTP {status} {reason}".rstrip())
        m = _CONTENT_RANGE_RE.match(resp.headers.get("Content-Range", "").strip())
        if m is None:
            raise ArchiveSourceError(f"cannot read {what}: a 206 without a valid Content-Range "
                                     f"({resp.headers.get('Content-Range')!r})")
        start, end, total_s = int(m.group(1)), int(m.group(2)), m.group(3)
        etag = resp.headers.get("ETag")
        last_mod = resp.headers.get("Last-Modified")
        if opening:
            if total_s == "*":
                raise ArchiveSourceError(f"{self.url}: the server does not say the file's size (Content-Range "
                                         "'*'): cannot read a PMTiles archive from it")
            self._size = int(total_s)
            self.etag, self.last_modified = etag, last_mod
        else:
            changed = ((total_s != "*" and int(total_s) != self._size)
                       or (self.etag is not None and etag is not None and etag != self.etag)
                       or (self.etag is None and self.last_modified is not None and last_mod is not None
                           and last_mod != self.last_modified))
            if changed:
                raise ArchiveSourceError(
                    f"{self.url} changed on the server since it was opened (size {self._size} → {total_s}, ETag "
                    f"{self.etag} → {etag}): restart the server on the new archive")
        want_end = min(offset + length, self._size) - 1
        if start != offset or end != want_end or len(body) != end - start + 1:
            raise ArchiveSourceError(f"cannot read {what}: the server answered bytes {start}..{end + 1} with "
                                     f"{len(body)} bytes of body (a truncated or wrong range)")
        return body


class FsspecSource(_CachedSource):
    """An archive at any URL fsspec opens (``s3://``, ``gs://``, ``memory://``…), through a :class:`BlockCache`.

    Needs fsspec and the filesystem's own package (s3fs for ``s3://``): ``pip install 'shadowmatch-server[remote]'``.
    The size and ETag (where the filesystem reports one) seen when opened are checked again on each fetch's
    answer size; a changed object is an :class:`ArchiveSourceError`.
    """

    def __init__(self, url: str, *, block_bytes: int = DEFAULT_BLOCK_BYTES, cache_bytes: int = DEFAULT_CACHE_BYTES) -> None:
        try:
            import fsspec
        except ImportError:
            raise ArchiveError(f"archive {url}: URLs other than http(s):// need fsspec (pip install "
                               "'shadowmatch-server[remote]', and s3fs for s3://)") from None
        self.url = url
        try:
            fs, path = fsspec.core.url_to_fs(url)
        except (ImportError, ValueError) as exc:
            raise ArchiveError(f"archive {url}: fsspec cannot open this URL ({exc})") from None
        self._fs: Any = fs
        self._path: str = path
        try:
            info = fs.info(path)
        except FileNotFoundError:
            raise ArchiveSourceError(f"archive {url} does not exist") from None
        except Exception as exc:  # the filesystem's own errors (credentials, network)
            raise ArchiveSourceError(f"cannot open archive {url}: {type(exc).__name__}: {exc}") from None
        self._size = int(info.get("size") or 0)
        self.etag = info.get("ETag") or info.get("etag")
        self._closed = False
        if self._size <= 0:
            raise ArchiveError(f"{url} is empty, not a PMTiles archive")
        self.cache = BlockCache(self._fetch, self._size, block_bytes=block_bytes, cache_bytes=cache_bytes)

    def close(self) -> None:
        self._closed = True
        self.cache.clear()

    def _fetch(self, offset: int, length: int) -> bytes:
        what = f"bytes {offset}..{offset + length} of {self.url}"
        try:
            data = bytes(self._fs.cat_file(self._path, start=offset, end=offset + length))
        except FileNotFoundError:
            raise ArchiveSourceError(f"cannot read {what}: the object no longer exists") from None
        except Exception as exc:
            raise ArchiveSourceError(f"cannot read {what}: {type(exc).__name__}: {exc}") from None
        want = min(offset + length, self._size) - offset
        if len(data) != want:
            raise ArchiveSourceError(f"cannot read {what}: got {len(data)} bytes (truncated, or the object changed "
                                     "since it was opened)")
        return data


def open_source(location: str, *, block_bytes: int = DEFAULT_BLOCK_BYTES, cache_bytes: int = DEFAULT_CACHE_BYTES,
                timeout_s: float = 10.0) -> ByteSource:
    """The byte source for an archive location: a local path (memory-mapped), an http(s) URL, or an fsspec URL."""
    if not is_url(location):
        return FileSource(location)
    scheme = location.split("://", 1)[0].lower()
    if scheme in ("http", "https"):
        return HttpRangeSource(location, block_bytes=block_bytes, cache_bytes=cache_bytes, timeout_s=timeout_s)
    if scheme == "file":
        return FileSource(urlsplit(location).path)
    return FsspecSource(location, block_bytes=block_bytes, cache_bytes=cache_bytes)
