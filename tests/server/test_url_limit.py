"""One limit on the request line for both tile paths (the fast path and the route): longer than 8 KiB is a 414
with a JSON body, whichever path would have answered; far longer lines may already be refused by uvicorn's
parser (a 400), and never answered with a tile."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.server.app import create_app
from shadowmatch.server.conventions import MAX_REQUEST_LINE_BYTES
from shadowmatch.server.launch import ThreadedServer
from shadowmatch.server.settings import Settings


def _get(port: int, target: str) -> tuple[int, bytes]:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET {target} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split(b" ")[1]), body


@pytest.mark.parametrize("fast_path", [True, False], ids=["fast-path", "route"])
def test_request_line_limit_is_one(archive_path: Path, fast_path: bool) -> None:
    with ArchiveReader(archive_path) as r:
        t = r.tile_ids()[0]
    base = f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}?v="
    app = create_app(Settings(archives=[f"street={archive_path}"], access_log=False, tile_fast_path=fast_path))
    with ThreadedServer(app) as srv:
        fits = MAX_REQUEST_LINE_BYTES - len(base) - len("GET  HTTP/1.1")
        assert _get(srv.port, base + "a" * fits)[0] == 200
        for n in (fits + 1, fits + 10, 30_000):
            status, body = _get(srv.port, base + "a" * n)
            assert status == 414 and json.loads(body)["error"] == "uri_too_long", (n, status, body[:200])
        for n in (70_000, 300_000):  # the app's 414, or uvicorn's own 400 before the app: never a tile
            status, body = _get(srv.port, base + "a" * n)
            assert status in (400, 414), (n, status, body[:200])
        assert _get(srv.port, "/healthz")[0] == 200
