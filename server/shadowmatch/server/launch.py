"""Start the API on 127.0.0.1 and a free port, wait until it answers, stop it: for the demo, tests, benchmarks.

Two ways, one home:

* :func:`start_server` / :func:`running_server`: ``shadowmatch serve ARCHIVE…`` as a subprocess (any
  ``serve`` options, e.g. ``--workers 2 --server granian``), output to a log file; returns a
  :class:`ServerProcess` with its base URL once ``ready_path`` answers 200.
* :class:`ThreadedServer`: uvicorn serving an app object in a background thread of this process (real
  sockets, real HTTP), for tests that build the app themselves.

:func:`wait_ready` is the one "poll a URL until it answers" loop (also for other servers, e.g. nginx).
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from shadowmatch.core.errors import ShadowMatchError
from shadowmatch.core.wire import READYZ_PATH

__all__ = [
    "LOOPBACK",
    "ServerProcess",
    "ServerStartError",
    "ThreadedServer",
    "free_port",
    "free_socket",
    "running_server",
    "start_server",
    "wait_ready",
]

LOOPBACK = "127.0.0.1"


class ServerStartError(ShadowMatchError):
    """A server started here exited or did not answer in time; the message says which and ends with the
    tail of its log."""


def free_socket(host: str = LOOPBACK) -> socket.socket:
    """A TCP socket bound to ``host`` on a free port (SO_REUSEADDR set), ready to listen."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, 0))
    return s


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port on ``host`` that is free now (the socket that found it is closed again)."""
    with contextlib.closing(free_socket(host)) as s:
        return int(s.getsockname()[1])


def wait_ready(
    url: str,
    *,
    proc: subprocess.Popen[bytes] | None = None,
    timeout_s: float = 60.0,
    accept: Callable[[int], bool] = lambda status: status == 200,
    interval_s: float = 0.1,
    describe: Callable[[], str] = lambda: "",
) -> Any:
    """GET ``url`` until its status passes ``accept`` and return that ``httpx.Response``.

    Raises :class:`ServerStartError` when ``proc`` exits first or ``timeout_s`` passes; ``describe()`` is
    appended to the message (e.g. the server's log tail)."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise ServerStartError(f"the server exited with code {proc.returncode} before {url} answered"
                                   f"{describe()}")
        with contextlib.suppress(httpx.TransportError):
            r = httpx.get(url, timeout=2.0)
            if accept(r.status_code):
                return r
        time.sleep(interval_s)
    raise ServerStartError(f"{url} did not answer within {timeout_s:g} s{describe()}")


class ServerProcess:
    """A running ``shadowmatch serve`` subprocess: ``url`` (``http://127.0.0.1:PORT``), ``port``, ``proc``,
    ``log_path`` (None: an anonymous temporary file). :meth:`stop` ends it (SIGTERM, then SIGKILL)."""

    def __init__(self, url: str, port: int, proc: subprocess.Popen[bytes], log: IO[bytes],
                 log_path: Path | None) -> None:
        self.url = url
        self.port = port
        self.proc = proc
        self.log_path = log_path
        self._log = log

    def log_tail(self, n_chars: int = 2000) -> str:
        """The last ``n_chars`` characters the server wrote (stdout and stderr)."""
        try:
            self._log.flush()
            self._log.seek(0)
            return self._log.read().decode(errors="replace")[-n_chars:]
        except (OSError, ValueError):
            return ""

    def _describe(self) -> str:
        where = f" ({self.log_path})" if self.log_path else ""
        return f"; its log{where} ends:\n{self.log_tail()}"

    def stop(self, timeout_s: float = 10.0) -> None:
        """Terminate the server (SIGTERM), kill it after ``timeout_s``; idempotent."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        with contextlib.suppress(OSError):
            self._log.close()

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_server(
    archives: Mapping[str, Path | str],
    *,
    serve_args: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    log_path: Path | None = None,
    ready_path: str = READYZ_PATH,
    timeout_s: float = 60.0,
    new_session: bool = False,
) -> ServerProcess:
    """``shadowmatch serve id=path… --host 127.0.0.1 --port FREE *serve_args`` in a subprocess; returns once
    ``GET ready_path`` answers 200.

    ``env``: the child's whole environment (default: this process's). ``log_path``: where its stdout and
    stderr go (default: an anonymous temporary file, shown in error messages). ``new_session``: start it
    in its own session (a signal to this process's group does not reach it). Raises
    :class:`ServerStartError` (with the log's tail) if it exits or does not answer within ``timeout_s``."""
    port = free_port()
    cmd = [sys.executable, "-m", "shadowmatch.cli", "serve", *(f"{k}={v}" for k, v in archives.items()),
           "--host", LOOPBACK, "--port", str(port), *serve_args]
    log: IO[bytes] = open(log_path, "w+b") if log_path is not None else tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, env=dict(os.environ if env is None else env), stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=new_session)
    server = ServerProcess(f"http://{LOOPBACK}:{port}", port, proc, log, log_path)
    try:
        wait_ready(f"{server.url}{ready_path}", proc=proc, timeout_s=timeout_s, describe=server._describe)
    except BaseException:
        server.stop()
        raise
    return server


@contextlib.contextmanager
def running_server(archives: Mapping[str, Path | str], **kw: Any) -> Iterator[ServerProcess]:
    """:func:`start_server` as a context manager: yields the running server, stops it on exit."""
    server = start_server(archives, **kw)
    try:
        yield server
    finally:
        server.stop()


class ThreadedServer:
    """uvicorn serving ``app`` on 127.0.0.1 in a background thread (real sockets, real HTTP).

    ``start()`` returns once uvicorn has started; ``stop()`` shuts it down. Also a context manager."""

    def __init__(self, app: Any, start_timeout_s: float = 20.0) -> None:
        import uvicorn

        self._sock = free_socket()
        self.port = int(self._sock.getsockname()[1])
        self.url = f"http://{LOOPBACK}:{self.port}"
        self._start_timeout_s = start_timeout_s
        config = uvicorn.Config(app, log_level="warning", lifespan="on", access_log=False, log_config=None)
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self._sock]}, daemon=True)

    def start(self) -> ThreadedServer:
        self._thread.start()
        deadline = time.monotonic() + self._start_timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise ServerStartError(f"uvicorn did not start on {self.url}")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10)
        self._sock.close()

    def __enter__(self) -> ThreadedServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
