"""The docs say what the code does: docs/notebook.md runs; api.md's error table, settings table and JSON
examples match the server's map, its Settings and real answers; tile-format.md's metadata keys are what the
worker writes; the README's command list is the installed subcommands."""

from __future__ import annotations

import asyncio
import math
import re
import tempfile
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.server.app import create_app
from shadowmatch.server.settings import Settings
from tests.server.conftest import CENTER_LAT_DEG, CENTER_LON_DEG, make_test_archive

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
def test_notebook_imports_from_three_public_entry_points() -> None:
    """docs/notebook.md uses the parts' public entry points only: shadowmatch.core, .worker, .evaluation."""
    import re

    text = (DOCS / "notebook.md").read_text(encoding="utf-8")
    places = set(re.findall(r"^from (shadowmatch[\w.]*) import", text, flags=re.M))
    assert places == {"shadowmatch.core", "shadowmatch.worker", "shadowmatch.evaluation"}, places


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


# --- api.md ------------------------------------------------------------------------------------------------


def call(app: Any, method: str, url: str, **kw: Any) -> httpx.Response:
    async def go() -> httpx.Response:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test") as c:
            return await c.request(method, url, **kw)

    return asyncio.run(go())


API = (DOCS / "api.md").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_test_archive(tmp_path_factory.mktemp("docs") / "street.pmtiles", points_per_side=16, n_az=36)


def _epoch() -> dict[str, Any]:
    sats = [{"constellation": "G", "prn": i + 1, "az_deg": (i * 37.0) % 360, "el_deg": 10.0 + (i * 7) % 70,
             "cn0_dbhz": 30.0 + i % 20, "tracked": i % 3 != 0} for i in range(12)]
    return {"utc": "2021-05-19T02:30:00Z", "satellites": sats,
            "fix": {"lat_deg": CENTER_LAT_DEG, "lon_deg": CENTER_LON_DEG, "accuracy_m": 10.0}}


async def _stalled_body() -> Any:
    """A body whose second part does not come within the read timeout."""
    yield b'{"epoch":'
    await asyncio.sleep(10.0)
    yield b"{}}"


def test_api_error_table_matches_the_server(archive: Path) -> None:
    from shadowmatch.server.errors import _HTTP_CODES, EXCEPTION_STATUS

    rows = table(section(API, "## Errors").split("The statuses", 1)[1])
    documented = {r[0].strip("`"): (int(r[1]), r[2]) for r in rows if r[0].startswith("`") and "/" not in r[0]}
    for r in rows:  # "`unauthorized` / `forbidden` | 401 / 403"
        if "/" in r[0]:
            for code, status in zip(re.findall(r"`(\w+)`", r[0]), r[1].split("/"), strict=True):
                documented[code] = (int(status), r[2])
    served = {code: status for status, code in EXCEPTION_STATUS.values()}
    served.update({code: status for status, code in _HTTP_CODES.items() if code != "not_acceptable"})
    assert {c: s for c, (s, _) in documented.items()} == served

    one = create_app(Settings(archives=[f"street={archive}"], access_log=False))
    two = create_app(Settings(archives=[f"street={archive}", f"other={archive}"], access_log=False))
    impatient = create_app(Settings(archives=[f"street={archive}"], access_log=False, read_timeout_s=0.3))
    nmea = {"content": b"hello\n", "headers": {"Content-Type": "text/plain"}}
    # (the words of the "when" column, the request that is that situation)
    situations: list[tuple[str, Any, str, str, dict[str, Any]]] = [
        ("a bad `bbox`", one, "GET", "/v1/datasets/street/tiles?bbox=1,2", {}),
        ("z > 30", one, "GET", "/v1/datasets/street/tiles/31/0/0", {}),
        ("an unknown `config` key", one, "POST", "/v1/match", {"json": {"epoch": _epoch(), "config": {"nope": 1}}}),
        ("a bad `config` value", one, "POST", "/v1/match", {"json": {"epoch": _epoch(), "config": {"radius_m": -1}}}),
        ("`config.search.max_tiles` above the tile cache", one, "POST", "/v1/match",
         {"json": {"epoch": _epoch(), "config": {"max_tiles": 10_000}}}),
        ("`start_utc` after `end_utc`", one, "POST", "/v1/match/batch",
         {"json": {"epochs": [_epoch()], "start_utc": "2021-05-20T00:00:00Z", "end_utc": "2021-05-19T00:00:00Z"}}),
        ("a manifest bbox covering too many tiles", one, "GET", "/v1/datasets/street/tiles?bbox=100,10,120,30", {}),
        ("x or y ≥ 2^z", one, "GET", "/v1/datasets/street/tiles/3/9/0", {}),
        ("none named on a server with several", two, "POST", "/v1/match", {"json": {"epoch": _epoch()}}),
        ("named twice and differently", two, "POST", "/v1/match?dataset=street",
         {"json": {"epoch": _epoch(), "dataset": "other"}}),
        ("an unknown dataset", one, "GET", "/v1/datasets/nope", {}),
        ("a tile the archive does not hold", one, "GET", "/v1/datasets/street/tiles/19/1/1", {}),
        ("an unknown path", one, "GET", "/nowhere", {}),
        ("a method the path does not take", one, "PUT", "/v1/datasets", {}),
        ("neither `application/json` nor `text/plain`", one, "POST", "/v1/match/batch",
         {"content": b"<x/>", "headers": {"Content-Type": "application/xml"}}),
        ("an NMEA body with no epochs", one, "POST", "/v1/match/batch", nmea),
        ("`/v1/match` with a body that is not `application/json`", one, "POST", "/v1/match", nmea),
        ("the request did not arrive in time", impatient, "POST", "/v1/match",
         {"content": _stalled_body(), "headers": {"Content-Type": "application/json"}}),
    ]
    for words, app, method, url, kw in situations:
        r = call(app, method, url, **kw)
        code = r.json()["error"]
        rows_saying = [c for c, (_, when) in documented.items() if words in when]
        assert rows_saying == [code], f"{words!r}: the server answers {r.status_code} {code}, api.md says {rows_saying}"
        assert documented[code][0] == r.status_code


