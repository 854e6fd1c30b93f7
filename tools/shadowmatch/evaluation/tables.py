"""CSV forms of fixes and truth: what ``shadowmatch match`` writes and ``evaluate``/``simulate`` read.

Fix CSV (one row per epoch, :data:`FIX_COLUMNS`): ``utc`` ISO 8601, coordinates [deg], ``h_m``
(ellipsoidal if the archive's heights were offset to it, see ``--height-offset-m``), uncertainty
columns [m, deg], the initial fix, counts, ``quality`` and ``reason`` (empty coordinates when no
solution).

Truth CSV: a header with ``lat_deg``, ``lon_deg`` and a time column (``gps_millis``, ``utc`` or
``tow_s``), optionally ``h_m``, ``street_azimuth_deg``, ``site``, ``side``. The headerless
GraphGNSSLib form ``GPS TOW, TOW, lat, lon, h`` (``groundTruth_TST.csv``) is read too.

In memory: :func:`fix_table` (fixes → :class:`FixTable`) and :func:`truth_from_rows` (the simulator's
truth rows → :class:`Truth`) give the same arrays as writing the CSV and reading it back.

:func:`results_table` is THE paper-style table of :func:`~shadowmatch.evaluation.metrics.error_stats`
results: one column per method (schemes side by side with the conventional fix), one row per metric,
as plain text or Markdown.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.obs.observations import utc_to_gps_millis

__all__ = [
    "FIX_COLUMNS",
    "FixTable",
    "Truth",
    "fix_table",
    "read_fixes_csv",
    "read_truth_csv",
    "results_table",
    "truth_from_rows",
    "write_fixes_csv",
    "write_truth_csv",
]


FIX_COLUMNS: tuple[str, ...] = (
    "utc", "gps_millis", "lat_deg", "lon_deg", "h_m", "sigma_east_m", "sigma_north_m",
    "ellipse_semi_major_m", "ellipse_semi_minor_m", "ellipse_azimuth_deg", "radius95_m",
    "init_lat_deg", "init_lon_deg", "quality", "n_candidates", "n_top", "n_satellites", "score",
    "scheme", "filter", "street_azimuth_deg", "search_radius_m", "reason",
)


def _fmt(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.9f}".rstrip("0").rstrip(".") if abs(v) < 1e6 else f"{v:.3f}"
    if isinstance(v, datetime):
        return v.isoformat().replace("+00:00", "Z")
    return str(v)


def write_fixes_csv(fixes: Iterable[Fix], path: str | Path) -> int:
    """Write fixes as CSV (:data:`FIX_COLUMNS`); returns the number of rows."""
    n = 0
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(FIX_COLUMNS)
        for fx in fixes:
            d = fx.model_dump()
            w.writerow([_fmt(d.get(c)) for c in FIX_COLUMNS])
            n += 1
    return n


@dataclass
class FixTable:
    """Fix rows as arrays (n,): ``gps_millis``, ``lat_deg``/``lon_deg`` (NaN without a fix),
    ``init_lat_deg``/``init_lon_deg``, ``street_azimuth_deg``, ``radius95_m``; ``scheme``, ``filter``,
    ``quality``, ``reason`` lists."""

    gps_millis: F64
    lat_deg: F64
    lon_deg: F64
    init_lat_deg: F64
    init_lon_deg: F64
    street_azimuth_deg: F64
    radius95_m: F64
    scheme: list[str]
    filter: list[str]
    quality: list[str]
    reason: list[str]

    @property
    def ok(self) -> NDArray[np.bool_]:
        return np.isfinite(self.lat_deg) & np.isfinite(self.lon_deg)

    @property
    def label(self) -> str:
        s = self.scheme[0] if self.scheme else "?"
        f = self.filter[0] if self.filter else "none"
        return s if f in ("", "none") else f"{s}+{f}"


def _float(v: str | None) -> float:
    try:
        return float(v) if v not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _gps_ms_of(row: dict[str, str]) -> float:
    if row.get("gps_millis"):
        return float(row["gps_millis"])
    if row.get("utc"):
        return utc_to_gps_millis(datetime.fromisoformat(row["utc"].replace("Z", "+00:00")))
    raise InputError("each row needs a 'gps_millis' or 'utc' value")


def read_fixes_csv(path: str | Path) -> FixTable:
    """Read a fix CSV written by :func:`write_fixes_csv` (or any CSV with the same column names)."""
    p = Path(path)
    try:
        rows = list(csv.DictReader(p.read_text(encoding="utf-8").splitlines()))
    except OSError as exc:
        raise InputError(f"cannot read {p}: {exc.strerror}") from None
    if rows and ("lat_deg" not in rows[0] or "lon_deg" not in rows[0]):
        raise InputError(f"{p}: a fix CSV needs lat_deg and lon_deg columns (and utc or gps_millis)")

    def col(name: str) -> F64:
        return np.array([_float(r.get(name)) for r in rows], dtype=np.float64)

    return FixTable(
        np.array([_gps_ms_of(r) for r in rows], dtype=np.float64), col("lat_deg"), col("lon_deg"),
        col("init_lat_deg"), col("init_lon_deg"), col("street_azimuth_deg"), col("radius95_m"),
        [r.get("scheme", "") or "" for r in rows], [r.get("filter", "") or "" for r in rows],
        [r.get("quality", "") or "" for r in rows], [r.get("reason", "") or "" for r in rows],
    )


def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


def fix_table(fixes: Sequence[Fix]) -> FixTable:
    """The fixes as a :class:`FixTable` (what :func:`read_fixes_csv` gives for their CSV): a fix with
    ``ok=False`` has NaN coordinates; its initial fix stays."""
    def col(name: str) -> F64:
        return np.array([_num(getattr(f, name)) for f in fixes], dtype=np.float64)

    gms = np.array([f.gps_millis if f.gps_millis is not None else utc_to_gps_millis(f.utc) for f in fixes],
                   dtype=np.float64)
    ok = np.array([f.ok for f in fixes], dtype=bool)
    return FixTable(
        gms, np.where(ok, col("lat_deg"), np.nan), np.where(ok, col("lon_deg"), np.nan), col("init_lat_deg"),
        col("init_lon_deg"), col("street_azimuth_deg"), col("radius95_m"), [f.scheme for f in fixes],
        [f.filter for f in fixes], [f.quality for f in fixes], [f.reason or "" for f in fixes],
    )


@dataclass
class Truth:
    """Truth arrays (n,): ``t_s`` GPS seconds (since 1980, or of the week when ``tow_only``),
    ``lat_deg``, ``lon_deg``, ``h_m``, ``street_azimuth_deg`` (NaN if unknown), ``site``, ``side``."""

    t_s: F64
    lat_deg: F64
    lon_deg: F64
    h_m: F64
    street_azimuth_deg: F64
    site: NDArray[np.int64]
    side: NDArray[np.int64]
    tow_only: bool = False


def read_truth_csv(path: str | Path) -> Truth:
    """Read a truth CSV (see the module docstring)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {p}: {exc.strerror}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith(("#", "%"))]
    if not lines:
        raise InputError(f"{p}: empty truth file")
    first = lines[0].split(",")
    try:
        [float(x) for x in first]
        headerless = True
    except ValueError:
        headerless = False
    if headerless:
        a = np.array([[float(x) for x in ln.split(",")[:5]] for ln in lines], dtype=np.float64)
        if a.shape[1] < 4:
            raise InputError(f"{p}: headerless truth rows need 'GPS TOW, TOW, lat, lon[, h]'")
        n = len(a)
        h = a[:, 4] if a.shape[1] > 4 else np.full(n, np.nan)
        return Truth(a[:, 0], a[:, 2], a[:, 3], h, np.full(n, np.nan), np.zeros(n, np.int64), np.zeros(n, np.int64), True)
    rows = list(csv.DictReader(lines))
    if "lat_deg" not in rows[0] or "lon_deg" not in rows[0]:
        raise InputError(f"{p}: a truth CSV needs lat_deg and lon_deg columns")
    tow_only = not (rows[0].get("gps_millis") or rows[0].get("utc")) and bool(rows[0].get("tow_s"))
    t = np.array(
        [float(r["tow_s"]) if tow_only else _gps_ms_of(r) / 1000.0 for r in rows], dtype=np.float64
    )
    return Truth(
        t,
        np.array([float(r["lat_deg"]) for r in rows]),
        np.array([float(r["lon_deg"]) for r in rows]),
        np.array([_float(r.get("h_m")) for r in rows]),
        np.array([_float(r.get("street_azimuth_deg")) for r in rows]),
        np.array([int(r.get("site") or 0) for r in rows], dtype=np.int64),
        np.array([int(r.get("side") or 0) for r in rows], dtype=np.int64),
        tow_only,
    )


