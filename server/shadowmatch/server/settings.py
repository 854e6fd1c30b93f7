"""Server settings: pydantic-settings with the ``SHADOWMATCH_`` environment prefix, in two parts.

- :class:`AppSettings`: what the app is (``create_app(settings)``): archives, keys, limits, caches, CORS, …
- :class:`LaunchSettings`: how ``shadowmatch serve`` runs it: bind address, port, worker processes, the ASGI
  server, the log format.
- :class:`Settings`: both (what ``shadowmatch serve`` reads); a :class:`Settings` is an :class:`AppSettings`,
  and :meth:`Settings.app` / :meth:`Settings.launch` give each part alone.

List settings (archives, API keys, CORS origins) accept a JSON list or a comma-separated string::

    SHADOWMATCH_ARCHIVES='hk=/data/hk.pmtiles,/data/london.pmtiles'
    SHADOWMATCH_API_KEYS='["k1", "k2"]'

Every setting is documented in ``docs/api.md`` §Settings.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from shadowmatch.core.errors import InputError
from shadowmatch.core.wire import DATASET_ID_PATTERN
from shadowmatch.server.redact import scrub

__all__ = ["DATASET_ID_RE", "AppSettings", "ArchiveSpec", "LaunchSettings", "Settings", "parse_archive_spec"]

DATASET_ID_RE = re.compile(DATASET_ID_PATTERN)
"""Valid dataset ids: 1 to 64 characters, letters, digits, ``_ . -``, not starting with a dot or dash."""


def _split_list(v: Any) -> Any:
    if isinstance(v, str):
        s = v.strip()
        if not s:
            return []
        if s.startswith("["):
            try:
                return json.loads(s)
            except json.JSONDecodeError as exc:
                raise ValueError(f"not a valid JSON list: {exc}") from None
        return [p.strip() for p in s.split(",") if p.strip()]
    return v


_URL_RE = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


class ArchiveSpec(tuple[str, Path | str]):
    """(dataset id, archive location): a local :class:`Path`, or a URL string (``https://…``, ``s3://…``)."""

    __slots__ = ()

    @property
    def id(self) -> str:
        return self[0]

    @property
    def is_url(self) -> bool:
        return isinstance(self[1], str)

    @property
    def location(self) -> str:
        """The path or URL, as text."""
        return str(self[1])

    @property
    def path(self) -> Path:
        """The local path (:class:`InputError` for an archive given by URL)."""
        if isinstance(self[1], str):
            raise InputError(f"archive {self[1]} is a URL, not a local path")
        return self[1]


def _url_stem(url: str) -> str:
    name = url.split("?", 1)[0].split("#", 1)[0].rstrip("/").rsplit("/", 1)[-1]
    return name.rsplit(".", 1)[0] if "." in name else name


def parse_archive_spec(spec: str) -> ArchiveSpec:
    """``'path'`` (id = the file stem) or ``'id=path'`` → :class:`ArchiveSpec`.

    Raises :class:`InputError` for an id outside :data:`DATASET_ID_RE`.
    """
    text = spec.strip()
    shown = scrub(spec)  # what messages show: URLs without their credentials and query strings
    if _URL_RE.match(text):  # a URL alone: the id is the stem of its last path segment
        ident = _url_stem(text)
        if not DATASET_ID_RE.match(ident):
            raise InputError(f"archive {shown!r}: dataset id {ident[:64]!r} (the URL's file stem) is not valid; name "
                             "it as id=URL with an id of 1-64 of A-Z a-z 0-9 _ . -")
        return ArchiveSpec((ident, text))
    ident, sep, rest = text.partition("=")
    if sep and DATASET_ID_RE.match(ident) and _URL_RE.match(rest):
        return ArchiveSpec((ident, rest))
    if sep and DATASET_ID_RE.match(ident) and rest:
        path = Path(rest)
    elif sep and not ("/" in ident or "\\" in ident):
        raise InputError(
            f"archive {shown!r}: dataset id {ident[:64]!r} is not valid (1-64 of A-Z a-z 0-9 _ . -, "
            "starting with a letter or digit)"
        )
    else:
        path = Path(text)
        ident = path.stem
    if not DATASET_ID_RE.match(ident):
        raise InputError(
            f"archive {shown!r}: dataset id {ident[:64]!r} (the file stem) is not valid; name it as id=path with an "
            "id of 1-64 of A-Z a-z 0-9 _ . -"
        )
    return ArchiveSpec((ident, path))


_CONFIG = SettingsConfigDict(env_prefix="SHADOWMATCH_", extra="ignore", validate_default=True)


class LaunchSettings(BaseSettings):
    """How ``shadowmatch serve`` runs the app (env prefix ``SHADOWMATCH_``); the app itself never reads these."""

    model_config = _CONFIG

    log_format: Literal["json", "text"] = "json"
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    workers: int = Field(default=1, ge=1, le=64)
    server: Literal["uvicorn", "granian"] = Field(default="uvicorn", description="ASGI server for shadowmatch serve")


class AppSettings(BaseSettings):
    """What the app is configured with (env prefix ``SHADOWMATCH_``): everything ``create_app`` reads."""

    model_config = _CONFIG

    archives: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="archives to serve: 'path' (id = file stem) or 'id=path'"
    )
    api_keys: Annotated[list[SecretStr], NoDecode] = Field(
        default_factory=list, description="accepted X-API-Key values; empty: no authentication"
    )
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    cors_public_reads: bool = Field(default=True, description=(
        "without cors_origins: GET and HEAD readable from any origin (Access-Control-Allow-Origin: *)"))
    max_manifest_tiles: int = Field(default=4096, ge=1, le=1_000_000)
    max_satellites: int = Field(default=200, ge=1, le=10_000)
    max_batch_epochs: int = Field(default=3600, ge=1, le=1_000_000)
    max_body_bytes: int = Field(default=4 * 1024 * 1024, ge=1024)
    rate_limit_per_s: float = Field(default=0.0, ge=0.0, description="per key; 0 = no rate limit")
    rate_limit_burst: int = Field(default=20, ge=1)
    rate_limit_storage: str | None = Field(
        default=None,
        description="a limits storage URI shared by the replicas (redis://host:6379, memcached://host:11211, "
        "memory://); none: token buckets in each process",
    )
    cache_tiles: int = Field(default=64, ge=1, le=100_000, description="decoded tiles kept per archive")
    cache_mb: float = Field(default=128.0, gt=0.0, le=1_000_000.0, allow_inf_nan=False, description=(
        "what the decoded tiles of one archive may hold [MiB] (each counted at its expanded size); the least "
        "recently used beyond it are dropped and decoded again from their payload when needed"))
    remote_cache_mb: float = Field(default=32.0, ge=0.0, le=1_000_000.0, allow_inf_nan=False,
                                   description="block cache per archive opened by URL [MiB]")
    remote_block_kib: int = Field(default=64, ge=1, le=65536, description="block size of that cache [KiB]")
    remote_timeout_s: float = Field(default=10.0, gt=0.0, le=600.0, allow_inf_nan=False,
                                    description="timeout of one read from an archive opened by URL [s]")
    match_threads: int = Field(default=4, ge=1, le=256, description="matching threads running at once")
    tile_max_age_s: int = Field(default=86400, ge=0)
    metadata_max_age_s: int = Field(default=60, ge=0, description="Cache-Control max-age of TileJSON, manifests "
                                    "and the dataset list (revalidated with their ETags)")
    read_timeout_s: float = Field(default=10.0, gt=0.0, le=3600.0, allow_inf_nan=False, description=(
        "a request's headers must arrive within this time, and each part of its body within it after the last"))
    tile_fast_path: bool = Field(default=True, description="serve successful tile GETs without FastAPI routing")
    verify: Literal["startup", "lazy", "off"] = "startup"
    public_url: str | None = Field(default=None, description="base URL for TileJSON/manifest links, e.g. a CDN")
    access_log: bool = True
    nav: Annotated[list[str], NoDecode] = Field(default_factory=list, description=(
        "RINEX navigation files and directories (watched for new files) for raw measurements"))
    nav_rescan_s: float = Field(default=60.0, ge=0.0, le=86400.0, allow_inf_nan=False,
                                description="how often the navigation directories are looked at again [s]")
    nav_max_files: int = Field(default=64, ge=1, le=10_000, description="newest files kept from those directories")
    max_nav_request_bytes: int = Field(default=2 * 1024 * 1024, ge=0, description=(
        "largest nav_rinex a request may carry [bytes] (0: requests may not carry navigation data)"))
    static_dir: Path | None = Field(
        default=None, description="built viewer and /docs assets (js/viewer/build.mjs); default: the package's static/"
    )
    reload_interval_s: float = Field(default=2.0, ge=0.0, le=86400.0, allow_inf_nan=False, description=(
        "how often the archives' files and folders are looked at for replaced, added or removed archives [s]; "
        "0: only on SIGHUP"))
    basemap: str | None = Field(default=None, description=(
        "the viewer's basemap: a MapLibre style URL (*.json), a raster tile URL template ({z}/{x}/{y}) or a "
        "raster PMTiles archive (pmtiles://URL or *.pmtiles); none by default (nothing is loaded from a CDN)"))
    basemap_attribution: str | None = Field(default=None, description="attribution shown with the basemap")

    @field_validator("archives", "api_keys", "cors_origins", "nav", mode="before")
    @classmethod
    def _lists(cls, v: Any) -> Any:
        return _split_list(v)

    @field_validator("archives")
    @classmethod
    def _check_archives(cls, v: list[str]) -> list[str]:
        seen: dict[str, str] = {}
        for spec in v:
            try:
                a = parse_archive_spec(spec)
            except InputError as exc:
                raise ValueError(str(exc)) from None
            if a.id in seen:
                raise ValueError(f"dataset id {a.id!r} is used by both {scrub(seen[a.id])!r} and {scrub(spec)!r}; use "
                                 "id=path")
            seen[a.id] = spec
        return v

    @field_validator("rate_limit_storage")
    @classmethod
    def _storage_uri(cls, v: str | None) -> str | None:
        if v is None or not v.strip():
            return None
        if "://" not in v:
            raise ValueError(f"must be a storage URI such as redis://127.0.0.1:6379 or memcached://127.0.0.1:11211, "
                             f"got {v[:60]!r}")
        return v.strip()

    @field_validator("public_url")
    @classmethod
    def _strip_url(cls, v: str | None) -> str | None:
        return v.rstrip("/") if v else None

    def archive_specs(self) -> list[ArchiveSpec]:
        """The archives as (id, path) pairs, in the order given."""
        return [parse_archive_spec(s) for s in self.archives]

    def key_bytes(self) -> list[bytes]:
        """The API keys as UTF-8 bytes (for constant-time comparison)."""
        return [k.get_secret_value().encode() for k in self.api_keys]


class Settings(AppSettings, LaunchSettings):
    """Everything the server can be configured with: the app's settings and the launch settings."""

    model_config = _CONFIG

    def app(self) -> AppSettings:
        """The app's part (what ``create_app`` takes), as validated here."""
        return AppSettings.model_construct(**{k: getattr(self, k) for k in AppSettings.model_fields})

    def launch(self) -> LaunchSettings:
        """The launch part."""
        return LaunchSettings.model_construct(**{k: getattr(self, k) for k in LaunchSettings.model_fields})
