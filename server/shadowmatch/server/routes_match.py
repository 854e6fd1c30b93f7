"""Matching on the server: one epoch, or a batch (JSON or a raw NMEA body).

Scoring runs in worker threads (``anyio.to_thread.run_sync`` with a capacity limiter of
``SHADOWMATCH_MATCH_THREADS``), never on the event loop. Tiles come from the archive's shared,
bounded LRU of decoded tiles.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from datetime import UTC, datetime
from functools import partial
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from shadowmatch.core import matching
from shadowmatch.core.errors import ObservationError
from shadowmatch.core.fix import Fix
from shadowmatch.core.matching import MatchConfig
from shadowmatch.core.nmea import parse_nmea_lines
from shadowmatch.core.observations import Epoch, ReadStats
from shadowmatch.core.wire import MATCH_BATCH_PATH, MATCH_PATH
from shadowmatch.server.datasets import Dataset
from shadowmatch.server.errors import (
    BadRequestError,
    FieldError,
    UnsupportedMediaTypeError,
    field_errors_from_pydantic,
)
from shadowmatch.server.openapi import responses
from shadowmatch.server.schemas import BatchRequest, BatchResponse, IsoDate, IsoDatetime, MatchRequest
from shadowmatch.server.state import ServerState, get_state, guard

__all__ = ["build_config", "router", "sanitise"]

router = APIRouter(tags=["match"], dependencies=[Depends(guard)])



def sanitise(v: Any) -> Any:
    """JSON-safe copy: non-finite floats become None (JSON has no NaN/Infinity)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: sanitise(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [sanitise(x) for x in v]
    return v


def _fix_json(fix: Fix) -> dict[str, Any]:
    out: dict[str, Any] = sanitise(fix.model_dump(mode="json"))
    return out


def build_config(st: ServerState, config: MatchConfig | None, field: str = "config") -> MatchConfig:
    """The request's ``MatchConfig`` (defaults when none), checked against this server's limits.

    ``max_tiles`` may not exceed the decoded-tile cache (``SHADOWMATCH_CACHE_TILES``): asked for
    explicitly above it, 422; left at its default, it is lowered to the cache size.
    """
    cfg = config if config is not None else MatchConfig()
    cache = st.settings.cache_tiles
    if cfg.max_tiles > cache:
        if "max_tiles" in cfg.model_fields_set:
            raise FieldError.one(
                f"{field}.max_tiles", f"must be ≤ {cache} on this server (its decoded-tile cache), got {cfg.max_tiles}"
            )
        cfg = cfg.model_copy(update={"max_tiles": cache})
    return cfg


def _config_from_query(text: str | None) -> MatchConfig | None:
    if text is None:
        return None
    try:
        return MatchConfig.model_validate_json(text)
    except ValidationError as exc:
        errs = exc.errors()
        if errs and errs[0].get("type") == "json_invalid":
            raise FieldError.one("query.config", "must be a JSON object of MatchConfig fields") from None
        raise FieldError(field_errors_from_pydantic(errs, prefix=("query", "config"))) from None


def _pick_dataset(st: ServerState, query: str | None, body: str | None) -> Dataset:
    a = st.datasets.get(query) if query is not None else None  # unknown ids: 404 first
    b = st.datasets.get(body) if body is not None else None
    if a is not None and b is not None and a is not b:
        raise BadRequestError(f"dataset given twice and different: ?dataset={query!r}, body {body!r}")
    return a or b or st.datasets.resolve(None)


def _check_satellites(st: ServerState, epochs: list[Epoch], prefix: str) -> None:
    cap = st.settings.max_satellites
    bad = [
        {"field": f"{prefix}[{i}].satellites" if prefix != "epoch" else "epoch.satellites",
         "message": f"at most {cap} satellites per epoch, got {len(e.satellites)}"}
        for i, e in enumerate(epochs) if len(e.satellites) > cap
    ]
    if bad:
        raise FieldError(bad[:20])


def _utc(d: datetime | None) -> datetime | None:
    if d is None:
        return None
    return d.replace(tzinfo=UTC) if d.tzinfo is None else d.astimezone(UTC)


def _parse_batch_json(body: bytes) -> BatchRequest:
    try:
        raw = json.loads(body)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FieldError.one("body", f"is not valid JSON: {exc}") from None
    try:
        return BatchRequest.model_validate(raw)
    except ValidationError as exc:
        raise FieldError(field_errors_from_pydantic(exc.errors())) from None


DatasetQuery = Annotated[str | None, Query(max_length=64, description="dataset id (or the body's 'dataset')")]


@router.post(MATCH_PATH, operation_id="match_epoch", response_model=Fix, responses=responses("match_epoch"),
             summary="Match one epoch: observations in, a fix with uncertainty and quality out")
async def match_epoch(
    req: MatchRequest, dataset: DatasetQuery = None, st: ServerState = Depends(get_state)
) -> JSONResponse:
    ds = _pick_dataset(st, dataset, req.dataset)
    _check_satellites(st, [req.epoch], "epoch")
    config = build_config(st, req.config)
    t0 = time.perf_counter()
    fix: Fix = await anyio.to_thread.run_sync(
        partial(matching.match_epoch, req.epoch, ds.reader, config), limiter=st.match_limiter
    )
    st.metrics.match_latency.labels("single").observe(time.perf_counter() - t0)
    st.metrics.match_epochs.labels("ok" if fix.ok else "no_fix").inc()
    return JSONResponse(_fix_json(fix))


_BATCH_BODY = {
    "requestBody": {
        "required": True,
        "description": "a BatchRequest as JSON, or a raw NMEA 0183 log as text/plain (options then as query parameters)",
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/BatchRequest"}},
            "text/plain": {"schema": {"type": "string"}, "example": "$GPGGA,023000.00,2217.85,N,11410.32,E,1,08,0.9,5.0,M,2.0,M,,*47\n"},
        },
    }
}


