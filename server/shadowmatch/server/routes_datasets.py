"""Dataset routes: list, TileJSON, one tile, and the manifest of a bounding box."""

from __future__ import annotations

from typing import Annotated

import anyio
from fastapi import APIRouter, Depends, Header, Path, Query, Request, Response

from shadowmatch.core.bbox import parse_bbox as core_parse_bbox
from shadowmatch.core.errors import GeodesyError, InputError
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.core.wire import (
    DATASET_PATH,
    DATASETS_PATH,
    IF_NONE_MATCH_HEADER,
    MANIFEST_PATH,
    TILE_MEDIA_TYPE,
    TILE_PATH,
)
from shadowmatch.server.conventions import (
    MAX_IF_NONE_MATCH_CHARS,
    cached_json,
    if_none_match_of,
)
from shadowmatch.server.datasets import Dataset
from shadowmatch.server.errors import BadRequestError, FieldError
from shadowmatch.server.openapi import responses
from shadowmatch.server.schemas import DatasetList, DatasetSummary, Manifest, ManifestTile, TileJSON
from shadowmatch.server.state import ServerState, get_state, guard
from shadowmatch.server.tileanswer import MAX_ZOOM, TileAnswers

__all__ = [
    "base_url",
    "parse_bbox",
    "router",
    "tilejson",
]

router = APIRouter(tags=["datasets"], dependencies=[Depends(guard)])

DatasetId = Annotated[str, Path(max_length=64, description="dataset id (see GET /v1/datasets)")]


def base_url(request: Request, st: ServerState) -> str:
    """The base for links: ``SHADOWMATCH_PUBLIC_URL`` if set, else the request's own base URL."""
    return st.settings.public_url or str(request.base_url).rstrip("/")


def _tile_url(base: str, ds: Dataset, z: int | str, x: int | str, y: int | str) -> str:
    q = f"?v={ds.build_id}" if ds.build_id else ""
    return f"{base}{TILE_PATH.format(dataset=ds.id, z=z, x=x, y=y)}{q}"


def _summary(base: str, ds: Dataset) -> DatasetSummary:
    m = ds.metadata
    return DatasetSummary(
        id=ds.id, name=str(m.get("name", ds.id)), build_id=ds.build_id, n_tiles=len(ds.reader),
        bounds=[float(v) for v in m["bounds"]], zoom=int(m["zoom"]), tilejson_url=f"{base}{DATASET_PATH.format(dataset=ds.id)}",
    )


@router.get(DATASETS_PATH, operation_id="list_datasets", response_model=DatasetList,
            summary="The datasets (archives) this server serves", responses=responses("list_datasets"))
async def list_datasets(request: Request, st: ServerState = Depends(get_state)) -> Response:
    base = base_url(request, st)
    body = DatasetList(datasets=[_summary(base, ds) for ds in st.datasets])
    return cached_json(request, body.model_dump(mode="json"), max_age_s=st.settings.metadata_max_age_s)


@router.get(DATASET_PATH, operation_id="get_tilejson", response_model=TileJSON,
            summary="TileJSON 3.0.0 of one dataset, with shadowmatch's keys", responses=responses("get_tilejson"))
async def get_tilejson(dataset: DatasetId, request: Request, st: ServerState = Depends(get_state)) -> Response:
    body = tilejson(st.datasets.get(dataset), base_url(request, st))
    # TileJSON's attribution is a string when present: leave it out rather than send null
    out = body.model_dump(mode="json", exclude={"attribution"} if body.attribution is None else None)
    return cached_json(request, out, max_age_s=st.settings.metadata_max_age_s)


