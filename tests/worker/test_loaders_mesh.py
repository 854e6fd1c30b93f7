"""Mesh loader: OBJ, PLY, GLB (also y-up) generated with trimesh; components become buildings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model

trimesh = pytest.importorskip("trimesh")


def _scene() -> object:
    a = trimesh.creation.box(extents=(20.0, 10.0, 30.0))
    a.apply_translation((0.0, 0.0, 15.0))
    b = trimesh.creation.box(extents=(10.0, 10.0, 60.0))
    b.apply_translation((40.0, 0.0, 30.0))
    ground = trimesh.creation.box(extents=(200.0, 200.0, 0.2))
    ground.apply_translation((0.0, 0.0, -0.1))
    return trimesh.util.concatenate([a, b, ground])


@pytest.mark.parametrize("ext", ["obj", "ply", "glb"])
def test_mesh_formats_in_a_projected_crs(tmp_path: Path, ext: str) -> None:
    p = tmp_path / f"city.{ext}"
    _scene().export(p)
    m = load_model([p], crs="EPSG:28992", mesh_origin=(85000.0, 447000.0, 2.0))
    assert len(m.buildings) == 2  # the flat ground slab becomes terrain, not a building
    bs = sorted(m.buildings, key=lambda b: b.footprint.area)
    assert [round(b.footprint.area, 0) for b in bs] == [100.0, 200.0]
    assert all(not b.is_prism for b in bs)
    assert bs[0].mesh_vertices_m[:, 2].max() == pytest.approx(62.0)
    assert bs[1].base_h_m == pytest.approx(2.0)
    assert len(bs[1].mesh_faces) == 12
    # the tall block lies 40 m east of the other (RD grid ~ true east here, within the convergence)
    d = np.subtract(bs[0].footprint.centroid.coords[0], bs[1].footprint.centroid.coords[0])
    assert np.hypot(*d) == pytest.approx(40.0, rel=1e-3)
    assert abs(np.degrees(np.arctan2(d[0], d[1])) - 90.0) < 1.5
    assert float(m.terrain.height_at(np.array([0.0]), np.array([0.0]))[0]) == pytest.approx(2.0, abs=0.2)


def test_y_up_glb_about_a_lonlat_origin(tmp_path: Path) -> None:
    s = _scene()
    s.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z-up -> y-up
    p = tmp_path / "yup.glb"
    s.export(p)
    m = load_model([p], crs="EPSG:4326", mesh_origin=(114.17, 22.30, 5.0), up="y", origin=(22.30, 114.17))
    bs = sorted(m.buildings, key=lambda b: b.footprint.area)
    assert len(bs) == 2
    c = np.asarray(bs[0].footprint.centroid.coords[0])
    assert c == pytest.approx([40.0, 0.0], abs=0.01)  # east of the origin, not south
    assert bs[0].mesh_vertices_m[:, 2].max() == pytest.approx(65.0)


def test_mesh_errors(tmp_path: Path) -> None:
    p = tmp_path / "a.obj"
    _scene().export(p)
    with pytest.raises(ModelError, match=r"a\.obj: a mesh file has no CRS.*--crs"):
        load_model([p])
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(ModelError, match=r"bad\.glb: trimesh cannot read this mesh"):
        load_model([bad], crs="EPSG:28992")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(ModelError, match=r"empty\.obj: .*no triangles"):
        load_model([empty], crs="EPSG:28992")


def test_nan_vertices_are_skipped_and_counted(tmp_path: Path) -> None:
    p = tmp_path / "nan.obj"
    text = "v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 5\nv nan 0 0\nf 1 2 3\nf 1 3 4\nf 1 2 5\n"
    p.write_text(text)
    m = load_model([p], crs="EPSG:28992", mesh_origin=(85000.0, 447000.0, 0.0))
    assert m.skipped == {"NaN or infinite coordinate": 1}
    assert len(m.buildings) == 1 and len(m.buildings[0].mesh_faces) == 2
