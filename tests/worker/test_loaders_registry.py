"""The reader registry: detection and ``--format`` come from READERS, one reader class plus one entry adds a
format, and ModelOptions holds (and checks) what loading takes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import READERS, ModelOptions, ModelReader, detect_format, load_model
from shadowmatch.worker.loaders.cli import add_model_arguments, model_options
from shadowmatch.worker.loaders.common import RawFile
from shadowmatch.worker.loaders.footprints import read_footprints


def _square_geojson(path: Path) -> Path:
    ring = [[114.0, 22.0], [114.0002, 22.0], [114.0002, 22.0002], [114.0, 22.0002], [114.0, 22.0]]
    doc = {"type": "FeatureCollection",
           "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
                         "properties": {"height": 20, "id": "b1"}}]}
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def test_every_reader_is_named_and_claims_its_suffixes(tmp_path: Path) -> None:
    assert set(READERS) == {"kml", "cityjson", "citygml", "geojson", "ogr", "geoparquet", "mvt", "mesh"}
    for name, reader in READERS.items():
        assert isinstance(reader, ModelReader) and reader.name == name and reader.description
        for suf in reader.suffixes:
            p = tmp_path / f"model{suf.upper()}"  # by name only: the file is not opened
            p.write_bytes(b"")
            assert detect_format(p) == name, (name, suf)
    claimed = [s for r in READERS.values() for s in r.suffixes]
    assert len(claimed) == len(set(claimed)), "two readers claim one file ending"


def test_content_sniffing_without_a_telling_name(tmp_path: Path) -> None:
    cases = {
        "kmz": (b"PK\x03\x04rest", "kml"),
        "kml": (b'<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2">', "kml"),
        "gml": (b'<?xml version="1.0"?><core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0">', "citygml"),
        "cj": (b'{"type": "CityJSON", "version": "2.0"}', "cityjson"),
        "gj": (b'{"type": "FeatureCollection", "features": []}', "geojson"),
        # the type after 4 kB of other members: decided by parsing the document
        "late": (b'{"pad": "' + b"x" * 5000 + b'", "type": "CityJSON"}', "cityjson"),
    }
    for stem, (data, fmt) in cases.items():
        p = tmp_path / f"{stem}.dat"
        p.write_bytes(data)
        assert detect_format(p) == fmt, stem
    odd = tmp_path / "odd.dat"
    odd.write_bytes(b'{"pad": "' + b"x" * 5000 + b'", "type": "Topology"}')
    with pytest.raises(ModelError, match="'Topology'"):
        detect_format(odd)


def test_format_option_overrides_detection(tmp_path: Path) -> None:
    p = _square_geojson(tmp_path / "footprints.txt.dat")
    m = load_model([p], ModelOptions(format="geojson"))
    assert [b.id for b in m.buildings] == ["b1"]
    with pytest.raises(ModelError, match=r"unknown model format 'shp2'.*valid: kml"):
        load_model([p], format="shp2")


def test_a_new_format_is_one_reader_and_one_entry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    class FakeReader(ModelReader):
        name = "fake"
        suffixes = (".fake",)
        description = "fake footprints (.fake)"

        def read(self, path: Path, options: ModelOptions) -> RawFile:
            return read_footprints(path, crs=options.crs, storey_h_m=options.storey_h_m)

    monkeypatch.setitem(READERS, "fake", FakeReader())
    p = _square_geojson(tmp_path / "city.fake")
    assert detect_format(p) == "fake"
    assert len(load_model([p]).buildings) == 1
    parser = argparse.ArgumentParser()
    add_model_arguments(parser)
    assert model_options(parser.parse_args(["--format", "fake"])).format == "fake"
    assert "fake" in parser.format_help()


def test_model_options_check_their_values_and_the_flags_build_them() -> None:
    with pytest.raises(ModelError, match="up axis 'x'"):
        ModelOptions(up="x")
    with pytest.raises(ModelError, match="storey height"):
        ModelOptions(storey_h_m=0.0)
    with pytest.raises(TypeError, match=r"unknown model option.*crss"):
        ModelOptions().updated(crss="EPSG:2056")
    assert ModelOptions(types=["Building"]).types == ("Building",)  # type: ignore[arg-type]
    parser = argparse.ArgumentParser()
    add_model_arguments(parser)
    opts = model_options(parser.parse_args(["--crs", "EPSG:28992", "--mesh-origin", "1,2,3", "--up", "y",
                                            "--lod", "1.2", "--dem-crs", "EPSG:2056"]))
    assert opts == ModelOptions(crs="EPSG:28992", mesh_origin=(1.0, 2.0, 3.0), up="y", lod="1.2")  # no --dem: no dem_crs
    with pytest.raises(SystemExit):
        parser.parse_args(["--format", "nope"])


def test_every_model_reader_module_is_registered() -> None:
    """A module of the package that defines READERS is in the registry's list (one line per format)."""
    import importlib
    import pkgutil

    import shadowmatch.worker.loaders as pkg

    mods = {m.name: importlib.import_module(f"{pkg.__name__}.{m.name}") for m in pkgutil.iter_modules(pkg.__path__)}
    defining = {n for n, m in mods.items() if isinstance(getattr(m, "READERS", None), tuple)}
    assert {type(r).__module__.rsplit(".", 1)[1] for r in READERS.values()} == defining
