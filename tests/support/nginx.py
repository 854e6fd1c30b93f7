"""nginx (Debian's package) serving a folder on 127.0.0.1, for the tests and benchmarks of archives read by URL.

::

    with Nginx(root) as ng:           # root/x.pmtiles is at ng.url + "/files/x.pmtiles"
        ...

Locations: ``/files/`` the folder with byte ranges and ETags (nginx's defaults); ``/norange/`` the same
folder with ``max_ranges 0`` (nginx then ignores ``Range`` and answers 200 with the whole file).
:func:`nginx_exe` is None when nginx is not installed (``apt-get install nginx-light``).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import textwrap
import time
from pathlib import Path
from types import TracebackType

__all__ = ["Nginx", "nginx_exe"]


def nginx_exe() -> str | None:
    """The nginx binary, or None."""
    exe = shutil.which("nginx")
    if exe is None and Path("/usr/sbin/nginx").exists():
        exe = "/usr/sbin/nginx"
    return exe


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Nginx:
    """nginx on 127.0.0.1 at a free port serving ``root`` (see the module docstring); ``workers`` processes."""

    def __init__(self, root: Path, *, workers: int = 1) -> None:
        exe = nginx_exe()
        if exe is None:
            raise RuntimeError("nginx is not installed (apt-get install nginx-light)")
        self.exe = exe
        self.root = Path(root)
        self.workers = workers
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._work = Path(tempfile.mkdtemp(prefix="shadowmatch-nginx-"))
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Nginx:
        w = self._work
        os.chmod(w, 0o755)
        user = "user root;" if os.geteuid() == 0 else ""
        conf = w / "nginx.conf"
        conf.write_text(textwrap.dedent(f"""
            {user}
            worker_processes {self.workers};
            daemon off;
            pid {w}/nginx.pid;
            error_log {w}/error.log warn;
            events {{ worker_connections 1024; }}
            http {{
                access_log off;
                sendfile on;
                keepalive_requests 100000;
                client_body_temp_path {w}/body;
                proxy_temp_path {w}/proxy;
                fastcgi_temp_path {w}/fastcgi;
                uwsgi_temp_path {w}/uwsgi;
                scgi_temp_path {w}/scgi;
                default_type application/octet-stream;
                server {{
                    listen 127.0.0.1:{self.port};
                    location /files/ {{ alias {self.root}/; }}
                    location /norange/ {{ alias {self.root}/; max_ranges 0; }}
                }}
            }}
        """))
        self.proc = subprocess.Popen([self.exe, "-c", str(conf), "-p", str(w)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise RuntimeError(f"nginx exited: {err}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return self
            except OSError:
                time.sleep(0.05)
        self.stop()
        raise RuntimeError("nginx did not start listening within 20 s")

    def stop(self) -> None:
        p = self.proc
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if p is not None and p.stderr:
            p.stderr.close()
        self.proc = None
        shutil.rmtree(self._work, ignore_errors=True)

    def file_url(self, name: str, *, location: str = "files") -> str:
        return f"{self.url}/{location}/{name}"

    def __enter__(self) -> Nginx:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()
