"""The build on Dask distributed: a real LocalCluster with two worker processes."""

from __future__ import annotations

from pathlib import Path

import pytest

from shadowmatch.worker.build import build_archive
from tests.worker.skymask_models import prism_model

distributed = pytest.importorskip("distributed")


@pytest.mark.slow
def test_dask_local_cluster_build_is_byte_identical(tmp_path: Path) -> None:
    model = prism_model(seed=0, n=12, extent_m=60.0, ground_h_m=2.0)
    local = tmp_path / "local" / "city.pmtiles"
    local.parent.mkdir()
    build_archive(model, local, workers=1, progress=False)

    on_dask = tmp_path / "dask" / "city.pmtiles"
    on_dask.parent.mkdir()
    # Staging through an fsspec URL, as on a cluster with shared or object storage.
    staging_url = f"file://{tmp_path / 'dask' / 'staging'}"
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        seen = []
        rep = build_archive(
            model, on_dask, scheduler=cluster.scheduler_address, progress=False, staging=staging_url,
            keep_staging=True, on_result=seen.append,
        )
        assert rep.cached_tiles == 0 and len(seen) >= 4
        staged = sorted((tmp_path / "dask" / "staging").glob("*.tile"))
        before = {p.name: p.read_bytes() for p in staged}
        assert len(before) == len(seen)

        # Idempotent: running every task again (a retried or duplicated task) writes the same bytes.
        from shadowmatch.worker import build as b

        with distributed.Client(cluster) as client:
            # Force recomputation by removing the staged results, then run the build again.
            for p in staged:
                p.unlink()
            again = tmp_path / "dask" / "again.pmtiles"
            build_archive(model, again, scheduler=client.scheduler.address, progress=False, staging=staging_url,
                          keep_staging=True, name="city")
            after = {p.name: p.read_bytes() for p in sorted((tmp_path / "dask" / "staging").glob("*.tile"))}
            assert after == before
            assert again.read_bytes() == local.read_bytes()
        assert b.KERNEL_VERSION >= 1
    assert on_dask.read_bytes() == local.read_bytes()
