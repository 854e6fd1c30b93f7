"""The tools' command line on the core's formats: `obs convert` of NMEA logs, `fit-cn0` on labelled data."""

from __future__ import annotations

import json
from datetime import date

import numpy as np
import pytest

from shadowmatch.cli import main
from shadowmatch.core.match.scoring import CN0Model, default_cn0_model
from shadowmatch.core.obs.obsio import read_jsonl
from tests.conftest import require
from tests.support.datafiles import DATA


def test_cli_obs_convert_nmea(tmp_path, capsys) -> None:
    src = require(DATA / "nmea" / "pynmeagps" / "pygpsdata-nmea4.log")
    out = tmp_path / "o.jsonl"
    assert main(["obs", "convert", str(src), "-o", str(out)]) == 0
    assert "wrote 1 epochs" in capsys.readouterr().out
    assert len(read_jsonl(out)) == 1
    gga = require(DATA / "nmea" / "pynmeagps" / "pygpsdata-mixed.log")
    assert main(["obs", "convert", str(gga), "-o", str(out)]) == 1
    assert "no date" in capsys.readouterr().err
    assert main(["obs", "convert", str(gga), "-o", str(out), "--date", "2021-03-06"]) == 0
    assert read_jsonl(out)[0].utc.date() == date(2021, 3, 6)


@pytest.mark.shared_data
def test_fit_on_smartloc_matches_shipped(shared_data, tmp_path) -> None:
    src = require(shared_data / "smartloc" / "tu_chemnitz_berlin_1_raw.csv")
    out = tmp_path / "coeffs.json"
    assert main(["fit-cn0", str(src), "-o", str(out)]) == 0
    fitted = CN0Model.model_validate(json.loads(out.read_text()))
    assert fitted.provenance["n_los"] == 279 and fitted.provenance["n_nlos"] == 263
    assert np.allclose(fitted.coefficients, default_cn0_model().coefficients, rtol=1e-9)
    assert 35.0 < fitted.threshold_dbhz() < 42.0
