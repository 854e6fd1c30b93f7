"""The command-line frame survives an entry point whose module is gone (a part uninstalled, or another
environment's metadata on the path): that subcommand is missing, every other one works. Before: every
``shadowmatch`` command died with a ModuleNotFoundError traceback (seen in the dependency-floors install,
where the worker is not installed but the development install's metadata is on the path)."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

import shadowmatch.cli as cli


def test_a_stale_entry_point_is_skipped(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    real = cli._command_entry_points()
    gone = EntryPoint(name="gone", value="shadowmatch.no_such_part.cli:register", group=cli.COMMAND_GROUP)
    monkeypatch.setattr(cli, "_command_entry_points", lambda: [gone, *real])
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "inspect" in out and "gone" not in out
