"""The server's public entry points: ``shadowmatch.server`` exports ``create_app`` and the settings lazily; the
settings come in two parts (the app's, the launcher's) under the same ``SHADOWMATCH_*`` names; one tile answer
for the route and the fast path."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

import shadowmatch.server as server
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.server.settings import AppSettings, LaunchSettings, Settings

LAUNCH_ONLY = {"host", "port", "workers", "server", "log_format"}


def test_public_names_are_lazy_and_fastapi_is_not_imported_by_the_package() -> None:
    code = ("import sys, shadowmatch.server as s; assert 'fastapi' not in sys.modules, 'fastapi imported'; "
            "assert s.Settings.__name__ == 'Settings'; assert 'fastapi' not in sys.modules; "
            "s.create_app; assert 'fastapi' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    assert set(server.__all__) == {"AppSettings", "LaunchSettings", "Settings", "create_app"}
    assert server.create_app.__module__ == "shadowmatch.server.app"
    with pytest.raises(AttributeError):
        server.nothing_here  # noqa: B018


def test_the_two_parts_split_the_fields() -> None:
    app_fields, launch_fields = set(AppSettings.model_fields), set(LaunchSettings.model_fields)
    assert launch_fields == LAUNCH_ONLY
    assert not app_fields & launch_fields
    assert set(Settings.model_fields) == app_fields | launch_fields
    assert "archives" in app_fields and "read_timeout_s" in app_fields


def test_env_names_and_the_parts_of_a_whole(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SHADOWMATCH_PORT", "9123")
    monkeypatch.setenv("SHADOWMATCH_TILE_MAX_AGE_S", "77")
    monkeypatch.setenv("SHADOWMATCH_API_KEYS", "k1,k2")
    assert LaunchSettings().port == 9123 and AppSettings().tile_max_age_s == 77
    s = Settings(workers=3)
    app, launch = s.app(), s.launch()
    assert type(app) is AppSettings and type(launch) is LaunchSettings
    assert launch.port == 9123 and launch.workers == 3 and not hasattr(app, "port")
    assert app.tile_max_age_s == 77 and app.key_bytes() == [b"k1", b"k2"]


def test_create_app_takes_the_app_part_and_both_paths_send_one_answer(archive_path: Path) -> None:
    with ArchiveReader(archive_path) as r:
        t = r.tile_ids()[0]
    url = f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"
    answers = {}
    for fast in (True, False):
        app = server.create_app(Settings(archives=[f"street={archive_path}"], tile_fast_path=fast,
                                         access_log=False).app())
        with TestClient(app) as c:
            r200 = c.get(url)
            r304 = c.get(url, headers={"If-None-Match": r200.headers["etag"]})
        answers[fast] = [(r.status_code, sorted((k, v) for k, v in r.headers.items() if k != "x-request-id"),
                          r.content) for r in (r200, r304)]
    assert answers[True] == answers[False]
    (s200, h200, body), (s304, h304, empty) = answers[True]
    assert s200 == 200 and s304 == 304 and body and empty == b""
    assert dict(h200)["cache-control"] == "public, max-age=86400, immutable" == dict(h304)["cache-control"]
    assert dict(h200)["content-type"] == "application/vnd.shadowmatch.tile"
