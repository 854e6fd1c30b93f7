"""Archives where a fleet keeps them: byte sources over HTTP(S) range requests and fsspec, with a block cache.

The core reads archives through a :class:`~shadowmatch.core.tiles.bytesource.ByteSource` and does no network I/O;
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

Bounded whatever the other end does: a read takes at most the bytes asked (an answer declaring more is refused
unread) and at most ``SHADOWMATCH_REMOTE_TIMEOUT_S`` in all (connection, headers and body: a dripping server is
cut off). Tile payloads read through these sources are checked against their CRC before they are served or
kept (:class:`~shadowmatch.server.datasets.Dataset`).

Every failure (server down, an error status, ``Range`` ignored, a short or an oversized answer, the deadline,
the file changed) is an :class:`~shadowmatch.core.errors.ArchiveSourceError` naming the URL without its secrets
(:func:`~shadowmatch.server.redact.redact_url`: no ``user:password@``, no query string) and the bytes (503
``archive_unavailable`` over HTTP). Each source's :class:`SourceHealth` logs a failure when it starts, every
five minutes while it lasts and when it ends, not once per failing request.
"""

from __future__ import annotations

import base64
import concurrent.futures
import contextlib
import heapq
import http.client
import logging
import os
import re
import socket
import ssl
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any
from urllib.parse import unquote, urlsplit

from shadowmatch.core.errors import ArchiveError, ArchiveSourceError
from shadowmatch.core.tiles.bytesource import ByteSource, FileSource
from shadowmatch.server.redact import redact_url, scrub

__all__ = [
    "DEFAULT_BLOCK_BYTES",
    "DEFAULT_CACHE_BYTES",
    "BlockCache",
    "FsspecSource",
    "HttpRangeSource",
    "SourceHealth",
    "is_url",
    "open_source",
]

DEFAULT_BLOCK_BYTES = 64 * 1024
"""Block size of the remote cache [bytes]: one range request fetches whole blocks."""
DEFAULT_CACHE_BYTES = 32 * 1024 * 1024
"""Blocks kept per remote archive [bytes]."""

