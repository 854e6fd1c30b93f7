"""uvicorn's HTTP protocol with a read timeout on request headers (uvicorn has none).

uvicorn closes idle keep-alive connections (``timeout_keep_alive``) but waits for ever on a connection
that was opened and sent nothing, or half a request line, or half its headers: 400 such half-sent
connections stayed open for as long as their sender kept them (40 s in the reliability test, and
indefinitely for a slow-loris sender). :class:`ReadTimeoutHttpToolsProtocol` gives every request's
headers :data:`READ_TIMEOUT_S` seconds in total, from the connection (or from the first byte of the next
request on a kept-alive connection) to the end of the headers; past that it answers ``408`` and closes
the connection. The body has its own timeout in the app (:class:`~shadowmatch.server.middleware.
BodyLimitMiddleware`: each part within the same time, else a JSON 408), so it holds with any server.

It also holds the **raw tile path**: a ``GET`` that the app's tile fast path can answer (the app's
``raw_get``, :meth:`shadowmatch.server.fastpath.TileFastPath.raw`) is answered right here, when the headers
are in, without an ASGI task, scope or message: the same status, headers and body as the ASGI path (the
request id, metrics and access log of :class:`~shadowmatch.server.middleware.RequestContextMiddleware`
included), at a fraction of uvicorn's per-request cost. A chunk that is exactly one plain ``GET … HTTP/1.1``
(token header names, visible-ASCII values, no body, ``Connection`` at most ``keep-alive``) is read without
httptools' callbacks at all; anything less plain is fed to the parser untouched. Everything else — another path or method, a body,
HTTP/1.0 or ``Connection: close``, an earlier request still being answered on the connection (pipelining),
a paused transport, anything ``raw_get`` declines or fails on — goes through uvicorn's ASGI cycle as before.

A request line longer than :data:`MAX_REQUEST_LINE_BYTES` is answered ``414`` here, before either path
reads it, so the limit is one.

``shadowmatch serve`` runs uvicorn with this protocol (``http="shadowmatch.server.protocol:…"``; granian
gets its own ``header_read_timeout``). The timeout is ``SHADOWMATCH_READ_TIMEOUT_S`` (default 10 s),
read when this module is imported (each worker process imports it).
"""

from __future__ import annotations

import asyncio
import http
import logging
import os
import re
import time
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

log = logging.getLogger("shadowmatch.server")

__all__ = ["MAX_REQUEST_LINE_BYTES", "PROTOCOL_PATH", "READ_TIMEOUT_S", "ReadTimeoutHttpToolsProtocol"]

PROTOCOL_PATH = "shadowmatch.server.protocol:ReadTimeoutHttpToolsProtocol"
"""What to pass as uvicorn's ``http`` option."""


def _timeout_from_env() -> float:
    try:
        v = float(os.environ.get("SHADOWMATCH_READ_TIMEOUT_S", "10"))
    except ValueError:
        return 10.0
    return v if 0 < v < 1e6 else 10.0


READ_TIMEOUT_S = _timeout_from_env()
"""Seconds a request's headers may take to arrive (``SHADOWMATCH_READ_TIMEOUT_S``)."""

_408 = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/problem+json\r\nconnection: close\r\n"
        b"content-length: %d\r\n\r\n%s")

MAX_REQUEST_LINE_BYTES = 8192
"""Longest request line read [bytes] (nginx's default buffer for it is 8 KiB): a longer one is answered ``414``
and the connection closed, on the raw path and the ASGI path alike (httptools refused lines over 64 KiB with a
400 while the raw path answered them)."""
_414_BODY = (b'{"error": "uri_too_long", "message": "the request line is longer than %d bytes: shorten the URL"}'
             % MAX_REQUEST_LINE_BYTES)
_414 = (b"HTTP/1.1 414 URI Too Long\r\ncontent-type: application/json\r\nconnection: close\r\n"
        b"content-length: %d\r\n\r\n%s" % (len(_414_BODY), _414_BODY))


_TOKEN = re.compile(rb"[!#$%&'*+.^_`|~0-9A-Za-z-]+")
_PLAIN_VALUE = re.compile(rb"[\x20-\x7e\t]*")
_NOT_PLAIN = frozenset((b"content-length", b"transfer-encoding", b"connection", b"upgrade", b"expect"))

_STATUS_LINES = {code: b"HTTP/1.1 %d %s\r\n" % (code, http.HTTPStatus(code).phrase.encode()) for code in (200, 304)}


class _Answered:
    """Stands in for uvicorn's request cycle after a raw answer: complete, nothing to wait for."""

    response_started = True
    response_complete = True
    disconnected = False
    keep_alive = True

    class _Event:
        def set(self) -> None:
            pass

    message_event = _Event()


_ANSWERED = _Answered()


def _raw_get_of(app: Any) -> Any:
    """The ``raw_get`` of the shadowmatch app under uvicorn's wrappers (proxy headers, …), or None."""
    for _ in range(8):
        if app is None:
            return None
        raw = getattr(app, "raw_get", None)
        if raw is not None:
            return raw
        app = getattr(app, "app", None)
    return None


class ReadTimeoutHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol, closing a connection whose request headers are not complete within
    :data:`READ_TIMEOUT_S` seconds (a ``408`` first if any byte of the request came)."""

    read_timeout_s: float = READ_TIMEOUT_S

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._header_timer: asyncio.TimerHandle | None = None
        self._header_started = False
        self._idle = True  # no part of a request is in the parser: a chunk may be read as a whole request
        self._line_bytes = 0  # of the request line being received
        self._in_line = True

    def data_received(self, data: bytes) -> None:
        if self._in_line:  # one limit on the request line, whichever path answers it
            end = data.find(b"\n")
            self._line_bytes += len(data) if end < 0 else end
            self._in_line = end < 0
            if self._line_bytes > MAX_REQUEST_LINE_BYTES + 2:
                self._refuse_line()
                return
        # A chunk that is exactly one plain GET (the common case of a tile GET on a kept-alive connection) is
        # read here, without httptools' callbacks; whatever is not plainly that goes to the parser untouched.
        if self._idle and data[:5] == b"GET /" and data[-4:] == b"\r\n\r\n" and self._whole_get(data):
            self._line_bytes, self._in_line = 0, True
            return
        super().data_received(data)

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._idle = True
        self._line_bytes, self._in_line = 0, True

    def _refuse_line(self) -> None:
        """Answer 414 and stop reading requests: the rest of what the client sends is read and dropped (closing
        at once would reset the connection under the answer) until it closes, or for the read timeout."""
        self._in_line = False
        self._line_bytes = MAX_REQUEST_LINE_BYTES + 3
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        self._disarm()
        transport.write(_414)
        if transport.can_write_eof():
            transport.write_eof()
        self.data_received = lambda data: None  # type: ignore[method-assign]
        self.loop.call_later(self.read_timeout_s, transport.close)

    def _whole_get(self, data: bytes) -> bool:
        """Answer ``data`` if it is one whole, plain ``GET … HTTP/1.1`` the raw path takes; else False (and
        nothing consumed). Plain: a request line of three parts, header names that are tokens, values of
        visible ASCII, no body, upgrade, expectation or ``Connection`` other than keep-alive."""
        if self._raw_get is None:
            return False
        head = data[:-4]
        if b"\r\n\r\n" in head or b"\n\n" in head:
            return False
        lines = head.split(b"\r\n")
        req = lines[0].split(b" ")
        if len(req) != 3 or req[2] != b"HTTP/1.1":
            return False
        headers: list[tuple[bytes, bytes]] = []
        for ln in lines[1:]:
            name, sep, value = ln.partition(b":")
            if not sep or _TOKEN.fullmatch(name) is None:
                return False
            value = value.strip(b" \t")
            if _PLAIN_VALUE.fullmatch(value) is None:
                return False
            lname = name.lower()
            if lname in _NOT_PLAIN and not (lname == b"connection" and value.lower() == b"keep-alive"):
                return False
            headers.append((lname, value))
        self._unset_keepalive_if_required()
        if not self._answer(req[1], headers):
            return False
        self._disarm()
        return True

    def on_message_begin(self) -> None:
        self._idle = False
        super().on_message_begin()
        self._header_started = True
        self._arm()  # the first request keeps the deadline from the connection; a later one gets its own

    def on_headers_complete(self) -> None:
        self._disarm()
        self._header_started = False
        parser = self.parser
        if (parser.get_method() == b"GET" and parser.get_http_version() == "1.1" and parser.should_keep_alive()
                and not parser.should_upgrade() and self._answer(self.url, self.headers)):
            return
        super().on_headers_complete()

    def _arm(self) -> None:
        if self._header_timer is None:
            self._header_timer = self.loop.call_later(self.read_timeout_s, self._header_timeout)

    def _disarm(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if self.transport is None or self.transport.is_closing():
            return
        if self._header_started:
            msg = b"the request headers did not arrive within %g s" % self.read_timeout_s
            body = (b'{"type": "urn:shadowmatch:problem:request_timeout", "title": "Request Timeout", "status": 408, '
                    b'"detail": "%s", "error": "request_timeout", "message": "%s"}' % (msg, msg))
            self.transport.write(_408 % (len(body), body))
        self.transport.close()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()  # a connection that never sends a request is closed too

    def _answer(self, url: bytes, headers: list[tuple[bytes, bytes]]) -> bool:
        """Answer a keep-alive HTTP/1.1 GET of ``url`` here (see the module docstring); False to let uvicorn's
        cycle do it."""
        raw_get = self._raw_get
        if (raw_get is None or self.pipeline or self.flow.write_paused
                or (self.cycle is not None and not self.cycle.response_complete)
                or time.monotonic() >= self.deadline):
            return False
        path_b = url.split(b"?", 1)[0]
        if b"%" in path_b or not path_b.startswith(b"/") or self.root_path:
            return False
        for k, v in headers:
            if (k == b"content-length" and v.strip() != b"0") or k == b"transfer-encoding":
                return False
        try:
            out = raw_get(path_b.decode("ascii"), headers)
        except Exception as exc:  # decline: the ASGI path answers (and reports) whatever this was
            log.debug("raw tile path declined after %r", exc)
            return False
        if out is None:
            return False
        status, hdrs, body = out
        parts = [_STATUS_LINES[status]]
        for name, value in self.server_state.default_headers:
            parts += [name, b": ", value, b"\r\n"]
        for name, value in hdrs:
            parts += [name, b": ", value, b"\r\n"]
        parts.append(b"\r\n")
        if body:  # the header block and the payload as they are (one writev, no copy of the payload)
            self.transport.writelines((b"".join(parts), body))
        else:
            self.transport.write(b"".join(parts))
        self.cycle = _ANSWERED  # type: ignore[assignment]
        self.on_response_complete()
        return True

    @property
    def _raw_get(self) -> Any:
        try:
            return self.__dict__["_raw_get_cached"]
        except KeyError:
            raw = _raw_get_of(self.app)
            self.__dict__["_raw_get_cached"] = raw
            return raw

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)