def tilejson(ds: Dataset, base: str) -> TileJSON:
    """The TileJSON 3.0.0 of a dataset, its links under ``base``."""
    m = ds.metadata
    bounds = [float(v) for v in m["bounds"]]
    zoom = int(m["zoom"])
    return TileJSON(
        name=str(m.get("name", ds.id)),
        attribution=str(m["attribution"]) if m.get("attribution") not in (None, "") else None,  # "" is none too
        tiles=[_tile_url(base, ds, "{z}", "{x}", "{y}")],
        minzoom=zoom,
        maxzoom=zoom,
        bounds=bounds,
        center=[(bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2, zoom],
        id=ds.id,
        n_tiles=len(ds.reader),
        tile_media_type=TILE_MEDIA_TYPE,
        points_per_side=int(m["points_per_side"]),
        grid_spacing_m=float(m["grid_spacing_m"]),
        n_az=int(m["n_az"]),
        quantisation=m["quantisation"],
        format_version=int(m["format_version"]),
        build_id=ds.build_id,
        build_time=str(m["build_time"]) if m.get("build_time") is not None else None,
        height_datum=str(m["height_datum"]) if m.get("height_datum") is not None else None,
        height_offset_m=float(m["height_offset_m"]) if isinstance(m.get("height_offset_m"), int | float) else None,
        model_crs=str(m["model_crs"]) if m.get("model_crs") is not None else None,
        manifest_url=f"{base}{MANIFEST_PATH.format(dataset=ds.id)}",
    )


@router.get(TILE_PATH, operation_id="get_tile", response_class=Response,
            summary="One tile's payload, as stored in the archive", responses=responses("get_tile"))
async def get_tile(
    dataset: DatasetId,
    z: Annotated[int, Path(ge=0, le=MAX_ZOOM, description="zoom")],
    x: Annotated[int, Path(ge=0, le=(1 << MAX_ZOOM) - 1, description="column from the west, < 2**z")],
    y: Annotated[int, Path(ge=0, le=(1 << MAX_ZOOM) - 1, description="row from the north, < 2**z")],
    request: Request,
    st: ServerState = Depends(get_state),
    if_none_match: Annotated[str | None, Header(max_length=MAX_IF_NONE_MATCH_CHARS)] = None,
) -> Response:
    # every field line (the parameter above holds the first, and documents the header)
    if_none_match = if_none_match_of(request.headers.getlist(IF_NONE_MATCH_HEADER))
    ds = st.datasets.get(dataset)
    tile = TileId.checked(z, x, y)
    tiles: TileAnswers = request.app.state.tiles
    payload = await ds.payload_async(tile)
    if payload is None:
        raise tiles.not_found(ds, tile)
    status, headers, body = tiles.answer(ds, tile, payload, if_none_match)  # the fast path sends the same
    response = Response(content=body, status_code=status)
    response.raw_headers = headers
    return response


def parse_bbox(text: str) -> tuple[float, float, float, float]:
    """``?bbox=`` by the core's one parser (:func:`shadowmatch.core.bbox.parse_bbox`); a 422 naming ``query.bbox``."""
    try:
        return core_parse_bbox(text)
    except InputError as exc:
        raise FieldError.one("query.bbox", str(exc).removeprefix("bbox ")) from None


@router.get(MANIFEST_PATH, operation_id="get_tile_manifest", response_model=Manifest,
            summary="The tiles of a bounding box: ids, sizes, ETags, total bytes",
            responses=responses("get_tile_manifest"))
async def get_tile_manifest(
    dataset: DatasetId,
    request: Request,
    bbox: Annotated[str, Query(max_length=200, description="min_lon,min_lat,max_lon,max_lat [deg]",
                               examples=["114.171,22.297,114.172,22.298"])],
    st: ServerState = Depends(get_state),
) -> Response:
    ds = st.datasets.get(dataset)
    box = parse_bbox(bbox)
    cap = st.settings.max_manifest_tiles
    try:
        covered = ds.reader.scheme.tiles_for_bbox(*box, max_tiles=cap)
    except GeodesyError as exc:
        raise FieldError.one("query.bbox", str(exc)) from None
    except InputError as exc:
        raise BadRequestError(f"{exc}; ask for a smaller bbox (SHADOWMATCH_MAX_MANIFEST_TILES = {cap})") from None
    base = base_url(request, st)

    def infos() -> list[tuple[TileId, tuple[int, str]]]:
        out = []
        for t in covered:
            info = ds.info(t) if t in ds.reader else None
            if info is not None:
                out.append((t, info))
        return out

    # an ETag not yet known is a payload read: from a remote archive, off the event loop
    listed = infos() if ds.is_local else await anyio.to_thread.run_sync(infos)
    tiles: list[ManifestTile] = []
    total = 0
    for t, (size, etag) in listed:
        tiles.append(ManifestTile(z=t.z, x=t.x, y=t.y, size_bytes=size, etag=etag, url=_tile_url(base, ds, *t)))
        total += size
    body = Manifest(
        dataset=ds.id, build_id=ds.build_id, bbox=list(box), zoom=ds.reader.scheme.zoom, n_covered=len(covered),
        n_tiles=len(tiles), total_bytes=total, tiles=tiles,
    )
    return cached_json(request, body.model_dump(mode="json"), max_age_s=st.settings.metadata_max_age_s)
