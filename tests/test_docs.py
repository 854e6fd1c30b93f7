"""The docs say what the code does: docs/notebook.md runs."""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
README = DOCS.parent / "README.md"
PARTIAL = "…"
"""A key (or value) of a documented example that stands for "and the rest"."""


def blocks(text: str, lang: str) -> list[str]:
    """The fenced code blocks of ``lang`` in a Markdown text, in order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def section(text: str, heading: str) -> str:
    """The text under a heading (up to the next heading of the same or a higher level)."""
    level = heading.split(" ")[0]
    start = text.index(f"\n{heading}\n") + len(heading) + 2
    m = re.search(rf"^#{{1,{len(level)}}} ", text[start:], flags=re.M)
    return text[start:start + m.start()] if m else text[start:]


def table(text: str) -> list[list[str]]:
    """The rows (cells stripped) of the first Markdown table in ``text``, without its header."""
    rows = [ln for ln in text.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[2:]]


# --- docs/notebook.md runs ------------------------------------------------------------------------------


@pytest.mark.slow
def test_notebook_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every Python block of docs/notebook.md, in order, in one namespace (as a notebook's cells)."""
    import matplotlib

    backend = matplotlib.get_backend()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the notebook's mkdtemp() lands in tmp_path
    ns: dict[str, Any] = {"__name__": "__notebook__"}
    cells = blocks((DOCS / "notebook.md").read_text(encoding="utf-8"), "python")
    assert len(cells) >= 5
    for i, cell in enumerate(cells):
        exec(compile(cell, f"docs/notebook.md, cell {i + 1}", "exec"), ns)
    assert matplotlib.get_backend() == backend  # the plotting functions choose no backend
    assert (ns["work"] / "evaluation.png").stat().st_size > 10_000
    ns["tiles"].close()
