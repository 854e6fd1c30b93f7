"""``shadowmatch serve`` refuses a bad configuration with one line naming what is wrong, never a traceback, and
never shows the secrets an archive URL carries (before: an ``ftp://`` URL and
``SHADOWMATCH_RATE_LIMIT_STORAGE=bogus://`` gave tracebacks; the password and the signature of a URL were in
the start-up error)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from shadowmatch.server.launch import free_port
from shadowmatch.server.redact import redact_url, scrub

from .conftest import make_test_archive

SECRETS = ("hunter2-pa55", "s1gnature0123", "AKIDEXAMPLE77")


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_test_archive(tmp_path_factory.mktemp("startup") / "street.pmtiles")


def _serve(*args: str, **env_extra: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env.update(env_extra)
    return subprocess.run([sys.executable, "-m", "shadowmatch.cli", "serve", *args, "--port", str(free_port())],
                          env=env, capture_output=True, text=True, timeout=90)


def _one_line_error(out: subprocess.CompletedProcess[str], needle: str) -> None:
    assert out.returncode == 1, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    lines = [ln for ln in out.stderr.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1 and needle in lines[0], out.stderr[-2000:]
    for s in SECRETS:
        assert s not in out.stderr + out.stdout, out.stderr


def test_an_ftp_url_that_does_not_answer(archive: Path) -> None:
    _one_line_error(_serve(f"city=ftp://127.0.0.1:{free_port()}/x.pmtiles"), "cannot open archive ftp://127.0.0.1")


def test_a_rate_limit_storage_that_is_not_one(archive: Path) -> None:
    _one_line_error(_serve(str(archive), SHADOWMATCH_RATE_LIMIT_STORAGE="bogus://", SHADOWMATCH_RATE_LIMIT_PER_S="5"),
                    "SHADOWMATCH_RATE_LIMIT_STORAGE='bogus://' is not a storage")
    _one_line_error(_serve(str(archive), SHADOWMATCH_RATE_LIMIT_STORAGE="redis://:hunter2-pa55@h:port/0",
                           SHADOWMATCH_RATE_LIMIT_PER_S="5"), "SHADOWMATCH_RATE_LIMIT_STORAGE='redis://***@h:port/0'")


def test_a_url_with_secrets_that_fails_keeps_them(archive: Path) -> None:
    url = (f"https://tiles:hunter2-pa55@127.0.0.1:{free_port()}/city.pmtiles"
           "?X-Amz-Credential=AKIDEXAMPLE77&X-Amz-Signature=s1gnature0123")
    _one_line_error(_serve(f"city={url}"), "https://***@127.0.0.1:")
    _one_line_error(_serve("https://tiles:hunter2-pa55@h/.pmtiles?sig=s1gnature0123"), "is not valid")


def test_redaction() -> None:
    assert redact_url("https://bob:pw@h:8443/a/b.pmtiles?X-Amz-Signature=x#f") == "https://***@h:8443/a/b.pmtiles?***"
    assert redact_url("s3://bucket/key.pmtiles") == "s3://bucket/key.pmtiles"
    assert redact_url("https://h?sig=1") == "https://h?***"
    assert redact_url("/data/x.pmtiles") == "/data/x.pmtiles"
    url = "https://bob:s3cretpw@h/x?sig=abcdef"
    text = f"cannot connect to {url} (h/x?sig=abcdef, password s3cretpw)"
    assert scrub(text, url) == "cannot connect to https://***@h/x?*** (h/x?***, password ***)"
