"""A Dask build survives losing a worker process mid-build (SIGKILL a busy worker once tiles are staged), and a
rerun on Dask resumes from the staging area."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from shadowmatch.worker.build import TileResult, build_archive
from tests.worker.skymask_models import prism_model

distributed = pytest.importorskip("distributed")


@pytest.mark.slow
def test_dask_build_survives_a_killed_worker(tmp_path: Path) -> None:
    model = prism_model(seed=1, n=60, extent_m=170.0, ground_h_m=0.0)  # 41 tiles
    local = tmp_path / "local" / "city.pmtiles"
    local.parent.mkdir()
    build_archive(model, local, workers=1, progress=False)

    on_dask = tmp_path / "dask" / "city.pmtiles"
    on_dask.parent.mkdir()
    staging = tmp_path / "dask" / "staging"
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)  # worker address -> pid
        killed: list[tuple[int, int]] = []  # (pid, tasks it held)
        seen: list[TileResult] = []

        def on_result(r: TileResult) -> None:
            seen.append(r)
            if len(seen) >= 4 and not killed:
                # Tiles are staged (each result is written before it is reported): kill a worker process that
                # holds tasks right now (running or queued on it), so they are lost with it.
                busy = {a: ts for a, ts in client.processing().items() if ts and a in pids}
                if busy:
                    addr = sorted(busy)[0]
                    os.kill(pids[addr], signal.SIGKILL)
                    killed.append((pids[addr], len(busy[addr])))

        rep = build_archive(
            model, on_dask, scheduler=cluster.scheduler_address, progress=False, staging=str(staging),
            on_result=on_result, keep_staging=True,
        )
        assert len(killed) == 1 and killed[0][1] >= 1, killed
        # The nanny restarted the killed worker: a new process took its place, and the lost tasks were rerun.
        assert killed[0][0] not in client.run(os.getpid).values()
        # A rerun on Dask (as after the whole build died) takes every tile from the staging area.
        again = build_archive(model, tmp_path / "dask" / "again.pmtiles", scheduler=cluster.scheduler_address,
                              progress=False, staging=str(staging), name="city")
        assert again.cached_tiles == 41
    assert len(seen) == 41 and len({r.tile for r in seen}) == 41  # every tile reported once
    # A lost task whose tile the dead worker had staged but not reported is read back, not recomputed.
    assert rep.cached_tiles < 41
    assert on_dask.read_bytes() == local.read_bytes()
    assert (tmp_path / "dask" / "again.pmtiles").read_bytes() == local.read_bytes()
    assert not staging.exists()
