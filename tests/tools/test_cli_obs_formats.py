"""The CLI's observation formats come from the reader registry: `obs convert --format`, `match --input-format`."""

from __future__ import annotations

import re

import pytest

from shadowmatch.cli import main
from shadowmatch.core.obs.obsio import read_jsonl
from shadowmatch.core.obs.readers import READERS
from tests.conftest import require
from tests.support.datafiles import DATA
from tests.support.fakereader import FakeReader


def _choices(argv: list[str], flag: str, capsys) -> list[str]:
    with pytest.raises(SystemExit):
        main(argv)
    text = capsys.readouterr().out
    m = re.search(re.escape(flag) + r" \{([^}]*)\}", text)
    assert m is not None, text
    return m.group(1).split(",")


def test_cli_format_choices_are_the_registry(capsys) -> None:
    assert _choices(["obs", "convert", "--help"], "--format", capsys) == list(READERS)
    assert _choices(["match", "--help"], "--input-format", capsys) == list(READERS)


def test_a_registered_format_reaches_the_cli(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setitem(READERS, "fake", FakeReader())
    assert "fake" in _choices(["obs", "convert", "--help"], "--format", capsys)
    assert "fake" in _choices(["match", "--help"], "--input-format", capsys)
    with pytest.raises(SystemExit):
        main(["match", "--help"])
    assert "fake (the test's fake format)" in " ".join(capsys.readouterr().out.split())  # the description too
    src = tmp_path / "a.log"
    src.write_text("FAKE 1700000000\n")
    out = tmp_path / "o.jsonl"
    assert main(["obs", "convert", str(src), "-o", str(out)]) == 0
    assert len(read_jsonl(out)) == 1


def test_cli_unsupported_file_names_the_readable_formats(tmp_path, capsys) -> None:
    p = tmp_path / "log.ubx"
    p.write_bytes(b"\xb5b\x01\x07" + bytes(range(100)))
    assert main(["obs", "convert", str(p), "-o", str(tmp_path / "o.jsonl")]) == 1
    err = capsys.readouterr().err
    assert "unrecognised observation format" in err
    assert all(f"{r.name} ({r.title})" in err for r in READERS.values())


def test_cli_rinex_with_navigation_among_the_inputs(tmp_path, capsys) -> None:
    obs = require(DATA / "rinex" / "georinex" / "14601736.18o")
    nav = obs.with_suffix(".18n")
    out = tmp_path / "o.jsonl"
    assert main(["obs", "convert", str(obs), str(nav), "-o", str(out), "-q"]) == 0
    n = len(read_jsonl(out))
    assert n > 0
    assert main(["obs", "convert", str(obs), str(nav), "--format", "rinex", "-o", str(out), "-q"]) == 0
    assert len(read_jsonl(out)) == n  # a forced format still takes navigation files as navigation data
