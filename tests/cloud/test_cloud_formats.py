"""Mesh and exchange formats: PLY meshes, OBJ, STL, E57, per-point uncertainty; every writer round-trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError, ShapeError
from lightscan.cloud import io as cloud_io
from lightscan.cloud.io import (
    MeshData,
    PointCloudData,
    read_cloud,
    read_e57,
    read_mesh,
    read_ply,
    write_cloud,
    write_e57,
    write_mesh,
    write_ply,
)

#: Relative rounding of float64 -> float32 (half an ulp).
FLOAT32_REL_ROUNDING = 2.0**-24
#: E57 via pye57 stores single-precision metres: float32 rounding of mm / 1000, plus a few float64 ulps.
E57_REL_ROUNDING = FLOAT32_REL_ROUNDING + 4 * np.finfo(np.float64).eps
#: Open3D's text formats keep 6 significant digits: half a unit in the 6th.
OPEN3D_TEXT_REL_ROUNDING = 5e-6
#: Vertices per side of the test grid. (OBJ colours are 0..1 with 6 decimals: 8-bit values come back exactly.)
N_SIDE = 12


@pytest.fixture
def mesh() -> MeshData:
    """A colourful bumpy grid: (N_SIDE^2) vertices in mm at ~500 mm, 2 (N_SIDE-1)^2 triangles."""
    rng = np.random.default_rng(11)
    u, v = np.meshgrid(np.linspace(-30.0, 30.0, N_SIDE), np.linspace(-20.0, 20.0, N_SIDE))
    z = 500.0 + 3.0 * np.sin(u / 7.0) * np.cos(v / 5.0)
    vertices = np.column_stack([u.ravel(), v.ravel(), z.ravel()]) + rng.normal(0, 1e-3, (u.size, 3))
    idx = np.arange(u.size).reshape(N_SIDE, N_SIDE)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    normals = rng.normal(size=vertices.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    colors = rng.integers(0, 256, size=vertices.shape, dtype=np.uint8)
    return MeshData(vertices, triangles, colors, normals, ("units mm", "frame cam0"), "cam0")


def _f32(a: np.ndarray) -> np.ndarray:
    return a.astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_mesh_round_trip(tmp_path: Path, mesh: MeshData, binary: bool) -> None:
    out = write_mesh(tmp_path / "m.ply", mesh, binary=binary, dtype="float64")
    back = read_mesh(out)
    np.testing.assert_array_equal(back.vertices_mm, mesh.vertices_mm)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    np.testing.assert_array_equal(back.colors, mesh.colors)
    np.testing.assert_array_equal(back.normals, mesh.normals)
    assert back.frame == "cam0"
    # The faces do not disturb the cloud reader.
    np.testing.assert_array_equal(read_ply(out).points_mm, mesh.vertices_mm)


def test_ply_mesh_float32_and_open3d_reads_it(tmp_path: Path, mesh: MeshData) -> None:
    import open3d as o3d

    out = write_mesh(tmp_path / "m.ply", mesh)
    back = read_mesh(out)
    np.testing.assert_array_equal(back.vertices_mm, _f32(mesh.vertices_mm))
    o3d_mesh = o3d.io.read_triangle_mesh(str(out))
    np.testing.assert_allclose(np.asarray(o3d_mesh.vertices), back.vertices_mm, rtol=FLOAT32_REL_ROUNDING)
    np.testing.assert_array_equal(np.asarray(o3d_mesh.triangles), mesh.triangles)


def test_ply_quads_are_split_into_fans(tmp_path: Path) -> None:
    path = tmp_path / "quad.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"
    )
    np.testing.assert_array_equal(read_mesh(path).triangles, [[0, 1, 2], [0, 2, 3]])


def test_obj_round_trip_is_exact(tmp_path: Path, mesh: MeshData) -> None:
    back = read_mesh(write_mesh(tmp_path / "m.obj", mesh))
    np.testing.assert_array_equal(back.vertices_mm, mesh.vertices_mm)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    np.testing.assert_array_equal(back.colors, mesh.colors)
    np.testing.assert_array_equal(back.normals, mesh.normals)
    assert back.frame == "cam0" and "units mm" in back.comments


def test_obj_without_colours_and_normals_and_polygons(tmp_path: Path, mesh: MeshData) -> None:
    plain = MeshData(mesh.vertices_mm, mesh.triangles)
    back = read_mesh(write_mesh(tmp_path / "p.obj", plain))
    assert back.colors is None and back.normals is None
    np.testing.assert_array_equal(back.triangles, plain.triangles)
    quad = tmp_path / "q.obj"
    quad.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 -1/1\n")
    np.testing.assert_array_equal(read_mesh(quad).triangles, [[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("binary", [True, False])
def test_stl_round_trip_keeps_every_triangle(tmp_path: Path, mesh: MeshData, binary: bool) -> None:
    out = write_mesh(tmp_path / "m.stl", mesh, binary=binary)
    back = read_mesh(out)
    # STL shares no vertices; the reader merges equal corners back into the original vertices.
    assert back.n_vertices == mesh.n_vertices
    np.testing.assert_array_equal(back.vertices_mm[back.triangles], _f32(mesh.vertices_mm)[mesh.triangles])
    assert back.colors is None and back.normals is None
    # Facet normals agree with the winding of the triangles.
    stored = np.cross(
        back.vertices_mm[back.triangles[:, 1]] - back.vertices_mm[back.triangles[:, 0]],
        back.vertices_mm[back.triangles[:, 2]] - back.vertices_mm[back.triangles[:, 0]],
    )
    assert np.all(np.einsum("ij,ij->i", stored, mesh.triangle_normals()) > 0)


def test_stl_binary_is_read_by_open3d(tmp_path: Path, mesh: MeshData) -> None:
    import open3d as o3d

    out = write_mesh(tmp_path / "m.stl", mesh)
    assert out.stat().st_size == 84 + 50 * mesh.n_triangles
    o3d_mesh = o3d.io.read_triangle_mesh(str(out))
    assert len(o3d_mesh.triangles) == mesh.n_triangles


@pytest.mark.parametrize("binary", [True, False])
def test_uncertainty_property_round_trip(tmp_path: Path, mesh: MeshData, binary: bool) -> None:
    sigma = np.linspace(0.01, 0.2, mesh.n_vertices)
    out = write_ply(tmp_path / "u.ply", mesh.vertices_mm, uncertainty_mm=sigma, binary=binary, dtype="float64")
    assert b"property double uncertainty_mm" in out.read_bytes()[:400]
    np.testing.assert_array_equal(read_ply(out).uncertainty_mm, sigma)
    with pytest.raises(InputError, match="uncertainty_mm"):
        write_ply(tmp_path / "bad.ply", mesh.vertices_mm, uncertainty_mm=-sigma)
    with pytest.raises(ShapeError, match="uncertainty_mm"):
        write_ply(tmp_path / "bad.ply", mesh.vertices_mm, uncertainty_mm=sigma[:-1])


def test_e57_round_trip_in_metres(tmp_path: Path, mesh: MeshData) -> None:
    cloud = PointCloudData(mesh.vertices_mm, colors=mesh.colors)
    out = write_e57(tmp_path / "c.e57", cloud)
    back = read_e57(out)
    np.testing.assert_allclose(back.points_mm, cloud.points_mm, rtol=E57_REL_ROUNDING, atol=0)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    import pye57

    raw = pye57.E57(str(out)).read_scan_raw(0)
    # metres in the file, rounded to float32
    np.testing.assert_array_equal(raw["cartesianZ"], _f32(cloud.points_mm[:, 2] / 1000.0))


def test_e57_missing_package_names_the_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import builtins

    real_import = builtins.__import__

    def no_pye57(name: str, *args, **kwargs):  # type: ignore[no-untyped-def]
        if name == "pye57":
            raise ImportError("No module named 'pye57'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pye57)
    with pytest.raises(InputError, match=r"pip install lightscan\[e57\]"):
        write_e57(tmp_path / "c.e57", PointCloudData(np.zeros((1, 3))))


@pytest.mark.parametrize("suffix", ["ply", "xyz", "e57"])
def test_write_cloud_read_cloud_by_suffix(tmp_path: Path, mesh: MeshData, suffix: str) -> None:
    cloud = PointCloudData(mesh.vertices_mm, colors=mesh.colors)
    back = read_cloud(write_cloud(tmp_path / f"c.{suffix}", cloud))
    np.testing.assert_allclose(back.points_mm, cloud.points_mm, atol=1e-4)  # xyz: 4 decimals
    if suffix != "xyz":
        np.testing.assert_array_equal(back.colors, cloud.colors)


@pytest.mark.parametrize("suffix", ["ply", "obj", "stl"])
def test_writers_refuse_to_overwrite(tmp_path: Path, mesh: MeshData, suffix: str) -> None:
    out = write_mesh(tmp_path / f"m.{suffix}", mesh)
    before = out.read_bytes()
    with pytest.raises(OutputExistsError):
        write_mesh(out, MeshData(mesh.vertices_mm[:3], np.array([[0, 1, 2]])))
    assert out.read_bytes() == before
    write_mesh(out, MeshData(mesh.vertices_mm[:3], np.array([[0, 1, 2]])), overwrite=True)
    assert read_mesh(out).n_triangles == 1
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary left behind


def test_clear_errors(tmp_path: Path, mesh: MeshData) -> None:
    with pytest.raises(InputError, match=r"\.ply, \.obj, \.stl"):
        write_mesh(tmp_path / "m.3ds", mesh)
    with pytest.raises(MissingFileError):
        read_mesh(tmp_path / "none.obj")
    cloud_only = write_ply(tmp_path / "c.ply", mesh.vertices_mm)
    with pytest.raises(FileFormatError, match="no 'face' element"):
        read_mesh(cloud_only)
    with pytest.raises(InputError, match=r"MeshData\.triangles"):
        MeshData(mesh.vertices_mm, np.array([[0, 1, mesh.n_vertices]]))
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00" * 10)
    with pytest.raises(FileFormatError, match="STL"):
        read_mesh(bad)
    junk = tmp_path / "junk.e57"
    junk.write_bytes(b"not an e57 file")
    with pytest.raises(FileFormatError, match="E57"):
        read_e57(junk)
    assert "MeshData" in cloud_io.__all__


def test_open3d_reads_our_obj_and_we_read_open3d_meshes(tmp_path: Path, mesh: MeshData) -> None:
    import open3d as o3d

    corners = mesh.vertices_mm[mesh.triangles]  # Open3D may renumber the vertices: compare triangle corners
    ours = write_mesh(tmp_path / "m.obj", mesh)
    o3d_mesh = o3d.io.read_triangle_mesh(str(ours))
    o3d_corners = np.asarray(o3d_mesh.vertices)[np.asarray(o3d_mesh.triangles)]
    np.testing.assert_allclose(o3d_corners, corners, rtol=FLOAT32_REL_ROUNDING * 2)  # its OBJ reader is float32
    for name, ascii_ in (("o3d.ply", False), ("o3d_ascii.ply", True), ("o3d.obj", True)):
        path = tmp_path / name
        assert o3d.io.write_triangle_mesh(str(path), o3d_mesh, write_ascii=ascii_)
        back = read_mesh(path)
        rtol = OPEN3D_TEXT_REL_ROUNDING if ascii_ else FLOAT32_REL_ROUNDING * 4
        np.testing.assert_allclose(back.vertices_mm[back.triangles], corners, rtol=rtol)