def _settings_rows() -> list[list[str]]:
    return table(section(API, "## Settings (environment, prefix `SHADOWMATCH_`)"))


def test_api_settings_table_matches_settings() -> None:
    fields = Settings.model_fields
    documented: dict[str, str] = {}
    for name_cell, default, _ in _settings_rows():
        names = re.findall(r"`SHADOWMATCH_(\w+)`", name_cell)
        defaults = [d.strip() for d in default.split(",")] if len(names) > 1 else [default]
        for n, d in zip(names, defaults, strict=True):
            documented[n.lower()] = d
    assert set(documented) == set(fields), set(documented) ^ set(fields)
    for name, doc in documented.items():
        default = fields[name].get_default(call_default_factory=True)
        shown = doc.strip("`")
        if isinstance(default, bool):
            assert shown == str(default).lower(), name
        elif isinstance(default, int | float):
            assert float(shown.split(" ")[0]) == float(default), name
        elif isinstance(default, str) and not doc.startswith("("):
            assert shown == default, name
        else:  # "(none…)", "(from the request)": no value
            assert default in (None, []) or doc.startswith("the package"), name


def _keys(doc: Any, real: Any, where: str) -> None:
    """The documented example has the real answer's keys (recursively; a ``"…"`` key: a subset is shown)."""
    if isinstance(doc, dict):
        assert isinstance(real, dict), where
        if PARTIAL in doc:
            assert set(doc) - {PARTIAL} <= set(real), (where, set(doc) - set(real))
        else:
            assert set(doc) == set(real), (where, "documented only:", set(doc) - set(real), "served only:",
                                           set(real) - set(doc))
        for k, v in doc.items():
            if k != PARTIAL and isinstance(v, dict | list) and real.get(k) is not None:
                _keys(v, real[k], f"{where}.{k}")
    elif isinstance(doc, list) and doc and real:
        _keys(doc[0], real[0], f"{where}[0]")


def test_api_json_examples_have_the_real_keys(archive: Path) -> None:
    import json

    app = create_app(Settings(archives=[f"street={archive}"], access_log=False))
    tj = call(app, "GET", "/v1/datasets/street").json()
    real = {
        "### GET /v1/datasets": call(app, "GET", "/v1/datasets").json(),
        "### GET /v1/datasets/{dataset}": tj,
        "### GET /v1/datasets/{dataset}/tiles?bbox=min_lon,min_lat,max_lon,max_lat":
            call(app, "GET", f"/v1/datasets/street/tiles?bbox={','.join(map(str, tj['bounds']))}").json(),
        "### POST /v1/match": call(app, "POST", "/v1/match", json={"epoch": _epoch()}).json(),
        "### POST /v1/match/batch": call(app, "POST", "/v1/match/batch", json={"epochs": [_epoch()]}).json(),
        "### GET /readyz": call(app, "GET", "/readyz").json(),
        "## Errors": call(app, "POST", "/v1/match", json={"epoch": {**_epoch(), "satellites": [
            {**_epoch()["satellites"][0], "az_deg": 400.0}]}}).json(),
    }
    for heading, answer in real.items():
        examples = [json.loads(b) for b in blocks(section(API, heading), "json")]
        answer_example = examples[-1]  # request examples come first
        _keys(answer_example, answer, heading)
        if heading == "## Errors":
            assert answer_example["error"] == answer["error"] and answer["errors"][0]["field"] == "epoch.satellites[0].az_deg"
    # the request examples parse as what they claim to be
    from shadowmatch.server.schemas import MatchRequest

    MatchRequest.model_validate(json.loads(blocks(section(API, "### POST /v1/match"), "json")[0]))


