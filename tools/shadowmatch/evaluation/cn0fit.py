"""Labelled C/N0 data for fitting P(LOS | C/N0): readers for the smartLoc CSV and a plain CSV.

A labels file is a delimited text file (``,`` or ``;``) with a header. The C/N0 column and the label
column are found by name: C/N0 from ``cn0_dbhz``, ``cn0``, ``cno`` or a header containing
``Carrier-to-noise``; the label from ``los`` (1 = LOS), ``nlos`` (1 = NLOS) or a header starting with
``NLOS`` (the smartLoc form: ``0 == no, 1 == yes, # == No Information``). Rows whose label is not 0/1
are skipped and counted.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.errors import InputError
from shadowmatch.core.match.scoring import CN0Model, fit_cn0_model

__all__ = ["fit_labels_file", "read_labels"]


def _find(header: list[str], names: tuple[str, ...], contains: tuple[str, ...] = ()) -> int | None:
    low = [h.strip().lower() for h in header]
    for n in names:
        if n in low:
            return low.index(n)
    for i, h in enumerate(low):
        if any(c in h for c in contains):
            return i
    return None


def read_labels(
    path: str | Path, *, cn0_column: str | None = None, label_column: str | None = None
) -> tuple[NDArray[np.float64], NDArray[np.bool_], int]:
    """(C/N0 [dB-Hz] (n,), is_LOS (n,), skipped rows) from a labels file (see the module docstring)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read labels file {p}: {exc.strerror}") from None
    first = text.split("\n", 1)[0]
    delim = ";" if first.count(";") > first.count(",") else ","
    rows = list(csv.reader(text.splitlines(), delimiter=delim))
    if len(rows) < 2:
        raise InputError(f"{p}: a labels file needs a header and at least one row")
    header = rows[0]
    ci = header.index(cn0_column) if cn0_column else _find(header, ("cn0_dbhz", "cn0", "cno", "snr"), ("carrier-to-noise",))
    if cn0_column is None and ci is None:
        raise InputError(f"{p}: no C/N0 column (cn0_dbhz, cn0, cno or 'Carrier-to-noise…'); use --cn0-column")
    nlos = True
    if label_column:
        li: int | None = header.index(label_column)
        nlos = "nlos" in label_column.lower()
    else:
        li = _find(header, ("nlos",), ("nlos",))
        if li is None:
            li = _find(header, ("los", "is_los"))
            nlos = False
    if li is None or ci is None:
        raise InputError(f"{p}: no label column (los, nlos or 'NLOS…'); use --label-column")
    cn0: list[float] = []
    lab: list[bool] = []
    skipped = 0
    for r in rows[1:]:
        if len(r) <= max(ci, li):
            skipped += 1
            continue
        v = r[li].strip()
        try:
            c = float(r[ci])
        except ValueError:
            skipped += 1
            continue
        if v not in ("0", "1") or not np.isfinite(c):
            skipped += 1
            continue
        cn0.append(c)
        lab.append((v == "0") if nlos else (v == "1"))
    return np.asarray(cn0, dtype=np.float64), np.asarray(lab, dtype=bool), skipped


def fit_labels_file(path: str | Path, *, degree: int = 2, dataset: str | None = None, **kw: str | None) -> CN0Model:
    """Fit P(LOS | C/N0) on a labels file; provenance names the file and skipped rows."""
    cn0, los, skipped = read_labels(path, **kw)
    model = fit_cn0_model(cn0, los, degree=degree, dataset=dataset or Path(path).name)
    model.provenance["skipped_rows"] = skipped
    return model
