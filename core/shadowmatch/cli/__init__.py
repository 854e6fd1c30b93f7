"""The ``shadowmatch`` command line: a frame that each installed distribution adds its subcommands to.

A distribution registers a subcommand module under the entry-point group ``shadowmatch.commands``
(``[project.entry-points."shadowmatch.commands"]`` in its ``pyproject.toml``): the module exposes
``register(subparsers)``, which adds its parsers and sets ``handler`` to a function ``(args) -> int``.
So ``shadowmatch build`` exists when the worker is installed and ``shadowmatch serve`` when the server
is; this frame ships with the core and knows none of them by name. Subcommand modules are imported
when the parser is built, so they import heavy dependencies (numba, FastAPI, matplotlib, …) inside
their handlers only.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from importlib.metadata import EntryPoint, entry_points

from shadowmatch.core.errors import ShadowMatchError

__all__ = ["COMMAND_GROUP", "build_parser", "main"]

COMMAND_GROUP = "shadowmatch.commands"
"""Entry-point group of subcommand modules (each with a ``register(subparsers)`` function)."""

_DISTRIBUTION_OF = {
    "shadowmatch.core": "shadowmatch-core",
    "shadowmatch.cli": "shadowmatch-core",
    "shadowmatch.client": "shadowmatch-client",
    "shadowmatch.server": "shadowmatch-server",
    "shadowmatch.worker": "shadowmatch-worker",
    "shadowmatch.gnss": "shadowmatch-tools",
    "shadowmatch.evaluation": "shadowmatch-tools",
    "shadowmatch.tools": "shadowmatch-tools",
}


def _missing_module_message(exc: ImportError) -> str:
    """What a subcommand needs that is not installed, and which distribution brings it."""
    name = exc.name or str(exc)
    dist = next((d for pkg, d in _DISTRIBUTION_OF.items() if name == pkg or name.startswith(pkg + ".")), None)
    fix = f"pip install {dist}" if dist else f"pip install {name.split('.')[0]}"
    return f"a module it needs is not installed: {name} ({exc}); install it with: {fix}"


def _command_entry_points() -> list[EntryPoint]:
    """The registered subcommand modules, one per name (sorted, so ``--help`` lists them stably)."""
    seen: dict[str, EntryPoint] = {}
    for ep in entry_points(group=COMMAND_GROUP):
        seen.setdefault(ep.name, ep)
    return [seen[k] for k in sorted(seen)]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shadowmatch",
        description="GNSS shadow matching: build skymask archives from 3D city models, serve them, match. "
        "Subcommands come from the installed distributions (core: inspect; worker: build, skymask; "
        "server: serve; tools: obs, match, evaluate, simulate, fit-cn0, demo).",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    parser.add_argument("--log-json", action="store_true", help="structured JSON logs on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for ep in _command_entry_points():
        ep.load()(sub)
    return parser


def _setup_logging(verbose: int, as_json: bool) -> None:
    from shadowmatch.core.logs import configure_logging

    configure_logging(level=logging.WARNING - 10 * min(verbose + 1, 2), as_json=as_json)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    _setup_logging(args.verbose, args.log_json)
    try:
        return int(args.handler(args) or 0)
    except ShadowMatchError as exc:
        print(f"shadowmatch {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except ImportError as exc:  # a broken install: say what is missing, not a traceback
        print(f"shadowmatch {args.command}: error: {_missing_module_message(exc)}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"shadowmatch {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
