"""``shadowmatch demo``: the one-command tour (quick mode), and its message when a piece is missing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shadowmatch.cli import main


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_demo_quick_runs_end_to_end(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for what in ("[1/7] building the synthetic city", "starting the server", "caching the regions",
                 "simulating walks", "matching", "identical", "correct side", str(out / "plots")):
        assert what in text, what
    res = json.loads((out / "results.json").read_text())
    assert set(res["summary"]) == {"conventional", "SS22", "SS23", "SS32", "SS33", "prob", "GN"}
    assert res["n_epochs"] > 20
    for name in ("score_map.png", "sky_plot.png", "success_rates.png", "cross_street_cdf.png"):
        p = out / "plots" / name
        assert p.stat().st_size > 10_000 and p.read_bytes()[:4] == b"\x89PNG"
    assert (out / "table.md").read_text().count("|") > 20
    # shadow matching beats the conventional fix across the street (SS32/SS33 on the simulated walks)
    s = res["summary"]
    assert max(s["SS32"]["correct_side_pct"], s["SS33"]["correct_side_pct"]) > s["conventional"]["correct_side_pct"]


def test_demo_names_a_missing_piece(tmp_path: Path, monkeypatch, capsys) -> None:
    import importlib

    real_im = importlib.import_module

    def fake_im(name: str, package: str | None = None) -> object:
        if name == "shadowmatch.worker.synthetic":
            raise ImportError(f"No module named {name!r}")
        return real_im(name, package)

    monkeypatch.setattr(importlib, "import_module", fake_im)
    assert main(["demo", "--quick", "--out", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err
    assert "the synthetic city" in err and "pip install -e '.[worker]'" in err