log = logging.getLogger("shadowmatch.server")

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

    def discard(self, offset: int, length: int) -> None:
        """Drop the blocks holding bytes ``offset..offset + length`` (bytes found corrupt: fetch them again)."""
        b = self.block_bytes
        with self._lock:
            for i in range(offset // b, (offset + max(1, length) - 1) // b + 1):
                blk = self._blocks.pop(i, None)
                if blk is not None:
                    self._held -= len(blk)

    def clear(self) -> None:
        with self._lock:
            self._blocks.clear()
            self._held = 0


def _slice(parts: list[bytes], start: int, length: int) -> bytes:
    if len(parts) == 1:
        return parts[0][start : start + length]
    return b"".join(parts)[start : start + length]


class SourceHealth:
    """How the reads of one remote archive are going, logged when that changes: the first failure (an ERROR
    line), a reminder every :attr:`REPEAT_S` seconds while it lasts, and the recovery (a WARNING line), never
    once per failing request (``/readyz`` asks the origin itself: the sources' ``probe``)."""

    REPEAT_S = 300.0
    """Seconds between two log lines about the same ongoing failure."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._lock = threading.Lock()
        self.failing_since: float | None = None  # time.monotonic() of the first failure of the current run
        self.n_failed = 0
        self.last_error: str | None = None
        self._logged_at = 0.0
        self._n_at_log = 0
        self._kind = "read"

    @property
    def failing(self) -> bool:
        return self.failing_since is not None

    def failed(self, message: str, kind: str = "read") -> None:
        """A failure: ``kind`` ``"read"`` (the bytes could not be had) or ``"corrupt"`` (they came, and failed
        their check). A run of failures ends with an :meth:`ok` of its first failure's kind: a corrupting
        origin answers every read, so only bytes that pass their check end its run."""
        with self._lock:
            now = time.monotonic()
            self.n_failed += 1
            self.last_error = message
            first = self.failing_since is None or kind != self._kind  # a new run, or another kind of failure
            if first:
                self.failing_since = now
                self._kind = kind
            if not (first or now - self._logged_at >= self.REPEAT_S):
                return
            n_since = self.n_failed - self._n_at_log
            self._logged_at, self._n_at_log = now, self.n_failed
        if first:
            log.error("archive unavailable: %s", message, extra={"event": "archive_unavailable"})
        else:
            log.error("archive still unavailable (%d failed reads in the last %.0f s): %s", n_since, self.REPEAT_S,
                      message, extra={"event": "archive_unavailable"})

    def ok(self, kind: str = "read") -> None:
        """A success of ``kind`` (see :meth:`failed`)."""
        if self.failing_since is None or self._kind != kind:
            return
        with self._lock:
            if self.failing_since is None:
                return
            down_s, n = time.monotonic() - self.failing_since, self.n_failed
            self.failing_since, self.n_failed, self.last_error, self._n_at_log = None, 0, None, 0
        log.warning("archive %s: reads succeed again after %d failed reads over %.0f s", self.name, n, down_s,
                    extra={"event": "archive_available"})


class _CachedSource:
    """What the remote byte sources share: the ByteSource interface over a :class:`BlockCache` (``url``,
    ``_name``, ``_size``, ``_closed``, ``cache`` and ``health`` set by the subclass). ``name`` is the URL
    without its secrets (:func:`~shadowmatch.server.redact.redact_url`): what every message shows."""

    url: str
    _name: str
    _size: int
    _closed: bool
    cache: BlockCache
    health: SourceHealth

    @property
    def name(self) -> str:
        return self._name

    @property
    def size(self) -> int:
        return self._size

    @property
    def closed(self) -> bool:
        return self._closed

    def read(self, offset: int, length: int) -> bytes:
        if self._closed:
            raise ArchiveError(f"{self.name}: the archive is closed")
        return self.cache.read(offset, length)

    def read_cached(self, offset: int, length: int) -> bytes | None:
        """The bytes when the block cache holds them all (no I/O: safe on an event loop), else None."""
        return None if self._closed else self.cache.peek(offset, length)

    def forget(self, offset: int, length: int) -> None:
        """Drop the cached blocks holding these bytes (they failed a check: the next read fetches them again)."""
        self.cache.discard(offset, length)

    def _watched(self, fetch: Callable[[], bytes]) -> bytes:
        """``fetch()``, its outcome told to :attr:`health`."""
        try:
            data = fetch()
        except ArchiveSourceError as exc:
            self.health.failed(str(exc))
            raise
        self.health.ok()
        return data


def _cut(conn: http.client.HTTPConnection) -> None:
    """A request's deadline passed: shut its socket, so that whatever read is waiting returns now."""
    sock = conn.sock
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)


