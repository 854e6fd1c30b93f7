"""The ``shadowmatch`` command line.

Each subcommand lives in its own module, which exposes ``register(subparsers)``: it adds its parser
and sets ``handler`` to a function ``(args) -> int``. Modules are imported when the parser is built,
so they must import heavy dependencies (numba, FastAPI, matplotlib, …) inside their handlers only.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from shadowmatch.core.errors import ShadowMatchError

__all__ = ["main"]

# One line per subcommand module: (module, what it needs to import).
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "shadowmatch.cli.inspect_cmd",
    "shadowmatch.cli.obs_cmd",
    "shadowmatch.server.cli_serve",
    "shadowmatch.cli.match_cmd",
    "shadowmatch.cli.evaluate_cmd",
    "shadowmatch.cli.simulate_cmd",
    "shadowmatch.cli.fitcn0_cmd",
    "shadowmatch.cli.demo_cmd",
    "shadowmatch.worker.cli_build",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shadowmatch",
        description="GNSS shadow matching: build skymask archives from 3D city models, serve them, match.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    parser.add_argument("--log-json", action="store_true", help="structured JSON logs on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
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
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"shadowmatch {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
