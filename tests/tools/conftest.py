"""Shared fixtures of the tools' tests: the real Tsim Sha Tsui drive and its archive (skip without
../shared/data)."""

from __future__ import annotations

import numpy as np
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from tests.conftest import require
from tests.support.datafiles import DATA

DRIVE = DATA / "hk_tst" / "drive_2019"


@pytest.fixture(scope="session")
def drive() -> dict:
    obs = require(DRIVE / "COM3_190428_124409.obs")
    kml = require(DATA / "hk_tst" / "model" / "demo_HK_TST_fix.kml")
    pytest.importorskip("shadowmatch.worker.build")
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.worker.build import build_archive
    from shadowmatch.worker.loaders import load_model

    epochs = read_observations([obs], nav=[DRIVE / "hksc1180.19n", DRIVE / "hksc1180.19b"])
    gt = np.loadtxt(require(DRIVE / "groundTruth_TST_part1.csv"), delimiter=",")
    tow = np.array([((e.gps_millis or 0.0) / 1000.0) % 604800.0 for e in epochs])
    idx = np.array([int(np.argmin(np.abs(tow - r[1]))) for r in gt])
    return {"epochs": epochs, "gt": gt, "idx": idx, "kml": kml, "build": build_archive, "load": load_model}


@pytest.fixture(scope="session")
def tst_archive(drive: dict, tmp_path_factory: pytest.TempPathFactory) -> ArchiveReader:
    path = tmp_path_factory.mktemp("tst") / "tst.pmtiles"
    drive["build"](drive["load"](drive["kml"]), path, progress=False)
    return ArchiveReader(path)