def write_truth_csv(rows: Sequence[object], path: str | Path) -> int:
    """Write the simulator's truth rows (``TruthRow``) as CSV."""
    cols = ("utc", "gps_millis", "lat_deg", "lon_deg", "h_m", "street_azimuth_deg", "site", "side")
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(getattr(r, c)) for c in cols])
    return len(rows)


def truth_from_rows(rows: Sequence[Any]) -> Truth:
    """The simulator's truth rows (:class:`~shadowmatch.evaluation.simulation.TruthRow`: ``gps_millis``,
    ``lat_deg``, ``lon_deg``, ``h_m``, ``street_azimuth_deg``, ``site``, ``side``) as a :class:`Truth`."""
    def col(name: str) -> F64:
        return np.array([_num(getattr(r, name)) for r in rows], dtype=np.float64)

    return Truth(
        col("gps_millis") / 1000.0, col("lat_deg"), col("lon_deg"), col("h_m"), col("street_azimuth_deg"),
        np.array([int(r.site) for r in rows], dtype=np.int64), np.array([int(r.side) for r in rows], dtype=np.int64),
    )


# --- the paper-style table -------------------------------------------------------------------------

FALLBACK_NOTE = (
    "An epoch without a shadow-matching fix counts with its conventional fix (the device would report it): "
    "'own fix' is the share of epochs with a fix of their own, 'fell back' how many used the conventional one; "
    "the error rows cover every epoch."
)
"""The caption sentence :func:`results_table` adds when a result counted fallbacks."""
NO_FALLBACK_NOTE = "Error rows cover the epochs with a fix ('fix available' of all epochs)."
"""The caption sentence :func:`results_table` adds when no result counted fallbacks."""

