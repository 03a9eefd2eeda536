"""``lightscan cloud mesh | convert | render`` on a scan-like folder and on files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from lightscan.cli.main import app
from lightscan.cloud.io import read_cloud, read_mesh, write_ply
from lightscan.cloud.mesh import mesh_report

runner = CliRunner()
#: Cap radius (mm); its points are at most 1.5 mm apart (120 around the rim of radius 28.5 mm).
RADIUS_MM = 30.0
SPACING_MM = 1.5
#: Poisson on a clean cap: the median vertex lies on the sphere to a small fraction of the spacing,
#: and even at the rim (where Poisson bends away before the trimming) within one spacing.
MAX_MEDIAN_SURFACE_ERROR_MM = 0.1


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _scan_folder(tmp_path: Path) -> Path:
    """A folder with a cloud.ply: a sphere cap 500 mm in front of the camera, grey colours."""
    theta, phi = np.meshgrid(np.linspace(0, 0.4 * np.pi, 30), np.linspace(0, 2 * np.pi, 120, endpoint=False))
    st, ct = np.sin(theta).ravel(), np.cos(theta).ravel()
    pts = np.column_stack([RADIUS_MM * st * np.cos(phi.ravel()), RADIUS_MM * st * np.sin(phi.ravel()),
                           500.0 - RADIUS_MM * ct])  # fmt: skip
    pts = np.unique(np.round(pts, 6), axis=0)
    grey = np.repeat(np.clip(128 + 3 * pts[:, :1], 0, 255).astype(np.uint8), 3, axis=1)
    folder = tmp_path / "scan"
    folder.mkdir()
    write_ply(folder / "cloud.ply", pts, colors=grey, frame="cam0")
    return folder


def test_mesh_a_scan_folder_then_render_and_convert(tmp_path: Path) -> None:
    folder = _scan_folder(tmp_path)
    result = _run("cloud", "mesh", str(folder), "--depth", "7", "--report", str(tmp_path / "report.json"))
    assert result.exit_code == 0, result.output
    assert "triangles" in result.output and "self-intersecting" in result.output
    mesh = read_mesh(folder / "mesh.ply")
    assert mesh.frame == "cam0" and mesh.colors is not None
    error = np.abs(np.linalg.norm(mesh.vertices_mm - [0, 0, 500.0], axis=1) - RADIUS_MM)
    assert np.median(error) < MAX_MEDIAN_SURFACE_ERROR_MM
    assert np.percentile(error, 99) < SPACING_MM
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["report"]["n_triangles"] == mesh.n_triangles and doc["settings"]["method"] == "poisson"

    again = _run("cloud", "mesh", str(folder), "--depth", "7")
    assert again.exit_code == 1 and "exists" in again.output and "Traceback" not in again.output

    bp = _run("cloud", "mesh", str(folder / "cloud.ply"), "--out", str(tmp_path / "bp.stl"),
              "--method", "ball-pivoting", "--largest-only")  # fmt: skip
    assert bp.exit_code == 0, bp.output
    assert mesh_report(read_mesh(tmp_path / "bp.stl")).n_components == 1

    pic = _run("cloud", "render", str(folder))  # the folder's mesh.ply
    assert pic.exit_code == 0, pic.output
    assert "mesh.ply" in pic.output
    import cv2

    img = cv2.imread(str(folder / "render.png"))
    assert img.shape == (600, 800, 3) and np.mean(img < 250) > 0.1
    cloud_pic = _run("cloud", "render", str(folder / "cloud.ply"), "--out", str(tmp_path / "c.png"),
                     "--mode", "height", "--width", "320", "--height", "240", "--azimuth-deg", "20")  # fmt: skip
    assert cloud_pic.exit_code == 0, cloud_pic.output
    assert cv2.imread(str(tmp_path / "c.png")).shape == (240, 320, 3)

    for name in ("m.obj", "m.stl"):
        conv = _run("cloud", "convert", str(folder / "mesh.ply"), str(tmp_path / name))
        assert conv.exit_code == 0, conv.output
        assert read_mesh(tmp_path / name).n_triangles == mesh.n_triangles
    for name in ("c.e57", "c.xyz"):
        conv = _run("cloud", "convert", str(folder), str(tmp_path / name))
        assert conv.exit_code == 0, conv.output
        np.testing.assert_allclose(read_cloud(tmp_path / name).points_mm, read_cloud(folder / "cloud.ply").points_mm,
                                   atol=1e-4)  # fmt: skip
    verts = _run("cloud", "convert", str(tmp_path / "m.obj"), str(tmp_path / "v.ply"))
    assert verts.exit_code == 0 and read_cloud(tmp_path / "v.ply").count == mesh.n_vertices


def test_clear_one_line_errors(tmp_path: Path) -> None:
    folder = _scan_folder(tmp_path)
    to_mesh = _run("cloud", "convert", str(folder / "cloud.ply"), str(tmp_path / "x.obj"))
    assert to_mesh.exit_code == 1 and "lightscan cloud mesh" in to_mesh.output
    bad_suffix = _run("cloud", "convert", str(folder), str(tmp_path / "x.las"))
    assert bad_suffix.exit_code == 1 and ".e57" in bad_suffix.output
    bad_method = _run("cloud", "mesh", str(folder), "--method", "marching")
    assert bad_method.exit_code == 1 and "ball_pivoting" in bad_method.output
    no_out = _run("cloud", "render", str(folder / "cloud.ply"))
    assert no_out.exit_code == 1 and "--out" in no_out.output
    empty = tmp_path / "empty"
    empty.mkdir()
    missing = _run("cloud", "mesh", str(empty))
    assert missing.exit_code == 1 and "cloud.ply" in missing.output and "Traceback" not in missing.output


def test_a_scan_folder_offers_its_fused_cloud_first(tmp_path: Path) -> None:
    folder = _scan_folder(tmp_path)
    plain = read_cloud(folder / "cloud.ply")
    write_ply(folder / "cloud_fused.ply", plain.points_mm[::2], frame="world")
    result = _run("cloud", "convert", str(folder), str(tmp_path / "out.ply"))
    assert result.exit_code == 0, result.output
    assert read_cloud(tmp_path / "out.ply").count == (plain.count + 1) // 2
