"""The ``shadowmatch`` command line: a frame that each installed distribution adds its subcommands to.

A distribution registers a subcommand module under the entry-point group ``shadowmatch.commands``
(``[project.entry-points."shadowmatch.commands"]`` in its ``pyproject.toml``): the module exposes
``register(subparsers)``, which adds its parsers and sets ``handler`` to a function ``(args) -> int``.
So ``shadowmatch build`` exists when the worker is installed and ``shadowmatch serve`` when the server
is; this frame ships with the core and knows none of them by name. Subcommand modules are imported
when the parser is built, so they import heavy dependencies (numba, FastAPI, matplotlib, …) inside
their handlers only.

Conventions every subcommand shares (:mod:`shadowmatch.cli.stdio` has the helpers): ``--version``;
``-q/--quiet`` (before or after the subcommand: no progress, no informational lines, errors only in the
log); ``-`` for standard input or output wherever a FILE is read or written whole; ``--json`` on every
command that prints a result; progress bars only on a terminal; errors (also usage errors) in the chosen log
format: with ``--log-format json`` (or ``--log-json``, or ``SHADOWMATCH_LOG_FORMAT=json``) one JSON object
on stderr, as the logs are.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import sys
from collections.abc import Iterator, Sequence
from importlib.metadata import EntryPoint, entry_points
from typing import NoReturn

from shadowmatch.core.errors import ShadowMatchError

__all__ = ["COMMAND_GROUP", "build_parser", "main", "report_error", "version_text"]

COMMAND_GROUP = "shadowmatch.commands"
"""Entry-point group of subcommand modules (each with a ``register(subparsers)`` function)."""



def _missing_module_message(exc: ImportError) -> str:
    """What a subcommand needs that is not installed, and which distribution brings it."""
    name = exc.name or str(exc)
    from shadowmatch.core.parts import distribution_of

    dist = distribution_of(name)
    fix = f"pip install {dist}" if dist else f"pip install {name.split('.')[0]}"
    return f"a module it needs is not installed: {name} ({exc}); install it with: {fix}"


def _command_entry_points() -> list[EntryPoint]:
    """The registered subcommand modules, one per name (sorted, so ``--help`` lists them stably)."""
    seen: dict[str, EntryPoint] = {}
    for ep in entry_points(group=COMMAND_GROUP):
        seen.setdefault(ep.name, ep)
    return [seen[k] for k in sorted(seen)]


def version_text() -> str:
    """``shadowmatch 0.1.0 (core, client, server, worker, tools; Python 3.11.2)``: the version and the parts
    installed here."""
    import importlib.util
    import platform
    from importlib.metadata import PackageNotFoundError, version

    v = "unknown"
    for dist in ("shadowmatch-core", "shadowmatch"):
        try:
            v = version(dist)
            break
        except PackageNotFoundError:
            continue
    parts = []
    from shadowmatch.core.parts import PART_OF

    for pkg in (p for p, part in PART_OF.items() if p == f"shadowmatch.{part}"):  # one package per part
        try:
            if importlib.util.find_spec(pkg) is not None:
                parts.append(pkg.rsplit(".", 1)[1])
        except (ImportError, ValueError):
            continue
    return f"shadowmatch {v} ({', '.join(parts)}; Python {platform.python_version()})"


_JSON_ERRORS = False
"""Set by :func:`main` before parsing: usage errors go out as JSON too."""


def _json_chosen(args: argparse.Namespace | None, argv: Sequence[str]) -> bool:
    if args is not None:
        fmt = getattr(args, "cli_log_format", None) or getattr(args, "log_format", None)
        if getattr(args, "log_json", False) or fmt == "json":
            return True
        if fmt == "text":
            return False
    argv = list(argv)
    if "--log-json" in argv or "--log-format=json" in argv:
        return True
    for i, a in enumerate(argv[:-1]):
        if a == "--log-format":
            return argv[i + 1] == "json"
    return os.environ.get("SHADOWMATCH_LOG_FORMAT", "").strip().lower() == "json"


def report_error(args: argparse.Namespace | None, message: str, *, exc: BaseException | None = None,
                 exit_code: int = 1) -> None:
    """An error on stderr, in the chosen log format: ``shadowmatch CMD: error: …`` or one JSON object
    (``level``, ``logger``, ``msg``, ``command``, ``error``, ``exit_code``; ``exc`` with a traceback)."""
    command = getattr(args, "command", None) if args is not None else None
    if _JSON_ERRORS or (args is not None and _json_chosen(args, ())):
        from shadowmatch.core.logs import JsonFormatter

        rec = logging.LogRecord("shadowmatch.cli", logging.ERROR, __file__, 0, message, (),
                                (type(exc), exc, exc.__traceback__) if exc is not None and exit_code == 1
                                and not isinstance(exc, ShadowMatchError | ImportError) else None)
        rec.command = command
        rec.error = type(exc).__name__ if exc is not None else "UsageError"
        rec.exit_code = exit_code
        print(JsonFormatter().format(rec), file=sys.stderr, flush=True)
    else:
        print(f"shadowmatch{' ' + command if command else ''}: error: {message}", file=sys.stderr, flush=True)


COMMAND_PARTS: dict[str, str] = {
    "inspect": "core", "build": "worker", "skymask": "worker", "serve": "server", "obs": "tools", "match": "tools",
    "evaluate": "tools", "simulate": "tools", "fit-cn0": "tools", "demo": "tools",
}
"""Each subcommand and the part (distribution ``shadowmatch-PART``) that brings it."""


def _missing_command_hint(message: str) -> str:
    """For argparse's "invalid choice: 'match'", the part that brings that command."""
    m = re.search(r"invalid choice: '([^']+)'", message)
    part = COMMAND_PARTS.get(m.group(1)) if m else None
    if m is None or part is None:
        return message
    return (f"{message}. `{m.group(1)}` comes with the {part} part: pip install shadowmatch-{part} "
            f"(or the repository's development install, pip install -e '.[all]')")


