"""PLY and XYZ files: write → read round trips, interop with Open3D, clear errors."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError, ShapeError
from lightscan.cloud import io as cloud_io
from lightscan.cloud.io import PointCloudData, read_ply, read_xyz, write_ply, write_xyz

#: Relative rounding error of a float64 → float32 conversion (half an ulp: 2**-24).
FLOAT32_REL_ROUNDING = 2.0**-24
#: Relative error of a 9-significant-digit decimal (what ASCII PLY stores for float): half a unit in the 9th digit.
DECIMAL9_REL_ROUNDING = 5e-9
#: Points of a desk-sized scene: ±200 mm laterally, 300 to 900 mm away.
N_POINTS = 2000


@pytest.fixture
def cloud() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    points = np.column_stack(
        [rng.uniform(-200, 200, N_POINTS), rng.uniform(-200, 200, N_POINTS), rng.uniform(300, 900, N_POINTS)]
    )
    normals = rng.normal(size=(N_POINTS, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    colors = rng.integers(0, 256, size=(N_POINTS, 3), dtype=np.uint8)
    return points, normals, colors


def _assert_float32_close(actual: np.ndarray, expected: np.ndarray, *, decimal: bool = False) -> None:
    rel = FLOAT32_REL_ROUNDING + (DECIMAL9_REL_ROUNDING if decimal else 0.0)
    bound = np.abs(expected) * rel + np.finfo(np.float32).tiny
    assert np.all(np.abs(actual - expected) <= bound)


@pytest.mark.parametrize("binary", [True, False])
def test_float64_round_trip_is_exact(tmp_path: Path, cloud, binary: bool) -> None:
    points, normals, colors = cloud
    path = write_ply(tmp_path / "c.ply", points, normals=normals, colors=colors, binary=binary, dtype="float64")
    data = read_ply(path)
    assert isinstance(data, PointCloudData)
    assert data.points_mm.dtype == np.float64
    np.testing.assert_array_equal(data.points_mm, points)
    np.testing.assert_array_equal(data.normals, normals)
    np.testing.assert_array_equal(data.colors, colors)
    assert data.colors.dtype == np.uint8
    assert data.count == N_POINTS


@pytest.mark.parametrize("binary", [True, False])
def test_float32_round_trip_within_float32_rounding(tmp_path: Path, cloud, binary: bool) -> None:
    points, normals, colors = cloud
    write_ply(tmp_path / "c.ply", points, normals=normals, colors=colors, binary=binary)
    data = read_ply(tmp_path / "c.ply")
    _assert_float32_close(data.points_mm, points)
    _assert_float32_close(data.normals, normals)
    np.testing.assert_array_equal(data.colors, colors)
    # Stored values are exactly the float32 roundings, in both encodings.
    np.testing.assert_array_equal(data.points_mm, points.astype(np.float32).astype(np.float64))


def test_binary_and_ascii_agree_and_binary_is_compact(tmp_path: Path, cloud) -> None:
    points, _, colors = cloud
    write_ply(tmp_path / "b.ply", points, colors=colors, binary=True)
    write_ply(tmp_path / "a.ply", points, colors=colors, binary=False)
    b, a = read_ply(tmp_path / "b.ply"), read_ply(tmp_path / "a.ply")
    np.testing.assert_array_equal(a.points_mm, b.points_mm)
    np.testing.assert_array_equal(a.colors, b.colors)
    header_bytes = (tmp_path / "b.ply").read_bytes().index(b"end_header\n") + len(b"end_header\n")
    assert (tmp_path / "b.ply").stat().st_size == header_bytes + N_POINTS * (3 * 4 + 3)


def test_header_has_units_frame_and_comments(tmp_path: Path, cloud) -> None:
    points, _, _ = cloud
    write_ply(tmp_path / "c.ply", points, frame="cam0", comments=["lightscan test", "codec gray"])
    raw = (tmp_path / "c.ply").read_bytes()
    header = raw[: raw.index(b"end_header")].decode("ascii").splitlines()
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    assert "comment units mm" in header and "comment frame cam0" in header
    data = read_ply(tmp_path / "c.ply")
    assert data.frame == "cam0"
    assert data.comments == ("units mm", "frame cam0", "lightscan test", "codec gray")


def test_caller_comments_are_not_duplicated_or_contradicted(tmp_path: Path, cloud) -> None:
    points, _, _ = cloud
    write_ply(tmp_path / "c.ply", points, comments=("lightscan 0.1.0", "frame cam0", "units mm"))
    data = read_ply(tmp_path / "c.ply")
    assert data.comments.count("units mm") == 1 and data.frame == "cam0"
    with pytest.raises(InputError, match="units"):
        write_ply(tmp_path / "d.ply", points, comments=["units m"])
    with pytest.raises(InputError, match="frame"):
        write_ply(tmp_path / "d.ply", points, frame="world", comments=["frame cam0"])
    with pytest.raises(InputError, match="one line"):
        write_ply(tmp_path / "d.ply", points, comments=["two\nlines"])
    assert not (tmp_path / "d.ply").exists()


@pytest.mark.parametrize("binary", [True, False])
def test_open3d_reads_the_file(tmp_path: Path, cloud, binary: bool) -> None:
    o3d = pytest.importorskip("open3d")
    points, normals, colors = cloud
    path = write_ply(tmp_path / "c.ply", points, normals=normals, colors=colors, binary=binary)
    pcd = o3d.io.read_point_cloud(str(path))
    # Open3D keeps the decimal text of an ASCII file as a double (no rounding to float32).
    _assert_float32_close(np.asarray(pcd.points), points, decimal=not binary)
    np.testing.assert_allclose(np.asarray(pcd.normals), normals, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(np.rint(np.asarray(pcd.colors) * 255).astype(np.uint8), colors)


def test_reads_a_ply_written_by_open3d(tmp_path: Path, cloud) -> None:
    o3d = pytest.importorskip("open3d")
    points, _, colors = cloud
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.colors = o3d.utility.Vector3dVector(colors / 255.0)
    path = tmp_path / "o3d.ply"
    assert o3d.io.write_point_cloud(str(path), pcd, write_ascii=False)
    data = read_ply(path)
    np.testing.assert_array_equal(data.points_mm, points)  # Open3D writes doubles
    np.testing.assert_array_equal(data.colors, colors)


def test_empty_cloud_round_trips(tmp_path: Path) -> None:
    for binary in (True, False):
        write_ply(tmp_path / f"e{binary}.ply", np.empty((0, 3)), binary=binary)
        data = read_ply(tmp_path / f"e{binary}.ply")
        assert data.points_mm.shape == (0, 3) and data.colors is None and data.normals is None


def test_generic_ascii_ply_with_extra_properties_and_faces(tmp_path: Path) -> None:
    text = (
        "ply\nformat ascii 1.0\ncomment made by hand\nobj_info whatever\n"
        "element vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 0.5 255 0 0\n1 0 0 0.5 0 255 0\n0 1 2.5 0.5 0 0 255\n3 0 1 2\n"
    )
    (tmp_path / "g.ply").write_text(text)
    data = read_ply(tmp_path / "g.ply")
    np.testing.assert_array_equal(data.points_mm, [[0, 0, 0], [1, 0, 0], [0, 1, 2.5]])
    np.testing.assert_array_equal(data.colors, [[255, 0, 0], [0, 255, 0], [0, 0, 255]])
    assert data.comments == ("made by hand",) and data.frame is None


def test_generic_binary_ply_with_int_coordinates_and_leading_element(tmp_path: Path) -> None:
    xyz = np.array([[1, -2, 3], [400, 500, -600]], dtype="<i2")
    header = (
        "ply\r\nformat binary_little_endian 1.0\r\nelement camera 1\r\nproperty double f\r\n"
        "element vertex 2\r\nproperty short x\r\nproperty short y\r\nproperty short z\r\nend_header\r\n"
    )
    (tmp_path / "g.ply").write_bytes(header.encode() + np.float64(1234.5).tobytes() + xyz.tobytes() + b"trailing")
    data = read_ply(tmp_path / "g.ply")
    np.testing.assert_array_equal(data.points_mm, xyz.astype(np.float64))


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"not a ply file\n", "not a PLY"),
        (b"ply\nformat binary_big_endian 1.0\nelement vertex 0\nproperty float x\nend_header\n", "binary_big_endian"),
        (b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n", "no 'vertex'"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n", "x, y, z"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n", "end_header"),
        (b"ply\nformat ascii 2.0\nelement vertex 0\nend_header\n", "version"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
            b"end_header\n1 2 3\n",
            "truncated",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
            b"property float red\nproperty float green\nproperty float blue\nend_header\n1 2 3 0.1 0.2 0.3\n",
            "uchar",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
            b"property float nx\nend_header\n1 2 3 0\n",
            "not all of",
        ),
    ],
)
def test_bad_ply_files_raise_file_format_error(tmp_path: Path, content: bytes, match: str) -> None:
    (tmp_path / "bad.ply").write_bytes(content)
    with pytest.raises(FileFormatError, match=match) as info:
        read_ply(tmp_path / "bad.ply")
    assert "bad.ply" in str(info.value)


def test_truncated_binary_ply(tmp_path: Path, cloud) -> None:
    points, _, _ = cloud
    write_ply(tmp_path / "c.ply", points)
    raw = (tmp_path / "c.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(raw[:-5])
    with pytest.raises(FileFormatError, match="truncated"):
        read_ply(tmp_path / "t.ply")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match=r"nope\.ply"):
        read_ply(tmp_path / "nope.ply")
    with pytest.raises(MissingFileError, match=r"nope\.xyz"):
        read_xyz(tmp_path / "nope.xyz")


def test_write_validates_inputs(tmp_path: Path, cloud) -> None:
    points, normals, colors = cloud
    out = tmp_path / "c.ply"
    with pytest.raises(ShapeError, match=r"points_mm.*\(\*, 3\)"):
        write_ply(out, points[:, :2])
    bad = points.copy()
    bad[[3, 10], 1] = np.nan
    bad[20, 2] = np.inf
    with pytest.raises(InputError, match=f"3 of {N_POINTS} rows are not finite"):
        write_ply(out, bad)
    with pytest.raises(InputError, match="not finite"):
        write_xyz(tmp_path / "c.xyz", bad)
    with pytest.raises(ShapeError, match="colors"):
        write_ply(out, points, colors=colors[:-1])
    with pytest.raises(InputError, match="uint8"):
        write_ply(out, points, colors=colors.astype(np.float64))
    with pytest.raises(ShapeError, match="normals"):
        write_ply(out, points, normals=normals[:, :2])
    with pytest.raises(InputError, match="float32"):
        write_ply(out, np.array([[1e39, 0.0, 0.0]]))
    with pytest.raises(InputError, match="dtype"):
        write_ply(out, points, dtype="float16")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_write_refuses_overwrite(tmp_path: Path, cloud) -> None:
    points, _, _ = cloud
    write_ply(tmp_path / "c.ply", points)
    with pytest.raises(OutputExistsError, match="overwrite"):
        write_ply(tmp_path / "c.ply", points[:10])
    write_ply(tmp_path / "c.ply", points[:10], overwrite=True)
    assert read_ply(tmp_path / "c.ply").count == 10
    write_xyz(tmp_path / "c.xyz", points)
    with pytest.raises(OutputExistsError):
        write_xyz(tmp_path / "c.xyz", points)


@pytest.mark.parametrize("precision", [4, 6])
def test_xyz_round_trip_within_precision(tmp_path: Path, cloud, precision: int) -> None:
    points, _, _ = cloud
    write_xyz(tmp_path / "c.xyz", points, precision=precision)
    lines = (tmp_path / "c.xyz").read_text().splitlines()
    assert len(lines) == N_POINTS
    assert all(len(line.split()) == 3 for line in lines)
    assert len(lines[0].split()[0].split(".")[1]) == precision
    back = read_xyz(tmp_path / "c.xyz")
    # Decimal rounding (half a unit in the last place) plus float64 parsing noise.
    np.testing.assert_allclose(back, points, rtol=0, atol=0.5 * 10.0**-precision + 1e-9)


def test_xyz_empty_and_bad_files(tmp_path: Path) -> None:
    write_xyz(tmp_path / "e.xyz", np.empty((0, 3)))
    assert read_xyz(tmp_path / "e.xyz").shape == (0, 3)
    (tmp_path / "c.xyz").write_text("# x y z\n1 2 3\n\n4 5 6\n")
    np.testing.assert_array_equal(read_xyz(tmp_path / "c.xyz"), [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "four.xyz").write_text("1 2 3 4\n5 6 7 8\n")
    with pytest.raises(FileFormatError, match="3 numbers"):
        read_xyz(tmp_path / "four.xyz")
    (tmp_path / "ragged.xyz").write_text("1 2 3\n4 5\n")
    with pytest.raises(FileFormatError, match=r"ragged\.xyz"):
        read_xyz(tmp_path / "ragged.xyz")
    (tmp_path / "text.xyz").write_text("a b c\n")
    with pytest.raises(FileFormatError):
        read_xyz(tmp_path / "text.xyz")
    with pytest.raises(InputError, match="precision"):
        write_xyz(tmp_path / "p.xyz", np.zeros((1, 3)), precision=-1)


def test_point_cloud_data_validates() -> None:
    with pytest.raises(ShapeError):
        PointCloudData(points_mm=np.zeros((3, 2)))
    with pytest.raises(InputError, match="uint8"):
        PointCloudData(points_mm=np.zeros((3, 3)), colors=np.zeros((3, 3)))
    data = PointCloudData(points_mm=np.zeros((3, 3), np.float32), comments=["a"])
    assert data.points_mm.dtype == np.float64 and data.comments == ("a",)


def test_text_writer_matches_numpy_savetxt_across_chunks(tmp_path: Path, cloud, monkeypatch) -> None:
    points, _, _ = cloud
    monkeypatch.setattr(cloud_io, "_ROWS_PER_CHUNK", 7)  # many chunks, a partial last one
    write_xyz(tmp_path / "c.xyz", points, precision=5)
    reference = io.BytesIO()
    np.savetxt(reference, points, fmt="%.5f", delimiter=" ")
    assert (tmp_path / "c.xyz").read_bytes() == reference.getvalue()


# --------------------------------------------------------------------------- per-point colour


@pytest.mark.parametrize("binary", [True, False])
def test_rgb_colours_round_trip_in_binary_and_ascii_ply(tmp_path: Path, binary: bool) -> None:
    rng = np.random.default_rng(11)
    points = rng.normal(size=(50, 3)) * 100
    colours = rng.integers(0, 256, size=(50, 3), dtype=np.uint8)
    path = write_ply(tmp_path / "c.ply", points, colors=colours, binary=binary)
    back = read_ply(path)
    assert back.colors is not None
    np.testing.assert_array_equal(back.colors, colours)
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(path))
    np.testing.assert_allclose(np.asarray(cloud.colors) * 255, colours, atol=1e-6)


def test_point_colours_of_grey_rgb_and_16_bit_frames() -> None:
    from lightscan.cloud.colour import point_colours

    valid = np.array([[True, False], [True, True]])
    rgb = np.arange(12, dtype=np.uint8).reshape(2, 2, 3)
    np.testing.assert_array_equal(point_colours(rgb, valid), rgb[valid])
    grey = np.array([[10, 20], [30, 40]], np.uint8)
    np.testing.assert_array_equal(point_colours(grey, valid), [[10] * 3, [30] * 3, [40] * 3])
    deep = np.full((2, 2, 3), 65535, np.uint16)
    assert np.all(point_colours(deep, valid) == 255)
    with pytest.raises(ShapeError):
        point_colours(np.zeros((3, 2), np.uint8), valid)