class _Watchdog:
    """The total deadline of every remote request in this process: one daemon thread that shuts the socket of a
    request still running at its deadline (a ``threading.Timer`` per request cost a thread start per fetch, and
    halved the throughput of tile reads that miss the block cache). :meth:`arm` before the request,
    :meth:`disarm` after it, a few microseconds each."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._heap: list[tuple[float, int]] = []
        self._live: dict[int, http.client.HTTPConnection] = {}
        self._n = 0
        self._pid = -1

    def arm(self, deadline: float, conn: http.client.HTTPConnection) -> int:
        with self._cv:
            if self._pid != os.getpid():  # first use, or a forked child: its own thread
                self._heap.clear()
                self._live.clear()
                self._pid = os.getpid()
                threading.Thread(target=self._run, name="shadowmatch-remote-deadlines", daemon=True).start()
            self._n += 1
            token = self._n
            self._live[token] = conn
            heapq.heappush(self._heap, (deadline, token))
            if self._heap[0][1] == token:
                self._cv.notify()
        return token

    def disarm(self, token: int) -> None:
        with self._cv:
            self._live.pop(token, None)  # its heap entry is dropped when it comes up

    def _run(self) -> None:
        with self._cv:
            while True:
                while self._heap and self._heap[0][1] not in self._live:
                    heapq.heappop(self._heap)
                if not self._heap:
                    self._cv.wait()
                    continue
                deadline, token = self._heap[0]
                wait_s = deadline - time.monotonic()
                if wait_s > 0:
                    self._cv.wait(wait_s)
                    continue
                heapq.heappop(self._heap)
                _cut(self._live.pop(token))


_WATCHDOG = _Watchdog()


class HttpRangeSource(_CachedSource):
    """An archive on an HTTP(S) server, read with ``Range`` requests through a :class:`BlockCache`.

    Opening fetches the first block (the PMTiles header and, usually, the root directory) and records the
    archive's size (``Content-Range``), ETag and Last-Modified. Every later answer must be a ``206`` for
    exactly the bytes asked, of a file of that size with that validator; requests carry ``If-Match`` with a
    strong ETag (a changed file then answers ``412``).

    Bounded whatever the server does: its status and headers are checked before any byte of the body is
    read (a ``200``, a wrong ``Content-Range`` or a ``Content-Length`` other than the range's are refused
    unread), at most the bytes asked are read, and every read has a total deadline of ``timeout_s``
    (connection, headers and body together: a server dripping its answer is cut off at the deadline).
    Credentials in the URL (``user:password@``) are sent as HTTP Basic authentication; neither they nor the
    query string appear in any message (:attr:`name`).
    """

    def __init__(self, url: str, *, block_bytes: int = DEFAULT_BLOCK_BYTES, cache_bytes: int = DEFAULT_CACHE_BYTES,
                 timeout_s: float = 10.0) -> None:
        self.url = url
        self._name = redact_url(url)
        try:
            parts = urlsplit(url)
            port = parts.port
        except ValueError:
            raise ArchiveError(f"archive URL {self.name!r}: the port is not a number in [0, 65535]") from None
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ArchiveError(f"archive URL {self.name!r}: expected http://host/path or https://host/path")
        self._https = parts.scheme == "https"
        self._host = parts.hostname
        self._port = port
        self._target = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
        self._auth: str | None = None
        if parts.username is not None:
            pair = f"{unquote(parts.username)}:{unquote(parts.password or '')}".encode()
            self._auth = "Basic " + base64.b64encode(pair).decode("ascii")
        self.timeout_s = timeout_s
        self.health = SourceHealth(self._name)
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

    def probe(self) -> None:
        """Read the first block from the server, past the cache, within the deadline: :class:`ArchiveSourceError`
        if the archive cannot be read now, in time, or changed since it was opened (what ``/readyz`` asks)."""
        self._watched(lambda: self._get(0, min(self._size, self.cache.block_bytes)))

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
            raise ArchiveError(f"{self.name}: the archive is closed")
        return self._watched(lambda: self._get(offset, length))

    def _get(self, offset: int, length: int, *, opening: bool = False) -> bytes:
        what = f"bytes {offset}..{offset + length} of {self.name}"
        headers = {"Range": f"bytes={offset}-{offset + length - 1}", "Accept-Encoding": "identity"}
        if self.etag and not self.etag.startswith("W/"):
            headers["If-Match"] = self.etag
        if self._auth is not None:
            headers["Authorization"] = self._auth
        deadline = time.monotonic() + self.timeout_s
        late = f"cannot read {what}: no complete answer within {self.timeout_s:g} s"
        for attempt in (0, 1):  # a kept-alive connection the server closed meanwhile: once more on a new one
            conn = self._conn()
            reused = getattr(conn, "sock", None) is not None
            left = deadline - time.monotonic()
            if left <= 0:
                self._drop_conn()
                raise ArchiveSourceError(late)
            token = _WATCHDOG.arm(deadline, conn)
            try:
                conn.timeout = left  # connecting, then each socket read; the watchdog keeps the total deadline
                if conn.sock is not None:
                    conn.sock.settimeout(left)
                conn.request("GET", self._target, headers=headers)
                resp = conn.getresponse()
                want = self._check(resp, offset, length, what, opening)  # before a byte of the body is read
                body = resp.read(want)
                if len(body) == want and resp.read(1):
                    self._drop_conn()
                    raise ArchiveSourceError(f"cannot read {what}: the server sent more than the {want} bytes of the "
                                             "range it declared")
            except ArchiveSourceError:
                raise
            except (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError) as exc:
                self._drop_conn()
                if time.monotonic() >= deadline:
                    raise ArchiveSourceError(late) from None
                if attempt == 0 and reused:
                    continue
                raise ArchiveSourceError(f"cannot read {what}: the connection was closed ({type(exc).__name__})") from None
            except http.client.IncompleteRead as exc:
                self._drop_conn()
                if time.monotonic() >= deadline:
                    raise ArchiveSourceError(late) from None
                raise ArchiveSourceError(f"cannot read {what}: the answer was truncated after {len(exc.partial)} "
                                         f"bytes of {len(exc.partial) + (exc.expected or 0)}") from None
            except TimeoutError:
                self._drop_conn()
                raise ArchiveSourceError(late) from None
            except (OSError, http.client.HTTPException) as exc:
                self._drop_conn()
                if time.monotonic() >= deadline:
                    raise ArchiveSourceError(late) from None
                reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
                raise ArchiveSourceError(f"cannot read {what}: {scrub(reason, self.url)}") from None
            finally:
                _WATCHDOG.disarm(token)
            if len(body) != want:
                self._drop_conn()
                if time.monotonic() >= deadline:
                    raise ArchiveSourceError(late)
                raise ArchiveSourceError(f"cannot read {what}: the answer was truncated after {len(body)} bytes of "
                                         f"{want}")
            if resp.will_close:
                self._drop_conn()
            return body
        raise AssertionError("unreachable")

    def _check(self, resp: http.client.HTTPResponse, offset: int, length: int, what: str, opening: bool) -> int:
        """Check an answer's status and headers, before its body is read; returns the body's length [bytes].
        An answer refused here is not read: its connection is dropped."""
        try:
            return self._check_head(resp, offset, length, what, opening)
        except ArchiveSourceError:
            self._drop_conn()
            raise

    def _check_head(self, resp: http.client.HTTPResponse, offset: int, length: int, what: str, opening: bool) -> int:
        status = resp.status
        declared = resp.headers.get("Content-Length")
        if status == 412:
            raise ArchiveSourceError(f"{self.name} changed on the server since it was opened (ETag {self.etag} no "
                                     "longer matches): restart the server on the new archive")
        if status == 416 and opening:
            raise ArchiveSourceError(f"{self.name} is empty, not a PMTiles archive")
        if status == 200:
            size = f", {declared} bytes" if declared else ""
            raise ArchiveSourceError(f"{self.name}: the server ignored the Range request (200 with the whole file"
                                     f"{size}, not read): serve the archive from a server that answers byte ranges "
                                     "(206)")
        if status != 206:
            reason = resp.reason or ""
            raise ArchiveSourceError(f"cannot read {what}: HTTP {status} {reason}".rstrip())
        m = _CONTENT_RANGE_RE.match(resp.headers.get("Content-Range", "").strip())
        if m is None:
            raise ArchiveSourceError(f"cannot read {what}: a 206 without a valid Content-Range "
                                     f"({resp.headers.get('Content-Range', '')[:80]!r})")
        start, end, total_s = int(m.group(1)), int(m.group(2)), m.group(3)
        etag = resp.headers.get("ETag")
        last_mod = resp.headers.get("Last-Modified")
        if opening:
            if total_s == "*":
                raise ArchiveSourceError(f"{self.name}: the server does not say the file's size (Content-Range "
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
                    f"{self.name} changed on the server since it was opened (size {self._size} → {total_s}, ETag "
                    f"{self.etag} → {etag}): restart the server on the new archive")
        want_end = min(offset + length, self._size) - 1
        if start != offset or end != want_end:
            raise ArchiveSourceError(f"cannot read {what}: the server answered bytes {start}..{end + 1} (a wrong "
                                     "range)")
        want = end - start + 1
        if declared is not None and declared.strip() != str(want):
            raise ArchiveSourceError(f"cannot read {what}: the server declares a body of {declared.strip()[:24]} "
                                     f"bytes for a range of {want}: refused unread")
        return want


_FSSPEC_THREADS = 8
"""Threads reading from fsspec filesystems at once (all archives); a read past its deadline leaves its thread
to the filesystem's own timeout and answers at once."""
_fsspec_pool: concurrent.futures.ThreadPoolExecutor | None = None
_fsspec_pool_lock = threading.Lock()


