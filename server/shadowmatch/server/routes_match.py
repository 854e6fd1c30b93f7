"""Matching on the server: one epoch, or a batch (JSON or a raw NMEA body); epochs as observations or as
Android raw measurements (:mod:`shadowmatch.server.rawinput`).

Scoring runs in worker threads (``anyio.to_thread.run_sync`` with a capacity limiter of
``SHADOWMATCH_MATCH_THREADS``), never on the event loop. Tiles come from the archive's shared,
bounded LRU of decoded tiles, through the dataset (its remote tiles checked: :class:`~shadowmatch.server.datasets.Dataset`).
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import JSONResponse

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.export import nan_to_null
from shadowmatch.core.match import matching
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.matching import MatchConfig
from shadowmatch.core.obs.nmea import parse_nmea_lines
from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.core.wire import MATCH_BATCH_PATH, MATCH_PATH
from shadowmatch.server.datasets import Dataset
from shadowmatch.server.errors import (
    BadRequestError,
    FieldError,
    UnsupportedMediaTypeError,
)
from shadowmatch.server.inputs import read_model
from shadowmatch.server.openapi import responses
from shadowmatch.server.rawinput import nav_store, raw_to_epochs
from shadowmatch.server.schemas import (
    BatchRequest,
    BatchResponse,
    IsoDate,
    IsoDatetime,
    MatchRequest,
    nmea_example,
)
from shadowmatch.server.state import ServerState, get_state, guard

__all__ = ["build_config", "router"]

router = APIRouter(tags=["match"], dependencies=[Depends(guard)])



def _fix_json(fix: Fix) -> dict[str, Any]:
    out: dict[str, Any] = nan_to_null(fix.model_dump(mode="json"))
    return out


def build_config(st: ServerState, config: MatchConfig | None, field: str = "config") -> MatchConfig:
    """The request's ``MatchConfig`` (defaults when none), checked against this server's limits.

    ``max_tiles`` may not exceed the decoded-tile cache (``SHADOWMATCH_CACHE_TILES``): asked for
    explicitly above it, 422; left at its default, it is lowered to the cache size.
    """
    cfg = config if config is not None else MatchConfig()
    cache = st.settings.cache_tiles
    if cfg.search.max_tiles > cache:
        if "max_tiles" in cfg.search.model_fields_set:
            raise FieldError.one(
                f"{field}.search.max_tiles", f"must be ≤ {cache} on this server (its decoded-tile cache), got {cfg.search.max_tiles}"
            )
        cfg = cfg.updated(max_tiles=cache)
    return cfg


def _config_from_query(text: str | None) -> MatchConfig | None:
    if text is None:
        return None
    return read_model(MatchConfig, text, field="query.config", prefix=("query", "config"))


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


def _check_measurements(st: ServerState, raw: list[Any], prefix: str) -> None:
    cap = st.settings.max_satellites
    bad = [{"field": f"{prefix}[{i}].measurements" if prefix != "raw" else "raw.measurements",
            "message": f"at most {cap} measurements per epoch, got {len(r.measurements)}"}
           for i, r in enumerate(raw) if len(r.measurements) > cap]
    if bad:
        raise FieldError(bad[:20])


async def _epochs_from_raw(st: ServerState, request: Request, raw: list[Any], nav_text: str | None, field: str,
                           indices: list[int] | None = None) -> list[Epoch]:
    """Raw measurements → epochs in a worker thread (:func:`raw_to_epochs`)."""
    _check_measurements(st, raw, field)
    epochs: list[Epoch] = await anyio.to_thread.run_sync(
        partial(raw_to_epochs, raw, nav_store(request), nav_text, field=field, indices=indices,
                max_nav_bytes=st.settings.max_nav_request_bytes),
        limiter=st.match_limiter,
    )
    return epochs


def _is_json(request: Request) -> bool:
    ctype = _content_type(request)
    return ctype in ("application/json", "") or ctype.endswith("+json")


def _content_type(request: Request) -> str:
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


_INLINE_BYTES = 64 * 1024
"""Bodies up to this size are parsed on the event loop; larger ones (up to SHADOWMATCH_MAX_BODY_BYTES) in a
worker thread, so that parsing never stalls other requests."""


async def _read_json_body(request: Request, model: type[Any], st: ServerState) -> Any:
    """The request's JSON body as ``model``, through the one input door (:func:`read_model`)."""
    body = await request.body()
    if len(body) <= _INLINE_BYTES:
        return read_model(model, body)
    return await anyio.to_thread.run_sync(read_model, model, body, limiter=st.match_limiter)