class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors in the chosen log format (and a hint for a command of a part not installed)."""

    def error(self, message: str) -> NoReturn:
        message = _missing_command_hint(message)
        if _JSON_ERRORS:
            report_error(None, f"{self.prog}: {message}", exit_code=2)
            raise SystemExit(2)
        super().error(message)


def _add_quiet(parser: argparse.ArgumentParser, default: object) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=default,
                        help="only errors: no progress, no informational lines")


def _leaf_parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                yield sub
                yield from _leaf_parsers(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="shadowmatch",
        description="GNSS shadow matching: build skymask archives from 3D city models, serve them, match. "
        "Subcommands come from the installed distributions (core: inspect; worker: build, skymask; "
        "server: serve; tools: obs, match, evaluate, simulate, fit-cn0, demo). A FILE argument given as '-' "
        "is standard input or output; --json prints a command's result as JSON.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    _add_quiet(parser, False)
    parser.add_argument("--log-format", dest="cli_log_format", choices=["text", "json"], default=None,
                        help="log and error lines as text or one JSON object each (default: "
                        "$SHADOWMATCH_LOG_FORMAT, else text; `serve` logs JSON unless told text)")
    parser.add_argument("--log-json", action="store_true", help="same as --log-format json")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for ep in _command_entry_points():
        try:
            register = ep.load()
        except ImportError as exc:  # an entry point left by a part no longer installed: not a command here
            logging.getLogger("shadowmatch.cli").debug("subcommand %s not available: %s", ep.name, exc)
            continue
        register(sub)
    for p in _leaf_parsers(parser):  # -q after the subcommand too (SUPPRESS: it must not reset a global -q)
        if not any("-q" in a.option_strings for a in p._actions):
            _add_quiet(p, argparse.SUPPRESS)
    return parser


def _setup_logging(verbose: int, quiet: bool, as_json: bool) -> None:
    from shadowmatch.core.logs import configure_logging

    level = logging.ERROR if quiet else logging.WARNING - 10 * min(verbose + 1, 2)
    configure_logging(level=level, as_json=as_json)


def main(argv: Sequence[str] | None = None) -> int:
    global _JSON_ERRORS
    argv = list(sys.argv[1:] if argv is None else argv)
    _JSON_ERRORS = _json_chosen(None, argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    finally:
        _JSON_ERRORS = False
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    as_json = _json_chosen(args, argv)
    args.log_json = as_json
    _setup_logging(args.verbose, bool(getattr(args, "quiet", False)), as_json)
    try:
        return int(args.handler(args) or 0)
    except ShadowMatchError as exc:
        report_error(args, str(exc), exc=exc)
        return 1
    except ImportError as exc:  # a broken install: say what is missing, not a traceback
        report_error(args, _missing_module_message(exc), exc=exc)
        return 1
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        report_error(args, "interrupted", exit_code=130)
        return 130
    except Exception as exc:
        if not as_json:
            raise  # a bug: the traceback, as Python prints it
        report_error(args, f"unexpected error: {exc!r}", exc=exc)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