def _in_pool(fn: Callable[[], Any], timeout_s: float, late: str) -> Any:
    """``fn()`` in the fsspec thread pool, waited for at most ``timeout_s``: :class:`ArchiveSourceError`
    ``late`` past it."""
    global _fsspec_pool
    with _fsspec_pool_lock:
        if _fsspec_pool is None:
            _fsspec_pool = concurrent.futures.ThreadPoolExecutor(_FSSPEC_THREADS, thread_name_prefix="shadowmatch-fsspec")
        pool = _fsspec_pool
    fut = pool.submit(fn)
    try:
        return fut.result(timeout=timeout_s)
    except concurrent.futures.TimeoutError:
        fut.cancel()
        raise ArchiveSourceError(late) from None


class FsspecSource(_CachedSource):
    """An archive at any URL fsspec opens (``s3://``, ``gs://``, ``memory://``…), through a :class:`BlockCache`.

    Needs fsspec and the filesystem's own package (s3fs for ``s3://``): ``pip install 'shadowmatch-server[remote]'``.
    The size and ETag (where the filesystem reports one) seen when opened are checked again on each fetch's
    answer size; a changed object is an :class:`ArchiveSourceError`. Every call into the filesystem (opening,
    each fetch) has a total deadline of ``timeout_s``; a fetch that returns other than the bytes asked is
    refused.
    """

    def __init__(self, url: str, *, block_bytes: int = DEFAULT_BLOCK_BYTES, cache_bytes: int = DEFAULT_CACHE_BYTES,
                 timeout_s: float = 10.0) -> None:
        self.url = url
        self._name = redact_url(url)
        self.timeout_s = timeout_s
        self.health = SourceHealth(self._name)
        try:
            import fsspec
        except ImportError:
            raise ArchiveError(f"archive {self.name}: URLs other than http(s):// need fsspec (pip install "
                               "'shadowmatch-server[remote]', and s3fs for s3://)") from None

        def open_() -> tuple[Any, str, dict[str, Any]]:
            try:
                fs, path = fsspec.core.url_to_fs(url)
            except (ImportError, ValueError) as exc:
                raise ArchiveError(f"archive {self.name}: fsspec cannot open this URL ({scrub(str(exc), url)})") from None
            except Exception as exc:  # the filesystem's own (an ftp:// server that does not answer: OSError)
                raise ArchiveSourceError(f"cannot open archive {self.name}: {type(exc).__name__}: "
                                         f"{scrub(str(exc), url)}") from None
            try:
                info = fs.info(path)
            except FileNotFoundError:
                raise ArchiveSourceError(f"archive {self.name} does not exist") from None
            except Exception as exc:  # the filesystem's own errors (credentials, network)
                raise ArchiveSourceError(f"cannot open archive {self.name}: {type(exc).__name__}: "
                                         f"{scrub(str(exc), url)}") from None
            return fs, path, info

        fs, path, info = _in_pool(open_, timeout_s, f"cannot open archive {self.name}: no answer within "
                                                    f"{timeout_s:g} s")
        self._fs: Any = fs
        self._path: str = path
        self._size = int(info.get("size") or 0)
        self.etag = info.get("ETag") or info.get("etag")
        self._closed = False
        if self._size <= 0:
            raise ArchiveError(f"{self.name} is empty, not a PMTiles archive")
        self.cache = BlockCache(self._fetch, self._size, block_bytes=block_bytes, cache_bytes=cache_bytes)

    def close(self) -> None:
        self._closed = True
        self.cache.clear()

    def probe(self) -> None:
        """Read the first block, past the cache (see :meth:`HttpRangeSource.probe`)."""
        self._fetch(0, min(self._size, self.cache.block_bytes))

    def _fetch(self, offset: int, length: int) -> bytes:
        return self._watched(lambda: self._fetch_now(offset, length))

    def _fetch_now(self, offset: int, length: int) -> bytes:
        what = f"bytes {offset}..{offset + length} of {self.name}"
        want = min(offset + length, self._size) - offset

        def cat() -> bytes:
            try:
                return bytes(self._fs.cat_file(self._path, start=offset, end=offset + want))
            except FileNotFoundError:
                raise ArchiveSourceError(f"cannot read {what}: the object no longer exists") from None
            except Exception as exc:
                raise ArchiveSourceError(f"cannot read {what}: {type(exc).__name__}: {scrub(str(exc), self.url)}") from None

        data: bytes = _in_pool(cat, self.timeout_s, f"cannot read {what}: no answer within {self.timeout_s:g} s")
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
    return FsspecSource(location, block_bytes=block_bytes, cache_bytes=cache_bytes, timeout_s=timeout_s)