def _json_body_doc(model: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The OpenAPI ``requestBody`` of a route that reads its body itself (schemas added in ``app.py``)."""
    content: dict[str, Any] = {"application/json": {"schema": {"$ref": f"#/components/schemas/{model}"}}}
    content.update(extra or {})
    return {"requestBody": {"required": True, "content": content}}


DatasetQuery = Annotated[str | None, Query(max_length=64, description="dataset id (or the body's 'dataset')")]


@router.post(MATCH_PATH, operation_id="match_epoch", response_model=Fix, responses=responses("match_epoch"),
             summary="Match one epoch: observations in, a fix with uncertainty and quality out",
             openapi_extra=_json_body_doc("MatchRequest"))
async def match_epoch(
    request: Request, dataset: DatasetQuery = None, st: ServerState = Depends(get_state)
) -> JSONResponse:
    if not _is_json(request):
        raise UnsupportedMediaTypeError(
            f"Content-Type {_content_type(request)!r} is not read here; send application/json (a MatchRequest)")
    req: MatchRequest = await _read_json_body(request, MatchRequest, st)
    ds = _pick_dataset(st, dataset, req.dataset)
    config = build_config(st, req.config)
    if req.raw is not None:
        (epoch,) = await _epochs_from_raw(st, request, [req.raw], req.nav_rinex, "raw")
    else:
        assert req.epoch is not None  # MatchRequest holds exactly one of them
        epoch = req.epoch
    _check_satellites(st, [epoch], "epoch")
    t0 = time.perf_counter()
    fix: Fix = await anyio.to_thread.run_sync(
        partial(matching.match_epoch, epoch, ds, config), limiter=st.match_limiter
    )
    st.metrics.match_latency.labels("single").observe(time.perf_counter() - t0)
    st.metrics.match_epochs.labels("ok" if fix.ok else "no_fix").inc()
    return JSONResponse(_fix_json(fix))


_BATCH_BODY = _json_body_doc("BatchRequest", {"text/plain": {"schema": {"type": "string"}, "example": nmea_example()}})
_BATCH_BODY["requestBody"]["description"] = (
    "a BatchRequest as JSON, or a raw NMEA 0183 log as text/plain (options then as query parameters)")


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
    ctype = _content_type(request)
    stats: ReadStats | None = None
    config_over: MatchConfig | None = None
    body_dataset: str | None = None
    raw: list[Any] | None = None
    nav_text: str | None = None
    if _is_json(request):
        breq: BatchRequest = await _read_json_body(request, BatchRequest, st)
        epochs = breq.epochs or []
        raw, nav_text = breq.raw_epochs, breq.nav_rinex
        config_over = breq.config
        body_dataset = breq.dataset
        start = breq.start_utc or start_utc
        end = breq.end_utc or end_utc
    elif ctype == "text/plain":
        body = await request.body()
        stats = ReadStats()
        epochs = await anyio.to_thread.run_sync(
            partial(parse_nmea_lines, body.splitlines(), source="nmea:request", date=date_utc, stats=stats),
            limiter=st.match_limiter,
        )
        if not epochs:
            raise ObservationError(f"the NMEA body holds no epochs ({stats.summary()})")
        start, end = start_utc, end_utc
        config_over = _config_from_query(config_q)
    else:
        raise UnsupportedMediaTypeError(
            f"Content-Type {ctype!r} is not read here; send application/json (a BatchRequest) or text/plain (NMEA)"
        )
    ds = _pick_dataset(st, dataset, body_dataset)
    if start is not None and end is not None and start > end:
        raise FieldError.one("start_utc", f"must not be after end_utc ({start.isoformat()} > {end.isoformat()})")
    cap = st.settings.max_batch_epochs
    if raw is not None:
        keep = [i for i, r in enumerate(raw) if (start is None or r.clock.utc() >= start)
                and (end is None or r.clock.utc() <= end)]
        if len(keep) > cap:
            raise FieldError.one("raw_epochs", f"at most {cap} epochs per batch, got {len(keep)}")
        epochs = await _epochs_from_raw(st, request, [raw[i] for i in keep], nav_text, "raw_epochs",
                                        keep) if keep else []
    elif start is not None or end is not None:
        epochs = [e for e in epochs if (start is None or e.utc >= start) and (end is None or e.utc <= end)]
    if len(epochs) > cap:
        raise FieldError.one("epochs", f"at most {cap} epochs per batch, got {len(epochs)}")
    _check_satellites(st, epochs, "epochs")
    config = build_config(st, config_over)
    t0 = time.perf_counter()
    fixes: list[Fix] = await anyio.to_thread.run_sync(
        partial(matching.match_epochs, epochs, ds, config), limiter=st.match_limiter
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
