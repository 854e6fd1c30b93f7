"""pandas DataFrames and GeoJSON of fixes and evaluations, for notebooks.

pandas is imported when a frame is made (the tools' optional extra ``shadowmatch-tools[pandas]``; the thin
client never needs it). GeoJSON needs nothing beyond the standard library.

- :func:`fixes_frame`: one row per fix, every :class:`~shadowmatch.core.match.fix.Fix` field (``utc`` as a UTC
  timestamp); GeoJSON of fixes is :func:`shadowmatch.core.export.fixes_geojson`.
- :func:`errors_frame`: one row per (method, epoch) of :func:`~shadowmatch.evaluation.metrics.compare`'s
  errors: time, estimate and truth positions, horizontal / along / cross-street errors, fallback.
- :func:`results_frame`: the paper-style table of :func:`~shadowmatch.evaluation.metrics.error_stats`
  results, one row per method, one column per metric (``results_frame(r).T`` is the printed table's layout).
- :func:`errors_geojson`: each compared epoch as a LineString from the truth to the estimate (the error
  vector), with the errors as properties: a map of where each method went wrong.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from shadowmatch.core.export import fix_records
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.obs.observations import SECONDS_PER_WEEK, gps_millis_to_utc
from shadowmatch.evaluation.metrics import ErrorSet

__all__ = ["errors_frame", "errors_geojson", "fixes_frame", "results_frame"]


def _pandas() -> Any:
    try:
        import pandas as pd
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("DataFrames need pandas: pip install 'shadowmatch-tools[pandas]'", name="pandas") from exc
    return pd


def fixes_frame(fixes: Iterable[Fix]) -> Any:
    """A DataFrame with one row per fix and a column per :class:`Fix` field (``utc``: UTC timestamps; NaN for
    missing numbers)."""
    pd = _pandas()
    df = pd.DataFrame.from_records(fix_records(fixes), columns=list(Fix.model_fields))
    df["utc"] = pd.to_datetime(df["utc"], utc=True)
    for col in df.columns:
        if col not in ("utc", "reason", "quality", "scheme", "filter", "ok", "cov_en_m2"):
            df[col] = pd.to_numeric(df[col], errors="coerce")
    return df


def _per_label(errors: ErrorSet | Mapping[str, ErrorSet]) -> dict[str, ErrorSet]:
    return {"": errors} if isinstance(errors, ErrorSet) else dict(errors)


def _col(es: ErrorSet, name: str, n: int) -> Any:
    v = getattr(es, name)
    return np.full(n, np.nan) if v is None else np.asarray(v, dtype=np.float64)


def errors_frame(errors: ErrorSet | Mapping[str, ErrorSet]) -> Any:
    """A DataFrame of per-epoch errors: ``method``, ``utc`` (from the truth's time when it is absolute),
    ``lat_deg``/``lon_deg`` (estimate), ``truth_lat_deg``/``truth_lon_deg``, ``horizontal_m``, ``along_m``,
    ``cross_m`` (signed), ``fallback``. ``errors``: one :class:`ErrorSet` or ``compare``'s {label: ErrorSet}."""
    pd = _pandas()
    parts = []
    for label, es in _per_label(errors).items():
        n = len(es.horizontal_m)
        t = _col(es, "t_s", n)
        d = {
            "method": [label] * n,
            "t_s": t,
            "lat_deg": _col(es, "lat_deg", n), "lon_deg": _col(es, "lon_deg", n),
            "truth_lat_deg": _col(es, "truth_lat_deg", n), "truth_lon_deg": _col(es, "truth_lon_deg", n),
            "horizontal_m": es.horizontal_m, "along_m": es.along_m, "cross_m": es.cross_m,
            "fallback": es.fallback if es.fallback is not None else np.zeros(n, dtype=bool),
        }
        parts.append(pd.DataFrame(d))
    df = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    t_all = df["t_s"].to_numpy(dtype=np.float64) if len(df) else np.empty(0)
    t_known = t_all[np.isfinite(t_all)]
    if len(t_known) and t_known.min() > SECONDS_PER_WEEK:  # absolute GPS seconds (not times of week)
        utc = [gps_millis_to_utc(v * 1000.0) if math.isfinite(v) else None for v in df["t_s"]]
        df.insert(1, "utc", pd.to_datetime(utc, utc=True))
    return df


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def results_frame(results: Mapping[str, Mapping[str, Any]]) -> Any:
    """``{method: error_stats(...)}`` as a DataFrame: one row per method, one column per metric (nested
    groups flattened: ``cross.mean_abs_m``, ``success_cross.le_2m``, …)."""
    pd = _pandas()
    return pd.DataFrame.from_dict({label: _flat(r) for label, r in results.items()}, orient="index")


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def errors_geojson(errors: ErrorSet | Mapping[str, ErrorSet]) -> dict[str, Any]:
    """A FeatureCollection with, per method and compared epoch, a LineString from the truth to the estimate
    (``null`` geometry where the estimate had no position), properties ``method``, ``index``, ``t_s``,
    ``horizontal_m``, ``along_m``, ``cross_m``, ``fallback``."""
    feats: list[dict[str, Any]] = []
    for label, es in _per_label(errors).items():
        n = len(es.horizontal_m)
        lat, lon = _col(es, "lat_deg", n), _col(es, "lon_deg", n)
        tla, tlo = _col(es, "truth_lat_deg", n), _col(es, "truth_lon_deg", n)
        t = _col(es, "t_s", n)
        fb = es.fallback if es.fallback is not None else np.zeros(n, dtype=bool)
        for i in range(n):
            ok = all(math.isfinite(v) for v in (lat[i], lon[i], tla[i], tlo[i]))
            geom = ({"type": "LineString", "coordinates": [[float(tlo[i]), float(tla[i])], [float(lon[i]), float(lat[i])]]}
                    if ok else None)
            feats.append({"type": "Feature", "geometry": geom, "properties": {
                "method": label, "index": i, "t_s": _num(t[i]), "horizontal_m": _num(es.horizontal_m[i]),
                "along_m": _num(es.along_m[i]), "cross_m": _num(es.cross_m[i]), "fallback": bool(fb[i]),
            }})
    return {"type": "FeatureCollection", "features": feats}