@router.post(MATCH_BATCH_PATH, operation_id="match_batch", response_model=BatchResponse,
             responses=responses("match_batch"),
             summary="Match many epochs (JSON, or a raw NMEA body), optionally in a time window",
             openapi_extra=_BATCH_BODY)
async def match_batch(
    request: Request,
    dataset: DatasetQuery = None,
    start_utc: Annotated[IsoDatetime | None, Query(description="keep epochs at or after this instant (NMEA body)")] = None,
    end_utc: Annotated[IsoDatetime | None, Query(description="keep epochs at or before this instant (NMEA body)")] = None,
    date_utc: Annotated[IsoDate | None, Query(alias="date", description="UTC date for NMEA logs without RMC/ZDA")] = None,
    config_q: Annotated[str | None, Query(alias="config", max_length=4096,
                                          description="NMEA body: MatchConfig fields as a JSON object")] = None,
    st: ServerState = Depends(get_state),
) -> JSONResponse:
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    body = await request.body()
    stats: ReadStats | None = None
    config_over: MatchConfig | None = None
    body_dataset: str | None = None
    if ctype in ("application/json", "") or ctype.endswith("+json"):
        # a batch body is up to SHADOWMATCH_MAX_BODY_BYTES: parse it off the event loop too
        breq = await anyio.to_thread.run_sync(_parse_batch_json, body, limiter=st.match_limiter)
        epochs = breq.epochs
        config_over = breq.config
        body_dataset = breq.dataset
        start = _utc(breq.start_utc or start_utc)
        end = _utc(breq.end_utc or end_utc)
    elif ctype == "text/plain":
        stats = ReadStats()
        epochs = await anyio.to_thread.run_sync(
            partial(parse_nmea_lines, body.splitlines(), source="nmea:request", date=date_utc, stats=stats),
            limiter=st.match_limiter,
        )
        if not epochs:
            raise ObservationError(f"the NMEA body holds no epochs ({stats.summary()})")
        start, end = _utc(start_utc), _utc(end_utc)
        config_over = _config_from_query(config_q)
    else:
        raise UnsupportedMediaTypeError(
            f"Content-Type {ctype!r} is not read here; send application/json (a BatchRequest) or text/plain (NMEA)"
        )
    ds = _pick_dataset(st, dataset, body_dataset)
    if start is not None and end is not None and start > end:
        raise FieldError.one("start_utc", f"must not be after end_utc ({start.isoformat()} > {end.isoformat()})")
    if start is not None or end is not None:
        epochs = [e for e in epochs if (start is None or e.utc >= start) and (end is None or e.utc <= end)]
    cap = st.settings.max_batch_epochs
    if len(epochs) > cap:
        raise FieldError.one("epochs", f"at most {cap} epochs per batch, got {len(epochs)}")
    _check_satellites(st, epochs, "epochs")
    config = build_config(st, config_over)
    t0 = time.perf_counter()
    fixes: list[Fix] = await anyio.to_thread.run_sync(
        partial(matching.match_epochs, epochs, ds.reader, config), limiter=st.match_limiter
    ) if epochs else []
    st.metrics.match_latency.labels("batch").observe(time.perf_counter() - t0)
    n_ok = sum(1 for f in fixes if f.ok)
    if n_ok:
        st.metrics.match_epochs.labels("ok").inc(n_ok)
    if len(fixes) - n_ok:
        st.metrics.match_epochs.labels("no_fix").inc(len(fixes) - n_ok)
    out = {
        "dataset": ds.id,
        "n_epochs": len(fixes),
        "n_ok": n_ok,
        "fixes": [_fix_json(f) for f in fixes],
        "nmea_stats": None if stats is None else dataclasses.asdict(stats),
    }
    return JSONResponse(out)