_SUCCESS_NAMES = {2: "footpath vs lane", 5: "correct side"}


def _table_rows(results: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, list[str]]]:
    """(row label, one cell per method) of the paper-style table."""
    labels = list(results)

    def cells(get: Any, fmt: str) -> list[str]:
        out = []
        for lab in labels:
            try:
                v = get(results[lab])
            except (KeyError, TypeError):
                v = None
            out.append("-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v))
        return out

    fallback = any(r.get("with_fallback") for r in results.values())
    rows: list[tuple[str, list[str]]] = [("epochs [n]", cells(lambda r: r["n_epochs"], "{:d}"))]
    if fallback:
        rows.append(("own fix [%]", cells(lambda r: 100.0 * r["availability"], "{:.1f}")))
        rows.append(("fell back to conventional [n]", cells(lambda r: r.get("n_fallback", 0), "{:d}")))
    else:
        rows.append(("fix available [%]", cells(lambda r: 100.0 * r["availability"], "{:.1f}")))
    for part, name in (("horizontal", "horizontal"), ("along", "along-street"), ("cross", "cross-street")):
        rows.append((f"{name} mean |e| [m]", cells(lambda r, p=part: r[p]["mean_abs_m"], "{:.2f}")))
        rows.append((f"{name} RMS [m]", cells(lambda r, p=part: r[p]["rms_m"], "{:.2f}")))
        if part != "along":
            rows.append((f"{name} 95th pct [m]", cells(lambda r, p=part: r[p]["p95_m"], "{:.2f}")))
    for k in range(1, 6):
        extra = f" ({_SUCCESS_NAMES[k]})" if k in _SUCCESS_NAMES else ""
        rows.append((f"|cross| ≤ {k} m{extra} [%]",
                     cells(lambda r, k=k: None if r["success_cross"][f"le_{k}m"] is None
                           else 100.0 * r["success_cross"][f"le_{k}m"], "{:.1f}")))
    if any("ms_per_epoch" in r for r in results.values()):
        rows.append(("matching time [ms/epoch]", cells(lambda r: r.get("ms_per_epoch"), "{:.2f}")))
    return rows


def results_table(results: Mapping[str, Mapping[str, Any]], *, caption: str = "", markdown: bool = False) -> str:
    """The paper-style table (Wang, Groves & Ziebart 2013, Table 3 / Figure 22): one column per method
    — the keys of ``results``, each an :func:`~shadowmatch.evaluation.metrics.error_stats` result, e.g.
    ``conventional`` and the schemes — and one row per metric: epochs, availability (and fallbacks),
    horizontal / along- / cross-street errors, cross-street success rates ≤ 1…5 m, and the matching
    time when a result has ``ms_per_epoch``.

    The caption gets one sentence saying how epochs without a fix were counted
    (:data:`FALLBACK_NOTE` or :data:`NO_FALLBACK_NOTE`). ``markdown=True``: a Markdown table with
    the caption above it.
    """
    if not results:
        raise InputError("results_table needs at least one result")
    fallback = any(r.get("with_fallback") for r in results.values())
    cap = " ".join(t for t in (caption.strip(), FALLBACK_NOTE if fallback else NO_FALLBACK_NOTE) if t)
    labels = list(results)
    rows = _table_rows(results)
    if markdown:
        out = [cap, "", "| metric | " + " | ".join(map(_md_cell, labels)) + " |", "|---|" + "---:|" * len(labels)]
        out += [f"| {_md_cell(name)} | " + " | ".join(map(_md_cell, cells)) + " |" for name, cells in rows]
        return "\n".join(out)
    w0 = max(len(name) for name, _ in rows) + 1
    widths = [max(8, len(lab), *(len(c[i]) for _, c in rows)) + 2 for i, lab in enumerate(labels)]
    # columns in blocks that fit TEXT_WIDTH (a terminal), the metric names repeated in each block
    blocks: list[list[int]] = [[]]
    for i, w in enumerate(widths):
        if blocks[-1] and w0 + sum(widths[j] for j in blocks[-1]) + w > TEXT_WIDTH:
            blocks.append([])
        blocks[-1].append(i)
    width = max(w0 + sum(widths[j] for j in b) for b in blocks)
    out = _wrap(cap, width)
    for b in blocks:
        head = " " * w0 + "".join(f"{labels[j]:>{widths[j]}s}" for j in b)
        out += ["", head, "-" * len(head)]
        out += [f"{name:{w0}s}" + "".join(f"{cells[j]:>{widths[j]}s}" for j in b) for name, cells in rows]
    return "\n".join(out)


TEXT_WIDTH = 100
"""The text table's width [characters]: wider tables are split into blocks of columns."""


def _md_cell(text: str) -> str:
    """A Markdown table cell: ``|`` escaped (``|e|`` would otherwise end the cell and shift the row)."""
    return str(text).replace("|", "\\|")


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width=max(60, width)) or [""]
