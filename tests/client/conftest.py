"""Fixtures for the client SDK tests: a small street-canyon archive, the server app over it (in
process through ``httpx.ASGITransport``, and as a real uvicorn subprocess on 127.0.0.1), and simulated
epochs whose satellite visibility comes from the archive itself."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING

import httpx
import numpy as np
import pytest

from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.core.match.candidates import bbox_about
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
from shadowmatch.core.tiles.archive import ArchiveReader

if TYPE_CHECKING:
    from shadowmatch.server.launch import ServerProcess

REPO = Path(__file__).resolve().parents[2]
ORIGIN_LAT_DEG = 22.3
ORIGIN_LON_DEG = 114.17
DATASET = "toy"
API_KEY = "test-key-123"


@dataclass(frozen=True)
class Toy:
    """The test archive: its path, origin and a bbox inside it [deg]."""

    path: Path
    lat_deg: float
    lon_deg: float
    bbox: tuple[float, float, float, float]
    n_tiles: int


@pytest.fixture(scope="session")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Toy:
    """A 120 m × 120 m street canyon (32×32-point tiles at 1 m), built with the core's reference kernel."""
    from tests.support.toyworld import build_box_archive, street_canyon

    boxes, _street = street_canyon(width_m=20.0, length_m=120.0)
    path = build_box_archive(tmp_path_factory.mktemp("archive") / "toy.pmtiles", ORIGIN_LAT_DEG, ORIGIN_LON_DEG,
                             boxes, extent_m=60.0, points_per_side=32)
    with ArchiveReader(path) as r:
        n = len(r)
    return Toy(path, ORIGIN_LAT_DEG, ORIGIN_LON_DEG, bbox_about(ORIGIN_LAT_DEG, ORIGIN_LON_DEG, 55.0), n)


def make_settings(toy: Toy, **kw: object) -> object:
    from shadowmatch.server.settings import Settings

    return Settings(archives=[f"{DATASET}={toy.path}"], access_log=False, **kw)


@pytest.fixture
def app_factory(toy: Toy) -> Callable[..., object]:
    """``app_factory(**settings)`` → a FastAPI app serving the toy archive."""
    from shadowmatch.server.app import create_app

    def make(**kw: object) -> object:
        return create_app(make_settings(toy, **kw))  # type: ignore[arg-type]

    return make


@pytest.fixture
def asgi_transport(app_factory: Callable[..., object]) -> httpx.ASGITransport:
    return httpx.ASGITransport(app_factory())  # type: ignore[arg-type]


def start_server(toy: Toy, env_extra: dict[str, str] | None = None, timeout_s: float = 60.0) -> ServerProcess:
    """A real server process (``shadowmatch serve``) on 127.0.0.1 and a free port, serving the toy archive."""
    from shadowmatch.server.launch import start_server as start_live

    env = dict(os.environ)
    env.update({
        "SHADOWMATCH_ACCESS_LOG": "false",
        "SHADOWMATCH_LOG_FORMAT": "text",
        "PYTHONPATH": os.pathsep.join(str(REPO / p) for p in ("client", "server", "worker")),
    })
    env.update(env_extra or {})
    return start_live({DATASET: toy.path}, env=env, ready_path="/healthz", timeout_s=timeout_s)


@pytest.fixture(scope="session")
def live_server(toy: Toy) -> Iterator[ServerProcess]:
    """uvicorn on 127.0.0.1 (no API keys)."""
    with start_server(toy) as s:
        yield s


@pytest.fixture(scope="session")
def live_server_auth(toy: Toy) -> Iterator[ServerProcess]:
    """uvicorn on 127.0.0.1 with ``API_KEY`` required."""
    with start_server(toy, {"SHADOWMATCH_API_KEYS": API_KEY}) as s:
        yield s


# --- simulated epochs --------------------------------------------------------------------------------

def sky(n: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` satellites spread over the sky: azimuth [0, 360) and elevation [8, 85] [deg]."""
    rng = np.random.default_rng(seed)
    az = (np.arange(n) * 137.50776 + rng.uniform(0, 360)) % 360.0
    el = 8.0 + 77.0 * np.sqrt(rng.uniform(0, 1, n))
    return az, el


def simulate_epoch(
    archive: Path, east_m: float, north_m: float, *, init_offset_en_m: tuple[float, float] = (6.0, 0.0),
    n_sat: int = 30, seed: int = 0, t_s: float = 0.0,
) -> Epoch:
    """An epoch at (east, north) [m] from the toy origin: satellites above the point's boundary are
    tracked at 45 dB-Hz, blocked ones are tracked at 27 dB-Hz (NLOS) half the time; the initial fix is
    the truth moved by ``init_offset_en_m``."""
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, ORIGIN_LAT_DEG, ORIGIN_LON_DEG, 0.0)
    rng = np.random.default_rng(seed + 1)
    with ArchiveReader(archive) as r:
        tile, idx = r.scheme.nearest_point(float(lon), float(lat))
        d = r.get_decoded(tile)
        assert d is not None, "truth point outside the toy archive"
        row = int(np.flatnonzero(d.point_index == idx)[0])
        boundary = d.el_deg[row]
    az, el = sky(n_sat, seed)
    sats = []
    for i, (a, e) in enumerate(zip(az, el, strict=True)):
        b = float(boundary[int(a / 360.0 * len(boundary)) % len(boundary)])
        if e > b:
            tracked, cn0 = True, 45.0
        elif rng.uniform() < 0.5:
            tracked, cn0 = True, 27.0
        else:
            tracked, cn0 = False, None
        sats.append(SatelliteObs(constellation=Constellation.GPS if i < 15 else Constellation.GALILEO,
                                 prn=1 + i % 15, az_deg=float(a), el_deg=float(e), cn0_dbhz=cn0, tracked=tracked))
    ilat, ilon, _ = enu_to_geodetic(east_m + init_offset_en_m[0], north_m + init_offset_en_m[1], 0.0,
                                    ORIGIN_LAT_DEG, ORIGIN_LON_DEG, 0.0)
    return Epoch(
        utc=datetime(2024, 5, 1, 3, 0, tzinfo=UTC) + timedelta(seconds=t_s),
        satellites=sats,
        fix=InitialFix(lat_deg=float(ilat), lon_deg=float(ilon), accuracy_m=10.0, source="user"),
        source="simulated",
    )


@pytest.fixture(scope="session")
def epochs(toy: Toy) -> list[Epoch]:
    """Five epochs on the east footpath of the toy street (x = +8.5 m), walking north."""
    return [simulate_epoch(toy.path, 8.5, -20.0 + 5.0 * k, seed=k, t_s=float(k)) for k in range(5)]
