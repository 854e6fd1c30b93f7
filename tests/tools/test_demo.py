"""``shadowmatch demo``: the one-command tour (quick mode), its agreement with ``shadowmatch evaluate``,
and its message when a piece is missing."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from shadowmatch.cli import main


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_demo_quick_runs_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import logging

    out = tmp_path / "demo"
    levels = {n: logging.getLogger(n).level for n in ("httpx", "matplotlib", "shadowmatch")}
    assert main(["demo", "--quick", "--out", str(out), "--json"]) == 0
    # the demo quiets those loggers while it runs and puts them back (a later command in this process logs)
    assert {n: logging.getLogger(n).level for n in levels} == levels
    cap = capsys.readouterr()
    text = " ".join(cap.err.split())  # --json: the steps and tables on stderr (the caption wraps with the table)
    assert json.loads(cap.out) == json.loads((out / "results.json").read_text())  # the results on stdout
    for what in ("[1/7] building the synthetic city", "starting the server", "caching the regions",
                 "simulating walks", "matching", "5/5 identical", "counts with its conventional fix",
                 "|cross| ≤ 5 m (correct side) [%]", "fell back to conventional [n]", str(out / "plots")):
        assert what in text, what
    res = json.loads((out / "results.json").read_text())
    single = {"conventional", "SS22", "SS23", "SS32", "SS33", "prob", "GN"}
    labels = single | {"prob+grid", "prob+PF", "prob+smoother"}  # filtered over time per walk; the default batch
    assert set(res["summary"]) == labels
    assert res["n_epochs"] > 20
    for name in ("score_map.png", "sky_plot.png", "success_rates.png", "cross_street_cdf.png"):
        p = out / "plots" / name
        assert p.stat().st_size > 10_000 and p.read_bytes()[:4] == b"\x89PNG"
    md = (out / "table.md").read_text()
    assert md.count("|") > 20 and all(f"| {lab} |" in md or f" {lab} |" in md for lab in labels)
    s = res["summary"]
    for lab in labels:  # every epoch is counted: its own fix or the conventional one
        assert s[lab]["n_epochs"] == res["n_epochs"]
        assert s[lab]["n_fixes"] + s[lab]["n_fallback"] == res["n_epochs"]
    # shadow matching beats the conventional fix across the street (SS32/SS33 on the simulated walks)
    side = {lab: s[lab]["success_cross"]["le_5m"] for lab in labels}
    assert max(side["SS32"], side["SS33"]) > side["conventional"]
    assert min(side["prob+grid"], side["prob+PF"], side["prob+smoother"]) > side["conventional"]

    # the CSVs it writes give the same numbers through `shadowmatch evaluate` (one toolkit)
    js = tmp_path / "eval.json"
    csvs = [out / f"fixes_{s_}.csv" for s_ in ("ss22", "ss23", "ss32", "ss33", "prob", "gn")]
    assert main(["evaluate", "--truth", str(out / "truth.csv"), "--est", *map(str, csvs),
                 "--label", "SS22", "SS23", "SS32", "SS33", "prob", "GN", "--street", "truth",
                 "--json", str(js)]) == 0
    ev = json.loads(js.read_text())
    assert set(ev) == single
    for lab in single:
        assert ev[lab]["n_fixes"] == s[lab]["n_fixes"]
        if s[lab]["n_fallback"] == 0:  # without fallbacks both count the same epochs (CSV: 1e-9 deg ≈ 0.1 mm)
            assert ev[lab]["cross"]["rms_m"] == pytest.approx(s[lab]["cross"]["rms_m"], abs=1e-3)
            assert ev[lab]["horizontal"]["p95_m"] == pytest.approx(s[lab]["horizontal"]["p95_m"], abs=1e-3)
            assert ev[lab]["success_cross"] == pytest.approx(s[lab]["success_cross"])


def test_demo_names_a_missing_piece(tmp_path: Path) -> None:
    """A missing piece of a broken install (here the worker's synthetic city) is named, with the distribution
    to install, before any work. Run in a fresh interpreter whose import system refuses that one module, so modules other tests
    imported (or patched) cannot hide or fake it."""
    out = tmp_path / "d"
    script = textwrap.dedent(
        f"""
        import sys
        from importlib.abc import MetaPathFinder

        class Refuse(MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "shadowmatch.worker.synthetic":
                    raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
                return None

        sys.meta_path.insert(0, Refuse())
        from shadowmatch.cli import main
        sys.exit(main(["demo", "--quick", "--out", {str(out)!r}]))
        """
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    assert "shadowmatch.worker.synthetic" in r.stderr
    assert "pip install shadowmatch-worker" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()  # reported before any work: nothing built, no folder made


def test_demo_table_markdown_renders_every_row_in_its_columns() -> None:
    """Labels such as ``|cross| ≤ 5 m`` hold pipes: escaped, every row has as many cells as the header
    (checked with markdown-it-py, the CommonMark/GFM parser)."""
    from markdown_it import MarkdownIt

    from shadowmatch.evaluation.tables import results_table

    stats = {"n_epochs": 10, "n_fixes": 9, "n_fallback": 1, "with_fallback": True, "availability": 0.9,
             "horizontal": {"mean_abs_m": 1.0, "rms_m": 1.2, "p50_m": 0.9, "p95_m": 2.0},
             "along": {"mean_abs_m": 1.0, "rms_m": 1.2, "p50_m": 0.9, "p95_m": 2.0},
             "cross": {"mean_abs_m": 1.0, "rms_m": 1.2, "p50_m": 0.9, "p95_m": 2.0},
             "success_cross": {f"le_{k}m": 0.5 for k in range(1, 6)}, "ms_per_epoch": 3.0}
    md = results_table({"conventional": stats, "SS33": stats, "prob+smoother": stats}, caption="c", markdown=True)
    tokens = MarkdownIt("commonmark").enable("table").parse(md)
    rows: list[int] = []
    for t in tokens:
        if t.type == "tr_open":
            rows.append(0)
        elif t.type in ("th_open", "td_open"):
            rows[-1] += 1
    assert len(rows) > 10 and set(rows) == {4}, rows  # metric + 3 methods in every row
    cells = [t.content for t in tokens if t.type == "inline"]
    assert any(c.startswith("|cross| ≤ 5 m") for c in cells), cells


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_demo_serve_keeps_the_viewer_up(tmp_path: Path) -> None:
    """``demo --quick --serve``: after the table, the printed viewer URL answers with the viewer and the API,
    until SIGTERM stops it cleanly."""
    import re
    import signal
    import time

    import httpx

    out = tmp_path / "demo"
    proc = subprocess.Popen([sys.executable, "-m", "shadowmatch.cli", "demo", "--quick", "--no-tst", "--out",
                             str(out), "--serve"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines: list[str] = []
        url = None
        deadline = time.monotonic() + 240
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"the viewer at (http://127\.0\.0\.1:\d+/\?dataset=synthetic)", line)
            if m:
                url = m.group(1)
                break
        assert url is not None, "".join(lines[-20:])
        text = "".join(lines)
        assert "viewer at http://127.0.0.1:" in text and "--serve keeps it" in text  # the step line says so too
        r = httpx.get(url, headers={"Accept": "text/html"}, timeout=10)
        assert r.status_code == 200 and "viewer.js" in r.text
        base = url.split("/?")[0]
        assert [d["id"] for d in httpx.get(f"{base}/v1/datasets", timeout=10).json()["datasets"]] == ["synthetic"]
        assert httpx.get(f"{base}/docs", timeout=10).status_code == 200
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0 and "server stopped" in rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_text_table_fits_a_terminal() -> None:
    """Ten methods side by side were 150 characters wide: the text table comes in blocks of ≤ 100."""
    from shadowmatch.evaluation.tables import TEXT_WIDTH, results_table

    stats = {"n_epochs": 10, "n_fixes": 9, "n_fallback": 1, "with_fallback": True, "availability": 0.9,
             "horizontal": {"mean_abs_m": 1.0, "rms_m": 1.2, "p50_m": 0.9, "p95_m": 2.0},
             "along": {"mean_abs_m": 1.0, "rms_m": 1.2, "p50_m": 0.9, "p95_m": 2.0},
             "cross": {"mean_abs_m": 1.0, "rms_m": 1.2, "p50_m": 0.9, "p95_m": 2.0},
             "success_cross": {f"le_{k}m": 0.5 for k in range(1, 6)}, "ms_per_epoch": 3.0}
    labels = ["conventional", "SS22", "SS23", "SS32", "SS33", "prob", "GN", "prob+grid", "prob+PF", "prob+smoother"]
    text = results_table({lab: stats for lab in labels}, caption="c")
    assert max(len(line) for line in text.splitlines()) <= TEXT_WIDTH
    assert all(lab in text for lab in labels)
    assert text.count("|cross| ≤ 5 m (correct side) [%]") == 2  # two blocks, each with every metric