# --- tile-format.md --------------------------------------------------------------------------------------------


def test_tile_format_metadata_keys_are_what_the_worker_writes() -> None:
    from shadowmatch.core.tiles.archive import REQUIRED_METADATA
    from shadowmatch.worker.build import quantisation_metadata

    text = section((DOCS / "tile-format.md").read_text(encoding="utf-8"), "## 8. Archive")
    listed = text.split("JSON metadata keys (all required):", 1)[1].split("\n\n", 1)[0]
    keys = [k for k in re.findall(r"`(\w+)`", listed) if k not in ("msl", "ellipsoidal", "ground", "unknown")]
    assert tuple(keys) == REQUIRED_METADATA
    para = text.split("`quantisation` is an object", 1)[1].split("\n\n", 1)[0]
    doc_q = dict(re.findall(r"`(\w+_(?:m|deg))`\s+\(([\d.]+)\)", para))
    q = quantisation_metadata()
    assert set(doc_q) == set(q)
    assert all(math.isclose(float(doc_q[k]), q[k]) for k in q)


# --- README ----------------------------------------------------------------------------------------------------


def test_readme_command_list_is_the_installed_commands() -> None:
    import argparse
    from importlib.metadata import entry_points

    from shadowmatch.cli import COMMAND_GROUP, build_parser

    text = section(README.read_text(encoding="utf-8"), "## Command line")
    (listing,) = blocks(text, "text")
    documented: dict[str, str] = {}
    for line in listing.splitlines():
        m = re.match(r"shadowmatch ([a-z0-9-]+(?: convert)?)\b.*\[(\w+)\]\s*$", line)
        assert m, line
        documented[m.group(1)] = m.group(2)
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    leaves = {("obs convert" if name == "obs" else name) for name in sub.choices}
    assert set(documented) == leaves, set(documented) ^ leaves
    # the [part] tag: the distribution that registers the command (skymask comes with build)
    part_of = {ep.name: ep.value.split(".")[1] for ep in entry_points(group=COMMAND_GROUP)}
    part_of["skymask"] = part_of["build"]
    part_of["obs convert"] = part_of["obs"]
    part_of = {k: ("core" if v == "cli" else v) for k, v in part_of.items()}
    assert {k: part_of[k] for k in documented} == documented



def test_matching_doc_lists_every_registered_scheme() -> None:
    """docs/matching.md §2 names the registry's schemes, in its order, and no other."""
    from shadowmatch.core.match.schemes import SCHEMES

    text = (DOCS / "matching.md").read_text(encoding="utf-8")
    m = re.search(r"all read it: ((?:`[a-z0-9_]+`(?: · )?)+)", text)
    assert m is not None, "docs/matching.md §2 lost its list of registered schemes"
    assert re.findall(r"`([a-z0-9_]+)`", m.group(1)) == list(SCHEMES)


def test_observations_doc_lists_every_registered_reader() -> None:
    """docs/observations.md's table of readers names the registry's readers, in its order, and no other."""
    from shadowmatch.core.obs.readers import READERS

    text = (DOCS / "observations.md").read_text(encoding="utf-8")
    m = re.search(r"The registered readers, in the order detection asks them:\n\n((?:\|.*\n)+)", text)
    assert m is not None, "docs/observations.md lost its table of registered readers"
    rows = m.group(1).splitlines()[2:]  # header and rule
    assert [re.match(r"\| `([a-z0-9_]+)` \|", r).group(1) for r in rows if re.match(r"\| `", r)] == list(READERS)
    assert len(rows) == len(READERS)
    assert "--format " + "|".join(READERS) + "]" in text  # the CLI line
