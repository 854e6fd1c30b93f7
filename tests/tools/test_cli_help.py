"""Every subcommand's --help renders (argparse expands % in help texts: a stray one broke `build --help`)."""

from __future__ import annotations

import argparse

from shadowmatch.cli import build_parser


def _all_parsers(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    out = [(parser.prog, parser)]
    for action in parser._actions:  # argparse has no public walk over subparsers
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out += _all_parsers(sub)
    return out


def test_every_subcommand_help_renders() -> None:
    parsers = _all_parsers(build_parser())
    progs = {prog for prog, _ in parsers}
    assert {"shadowmatch build", "shadowmatch match", "shadowmatch serve", "shadowmatch obs convert"} <= progs
    for prog, p in parsers:
        text = p.format_help()  # raises ValueError on a bad % in a help text
        assert text.startswith("usage: " + prog), prog
