"""nginx on 127.0.0.1 running the shipped docker/nginx-cache.conf in front of a server (for the cache-proxy tests
and the slow-client drills): only the upstream, the port, the cache folder and (optionally) the read timeouts
are replaced, each of which must be in the file exactly once."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from shadowmatch.server.launch import free_port
from tests.support.nginx import nginx_exe

__all__ = ["CONF", "REPO", "CacheProxy", "shipped_config"]

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "docker" / "nginx-cache.conf"
SHIPPED_TIMEOUT = "10s"


def shipped_config(upstream: str, port: int, cache_dir: Path, *, read_timeout_s: float | None = None) -> str:
    """docker/nginx-cache.conf with its deployment-specific values replaced (each must be there once)."""
    text = CONF.read_text()
    swaps = [("server api:8000;", f"server {upstream};"), ("listen 8080;", f"listen 127.0.0.1:{port};"),
             ("/var/cache/nginx/shadowmatch", str(cache_dir))]
    if read_timeout_s is not None:
        ms = f"{round(read_timeout_s * 1000)}ms"
        swaps += [(f"client_header_timeout {SHIPPED_TIMEOUT};", f"client_header_timeout {ms};"),
                  (f"client_body_timeout {SHIPPED_TIMEOUT};", f"client_body_timeout {ms};")]
    for old, new in swaps:
        if text.count(old) != 1:
            raise AssertionError(f"{CONF.name} should hold {old!r} once")
        text = text.replace(old, new)
    return text


class CacheProxy:
    """nginx with the shipped cache config in front of ``upstream`` (host:port), at ``url``."""

    def __init__(self, upstream: str, *, read_timeout_s: float | None = None) -> None:
        exe = nginx_exe()
        assert exe is not None
        self.work = Path(tempfile.mkdtemp(prefix="shadowmatch-cache-"))
        os.chmod(self.work, 0o755)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        w = self.work
        (w / "cache").mkdir()
        (w / "site.conf").write_text(shipped_config(upstream, self.port, w / "cache", read_timeout_s=read_timeout_s))
        user = "user root;" if os.geteuid() == 0 else ""
        (w / "nginx.conf").write_text(f"""
{user}
worker_processes 1;
daemon off;
pid {w}/nginx.pid;
error_log {w}/error.log warn;
events {{ worker_connections 1024; }}
http {{
    access_log off;
    client_body_temp_path {w}/body;
    proxy_temp_path {w}/proxy;
    fastcgi_temp_path {w}/fastcgi;
    uwsgi_temp_path {w}/uwsgi;
    scgi_temp_path {w}/scgi;
    include {w}/site.conf;
}}
""")
        self.proc = subprocess.Popen([exe, "-c", str(w / "nginx.conf"), "-p", str(w)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)
        deadline = time.monotonic() + 20
        while True:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise RuntimeError(f"nginx exited: {err}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError("nginx did not start listening within 20 s") from None
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stderr:
            self.proc.stderr.close()
        shutil.rmtree(self.work, ignore_errors=True)
