"""uvicorn's HTTP protocol with a read timeout on request headers (uvicorn has none).

uvicorn closes idle keep-alive connections (``timeout_keep_alive``) but waits for ever on a connection
that was opened and sent nothing, or half a request line, or half its headers: 400 such half-sent
connections stayed open for as long as their sender kept them (40 s in the reliability test, and
indefinitely for a slow-loris sender). :class:`ReadTimeoutHttpToolsProtocol` gives every request's
headers :data:`READ_TIMEOUT_S` seconds in total, from the connection (or from the first byte of the next
request on a kept-alive connection) to the end of the headers; past that it answers ``408`` and closes
the connection. The body has its own timeout in the app (:class:`~shadowmatch.server.middleware.
BodyLimitMiddleware`: each part within the same time, else a JSON 408), so it holds with any server.

``shadowmatch serve`` runs uvicorn with this protocol (``http="shadowmatch.server.protocol:…"``; granian
gets its own ``header_read_timeout``). The timeout is ``SHADOWMATCH_READ_TIMEOUT_S`` (default 10 s),
read when this module is imported (each worker process imports it).
"""

from __future__ import annotations

import asyncio
import os
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

__all__ = ["PROTOCOL_PATH", "READ_TIMEOUT_S", "ReadTimeoutHttpToolsProtocol"]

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

_408 = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\nconnection: close\r\n"
        b"content-length: %d\r\n\r\n%s")


class ReadTimeoutHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol, closing a connection whose request headers are not complete within
    :data:`READ_TIMEOUT_S` seconds (a ``408`` first if any byte of the request came)."""

    read_timeout_s: float = READ_TIMEOUT_S

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._header_timer: asyncio.TimerHandle | None = None
        self._header_started = False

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
            body = (b'{"error": "request_timeout", "message": "the request headers did not arrive within %g s"}'
                    % self.read_timeout_s)
            self.transport.write(_408 % (len(body), body))
        self.transport.close()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()  # a connection that never sends a request is closed too

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._header_started = True
        self._arm()  # the first request keeps the deadline from the connection; a later one gets its own

    def on_headers_complete(self) -> None:
        self._disarm()
        self._header_started = False
        super().on_headers_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)
