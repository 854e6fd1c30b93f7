"""What every subcommand does the same way: ``-`` for stdin/stdout, ``--json`` results, ``-q``, progress.

* :func:`input_path`: a FILE argument that is read whole; ``-`` reads standard input (into a temporary file
  that is removed at exit, for readers that need a path or memory-map their input).
* :func:`output` / :func:`output_path`: a FILE argument that is written; ``-`` writes standard output.
* :func:`emit`: a command's result — the ``--json`` object on stdout, or its human text (on stderr when
  stdout carries data, so a pipe gets only the data; left out with ``-q``).
* :func:`show_progress`: a progress bar only when asked for, not ``-q``, and stderr is a terminal (no
  carriage-return frames in log files).

Stdlib only; imported by the subcommand modules' handlers.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["STDIO", "add_json_flag", "claim_stdout", "emit", "input_path", "is_stdio", "output", "output_path",
           "quiet", "say", "show_progress"]

STDIO = "-"
"""The FILE argument that means standard input (read) or standard output (write)."""

_spooled: dict[str, Path] = {}


def is_stdio(path: object) -> bool:
    """Is this FILE argument ``-``?"""
    return str(path) == STDIO


def input_path(path: str | os.PathLike[str], *, suffix: str = "") -> Path:
    """The path to read ``path`` from; ``-``: standard input, copied once into a temporary file (``suffix``
    for readers that look at the name)."""
    if not is_stdio(path):
        return Path(path)
    key = f"{id(sys.stdin)}{suffix}"  # read once per stdin (and suffix): a second '-' gets the same copy
    if key not in _spooled:
        fd, name = tempfile.mkstemp(prefix="shadowmatch-stdin-", suffix=suffix)
        with os.fdopen(fd, "wb") as f:
            shutil.copyfileobj(sys.stdin.buffer, f)
        _spooled[key] = Path(name)
        atexit.register(_unlink, Path(name))
    return _spooled[key]


def _unlink(p: Path) -> None:
    with contextlib.suppress(OSError):
        p.unlink()


@contextlib.contextmanager
def output(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open ``path`` for writing (``mode`` ``'w'`` text UTF-8 or ``'wb'``); ``-``: standard output (not closed)."""
    if is_stdio(path):
        stream: IO[Any] = sys.stdout.buffer if "b" in mode else sys.stdout
        yield stream
        stream.flush()
        return
    if "b" in mode:
        with open(path, mode) as fb:
            yield fb
    else:
        with open(path, mode, encoding="utf-8", newline="") as ft:
            yield ft


@contextlib.contextmanager
def output_path(path: str | os.PathLike[str], *, suffix: str = "") -> Iterator[Path]:
    """A path to hand a writer that only takes paths; ``-``: a temporary file copied to stdout afterwards."""
    if not is_stdio(path):
        yield Path(path)
        return
    fd, name = tempfile.mkstemp(prefix="shadowmatch-stdout-", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with tmp.open("rb") as f:
            shutil.copyfileobj(f, sys.stdout.buffer)
        sys.stdout.buffer.flush()
    finally:
        _unlink(tmp)


def add_json_flag(parser: argparse.ArgumentParser, what: str = "the result") -> None:
    """``--json``: print ``what`` as one JSON object on stdout instead of text."""
    parser.add_argument("--json", action="store_true", help=f"print {what} as one JSON object on stdout")


def quiet(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "quiet", False))


def say(args: argparse.Namespace, text: str, *, stdout_is_data: bool = False) -> None:
    """An informational line: stdout, or stderr when stdout carries data or ``--json``; nothing with ``-q``."""
    if quiet(args):
        return
    to_err = stdout_is_data or bool(getattr(args, "json", False))
    print(text, file=sys.stderr if to_err else sys.stdout, flush=True)


def claim_stdout(args: argparse.Namespace, *paths: object) -> bool:
    """Does one of these output arguments write to stdout? Refuses (``InputError``) two of them, or one with
    ``--json`` (which prints to stdout too)."""
    from shadowmatch.core.errors import InputError

    n = sum(1 for p in paths if p is not None and is_stdio(p))
    if n > 1:
        raise InputError("only one output can be '-' (standard output)")
    if n and getattr(args, "json", False):
        raise InputError("--json prints to standard output, which the output '-' already uses")
    return n == 1


def emit(args: argparse.Namespace, result: dict[str, Any], text: str | None = None, *,
         stdout_is_data: bool = False) -> None:
    """A command's result: ``--json`` prints ``result`` as JSON on stdout; otherwise ``text`` goes out as
    :func:`say` sends it."""
    if getattr(args, "json", False):
        json.dump(result, sys.stdout, default=str)
        sys.stdout.write("\n")
        sys.stdout.flush()
    elif text is not None:
        say(args, text, stdout_is_data=stdout_is_data)


def show_progress(args: argparse.Namespace, wanted: bool = True) -> bool:
    """Draw a progress bar? Only when ``wanted``, not ``-q``, and stderr is a terminal."""
    return wanted and not quiet(args) and sys.stderr.isatty()
