"""The command line's shared conventions: --version, -q, '-' for stdin/stdout, --json on every command that
prints a result, errors in the chosen log format; a pipeline simulate | match | evaluate through pipes."""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shadowmatch.cli import build_parser, main
from tests.support.canyon import canyon_latlon

NO_RESULT = {"serve", "obs"}
"""Subcommands that print no result: ``serve`` runs a server, ``obs`` only groups ``obs convert``."""


def _leaves(parser: argparse.ArgumentParser, prefix: str = "") -> Iterator[tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"{prefix}{name}", sub
                yield from _leaves(sub, f"{prefix}{name} ")


def _options(p: argparse.ArgumentParser) -> set[str]:
    return {s for a in p._actions for s in a.option_strings}


def test_every_result_command_has_json_and_quiet() -> None:
    cmds = dict(_leaves(build_parser()))
    assert {"inspect", "build", "skymask", "serve", "obs convert", "match", "evaluate", "simulate", "fit-cn0",
            "demo"} <= set(cmds)
    for name, p in cmds.items():
        assert {"-q", "--quiet"} <= _options(p), name
        if name not in NO_RESULT:
            assert "--json" in _options(p), f"`shadowmatch {name}` prints a result but has no --json"


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ei:
        main(["--version"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("shadowmatch 0.1.0 (core, client, server, worker, tools; Python ")


def _json_lines(err: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in err.splitlines() if line.strip()]


def test_errors_in_the_chosen_log_format(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    missing = str(tmp_path / "none.pmtiles")
    assert main(["inspect", missing]) == 1
    assert capsys.readouterr().err.startswith("shadowmatch inspect: error: cannot open archive")
    for argv in (["--log-format", "json", "inspect", missing], ["--log-json", "inspect", missing]):
        assert main(argv) == 1
        (rec,) = _json_lines(capsys.readouterr().err)
        assert rec["level"] == "error" and rec["command"] == "inspect" and rec["exit_code"] == 1
        assert rec["error"] == "ArchiveError" and "cannot open archive" in rec["msg"]
    monkeypatch.setenv("SHADOWMATCH_LOG_FORMAT", "json")  # the deployment's choice applies to the CLI too
    assert main(["inspect", missing]) == 1
    assert _json_lines(capsys.readouterr().err)[0]["error"] == "ArchiveError"
    assert main(["--log-format", "text", "inspect", missing]) == 1  # the flag beats the environment
    assert "error: cannot open archive" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ei:  # a usage error, as JSON too
        main(["inspect"])
    assert ei.value.code == 2
    (rec,) = _json_lines(capsys.readouterr().err)
    assert rec["error"] == "UsageError" and "required: archive" in rec["msg"] and rec["exit_code"] == 2
    # serve's own --log-format json: its errors before the server starts are JSON
    monkeypatch.delenv("SHADOWMATCH_LOG_FORMAT")
    assert main(["serve", missing, "--log-format", "json"]) == 1
    (rec,) = _json_lines(capsys.readouterr().err)
    assert rec["command"] == "serve" and "does not exist" in rec["msg"]


def test_unexpected_errors_in_json_carry_the_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    from shadowmatch.cli import cli_inspect

    def boom(*a: Any, **k: Any) -> None:
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli_inspect, "inspect_archive", boom)
    assert main(["--log-json", "inspect", "x"]) == 1
    (rec,) = _json_lines(capsys.readouterr().err)
    assert rec["error"] == "RuntimeError" and "Traceback" in rec["exc"]
    with pytest.raises(RuntimeError):  # in text mode a bug is a plain Python traceback
        main(["inspect", "x"])


def _run(argv: list[str], stdin: bytes = b"", env: dict[str, str] | None = None) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run([sys.executable, "-m", "shadowmatch.cli", *argv], input=stdin, capture_output=True,
                          timeout=240, env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def sim_stdout(canyon_path: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, Path]:
    """``simulate -o -``: the epochs on stdout (the truth into a file); the summary on stderr."""
    d = tmp_path_factory.mktemp("pipe")
    lat, lon = canyon_latlon(-6.0, 0.0)
    r = _run(["simulate", "--archive", str(canyon_path), "--site", f"{lat},{lon}", "--duration-s", "8",
              "--seed", "1", "-o", "-", "--truth", str(d / "truth.csv")])
    assert r.returncode == 0, r.stderr.decode()
    assert b"epochs on 1 tracks" in r.stderr and r.stdout.count(b"\n") == 8
    return r.stdout, d / "truth.csv"


def test_pipes_simulate_match_evaluate(canyon_path: Path, sim_stdout: tuple[bytes, Path], tmp_path: Path) -> None:
    epochs, truth = sim_stdout
    m = _run(["match", "--archive", str(canyon_path), "-", "-o", "-", "--scheme", "ss33", "--filter", "none"],
             stdin=epochs)
    assert m.returncode == 0, m.stderr.decode()
    csv_text = m.stdout.decode()
    assert csv_text.startswith("utc,gps_millis,lat_deg") and len(csv_text.splitlines()) == 9
    assert b"8 epochs, 8 fixes" in m.stderr  # the summary moved to stderr: stdout is data
    e = _run(["evaluate", "--truth", str(truth), "--est", "-", "--json"], stdin=m.stdout)
    assert e.returncode == 0, e.stderr.decode()
    res = json.loads(e.stdout)
    assert res["ss33"]["n_epochs"] == 8 and set(res) == {"ss33", "conventional"}


def test_quiet_and_json_and_clashes(canyon_path: Path, sim_stdout: tuple[bytes, Path], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    epochs, _ = sim_stdout

    def stdin() -> None:
        monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(epochs)))

    out = str(tmp_path / "f.csv")
    stdin()
    assert main(["-q", "match", "--archive", str(canyon_path), "-", "-o", out]) == 0
    assert capsys.readouterr() == ("", "")  # -q: nothing but errors
    stdin()
    assert main(["match", "--archive", str(canyon_path), "-", "-o", out, "--json", "-q"]) == 0
    summary = json.loads(capsys.readouterr().out)  # --json still prints the result under -q (after the command)
    assert summary["epochs"] == 8 and summary["output"] == out
    stdin()
    assert main(["match", "--archive", str(canyon_path), "-", "-o", "-", "--json"]) == 1
    assert "standard output" in capsys.readouterr().err
    assert main(["match", "--archive", str(canyon_path), "x", "-o", "-", "--jsonl", "-"]) == 1
    assert "only one output" in capsys.readouterr().err


def test_json_results_in_process(canyon_path: Path, sim_stdout: tuple[bytes, Path], tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    epochs, truth = sim_stdout
    obs = tmp_path / "obs.jsonl"
    obs.write_bytes(epochs)
    assert main(["inspect", str(canyon_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tiles"] >= 1
    assert main(["obs", "convert", str(obs), "-o", str(tmp_path / "o.jsonl"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 8
    assert main(["simulate", "--archive", str(canyon_path), "--site", "22.3,114.17", "--duration-s", "2",
                 "-o", str(tmp_path / "s.jsonl"), "--truth", str(tmp_path / "t.csv"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 2
    labels = tmp_path / "labels.csv"
    labels.write_text("cn0,los\n" + "".join(f"{30 + i % 20},{int(i % 20 > 8)}\n" for i in range(200)))
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(labels.read_bytes())))
    assert main(["fit-cn0", "-", "-o", "-"]) == 0  # labels from stdin, the model to stdout
    cap = capsys.readouterr()
    assert json.loads(cap.out)["coefficients"] and "fitted on 200 samples" in cap.err
    assert main(["fit-cn0", str(labels), "-o", str(tmp_path / "m.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"]["provenance"]["n_samples"] == 200
    assert main(["evaluate", "--truth", str(truth), "--est", str(tmp_path / "none.csv"), "--json"]) == 1  # error
    capsys.readouterr()


def test_progress_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    from shadowmatch.cli.stdio import show_progress

    args = argparse.Namespace(quiet=False)
    for tty, wanted, quiet, expect in [(True, True, False, True), (False, True, False, False),
                                       (True, False, False, False), (True, True, True, False)]:
        monkeypatch.setattr(sys.stderr, "isatty", lambda tty=tty: tty)
        args.quiet = quiet
        assert show_progress(args, wanted) is expect
