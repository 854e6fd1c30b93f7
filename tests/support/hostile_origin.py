"""A hostile HTTP origin on 127.0.0.1 serving one archive file with ``Range``, for the drills of archives read
by URL (tests/server/test_hostile_origin.py).

It answers like nginx (206, ``Content-Range``, ``Content-Length``, a strong ETag, keep-alive) while
``mode = "good"`` (open the archive then), and misbehaves in the other modes:

- ``short``: the right headers, then half the body, and the connection closed;
- ``huge``: ``Content-Length: 10000000000`` for the range, then zeros for as long as the client reads;
- ``endless``: the right ``Content-Range``, the body chunked and never ending;
- ``flip``: the right headers and length, two bytes of the body flipped;
- ``drip``: the right headers, then one byte of the body every ``drip_s`` seconds;
- ``html``: ``200 OK`` with an HTML page (a captive portal, a proxy's error page), ignoring ``Range``.

``requests`` counts what it was asked, ``bytes_sent`` what it sent, ``authorization`` the last
``Authorization`` header it was sent.
"""

from __future__ import annotations

import contextlib
import re
import socket
import threading
import time
from pathlib import Path
from types import TracebackType

__all__ = ["MODES", "HostileOrigin"]

MODES = ("good", "short", "huge", "endless", "flip", "drip", "html")
_RANGE_RE = re.compile(rb"^range:\s*bytes=(\d+)-(\d+)\s*$", re.I | re.M)
_AUTH_RE = re.compile(rb"^authorization:\s*(.+?)\s*$", re.I | re.M)
_HTML = b"<!doctype html><html><body><h1>Welcome to the hotel wifi</h1><p>Please log in.</p></body></html>" * 40


class HostileOrigin:
    """Serves ``path`` at ``url`` (``http://127.0.0.1:PORT/NAME``) as the module docstring says."""

    def __init__(self, path: Path, *, drip_s: float = 0.5) -> None:
        self.data = Path(path).read_bytes()
        self.name = Path(path).name
        self.mode = "good"
        self.drip_s = drip_s
        self.requests = 0
        self.bytes_sent = 0
        self.authorization: str | None = None
        self.etag = f'"{len(self.data):x}-hostile"'
        self._srv = socket.socket()
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(64)
        self.port = int(self._srv.getsockname()[1])
        self.url = f"http://127.0.0.1:{self.port}/{self.name}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, daemon=True)

    def __enter__(self) -> HostileOrigin:
        self._thread.start()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._srv.close()
        self._thread.join(timeout=5)

    def _accept(self) -> None:
        self._srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _send(self, conn: socket.socket, data: bytes) -> None:
        conn.sendall(data)
        self.bytes_sent += len(data)

    def _serve(self, conn: socket.socket) -> None:
        with conn, contextlib.suppress(OSError):
            conn.settimeout(30)
            buf = b""
            while not self._stop.is_set():
                while b"\r\n\r\n" not in buf:
                    chunk = conn.recv(65536)
                    if not chunk:
                        return
                    buf += chunk
                head, buf = buf.split(b"\r\n\r\n", 1)
                self.requests += 1
                if not self._answer(conn, head):
                    return

    def _answer(self, conn: socket.socket, head: bytes) -> bool:
        """Answer one request; False when the connection is to be closed."""
        m = _RANGE_RE.search(head)
        a = _AUTH_RE.search(head)
        if a is not None:
            self.authorization = a.group(1).decode("latin-1")
        size = len(self.data)
        if m is None:
            self._send(conn, b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\nETag: %s\r\n\r\n" % (size, self.etag.encode())
                       + self.data)
            return True
        start, end = int(m.group(1)), min(int(m.group(2)), size - 1)
        body = self.data[start : end + 1]
        mode = self.mode
        if mode == "html":
            self._send(conn, b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: %d\r\n\r\n" % len(_HTML)
                       + _HTML)
            return True
        declared = 10_000_000_000 if mode == "huge" else len(body)
        framing = b"Transfer-Encoding: chunked" if mode == "endless" else b"Content-Length: %d" % declared
        self._send(conn, b"HTTP/1.1 206 Partial Content\r\nContent-Range: bytes %d-%d/%d\r\n%s\r\n"
                         b"ETag: %s\r\nAccept-Ranges: bytes\r\n\r\n" % (start, end, size, framing, self.etag.encode()))
        if mode == "good":
            self._send(conn, body)
            return True
        if mode == "flip":
            b = bytearray(body)
            for i in (len(b) // 3, 2 * len(b) // 3):
                b[i] ^= 0x5A
            self._send(conn, bytes(b))
            return True
        if mode == "short":
            self._send(conn, body[: len(body) // 2])
            return False
        if mode == "endless":
            chunk = b"%x\r\n%s\r\n" % (1 << 16, bytes(1 << 16))
            while not self._stop.is_set():
                self._send(conn, chunk)
            return False
        if mode == "huge":
            zeros = bytes(1 << 16)
            sent = 0
            while sent < declared and not self._stop.is_set():
                self._send(conn, zeros)
                sent += len(zeros)
            return False
        if mode == "drip":
            for i in range(len(body)):
                if self._stop.is_set():
                    return False
                self._send(conn, body[i : i + 1])
                time.sleep(self.drip_s)
            return True
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
