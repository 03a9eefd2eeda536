"""Headless pictures: what a rendered mesh or cloud shows, where, how it is shaded and scaled."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import InputError, OutputExistsError
from lightscan.cloud.io import MeshData, PointCloudData
from lightscan.cloud.render import render_cloud, render_mesh, save_png

W, H = 200, 150
#: Picture margin of the renderer (each side, fraction of the size).
MARGIN = 0.06
#: One pixel of rasterization slack on each edge.
EDGE_PX = 1.5


def _square(tilt: float = 0.0, colours: bool = False) -> MeshData:
    """A 40 x 40 mm square at 500 mm facing the camera (optionally tilted about y, radians)."""
    u, v = np.meshgrid(np.linspace(-20, 20, 11), np.linspace(-20, 20, 11))
    x, z = u.ravel() * np.cos(tilt), 500.0 + u.ravel() * np.sin(tilt)
    verts = np.column_stack([x, v.ravel(), z])
    idx = np.arange(u.size).reshape(u.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tri = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    col = None
    if colours:
        col = np.zeros((u.size, 3), np.uint8)
        col[:, 0] = np.where(u.ravel() < 0, 255, 0)  # left half red, right half blue
        col[:, 2] = np.where(u.ravel() < 0, 0, 255)
    return MeshData(verts, tri, colors=col)


def _foreground(img: np.ndarray) -> np.ndarray:
    return np.any(img != 255, axis=-1)


def test_square_fills_the_picture_but_the_margin() -> None:
    img = render_mesh(_square(), width=W, height=H, scale_bar=False)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    rows, cols = np.nonzero(_foreground(img))
    # The square is as high as the picture allows: (1 - 2 margin) * H, centred.
    side = (1 - 2 * MARGIN) * H
    assert abs((rows.max() - rows.min() + 1) - side) <= 2 * EDGE_PX
    assert abs((cols.max() - cols.min() + 1) - side) <= 2 * EDGE_PX
    assert abs(0.5 * (cols.min() + cols.max()) - (W - 1) / 2) <= EDGE_PX
    # Flat and facing the viewer: one grey everywhere.
    inner = img[rows.min() + 2 : rows.max() - 1, cols.min() + 2 : cols.max() - 1, 0]
    assert inner.max() - inner.min() <= 1


def test_lambert_shading_darkens_a_tilted_face() -> None:
    facing = render_mesh(_square(), width=W, height=H, scale_bar=False)
    tilted = render_mesh(_square(tilt=np.deg2rad(60)), width=W, height=H, scale_bar=False)
    assert tilted[_foreground(tilted)][:, 0].mean() < facing[_foreground(facing)][:, 0].mean()


def test_colour_mode_keeps_left_and_right() -> None:
    img = render_mesh(_square(colours=True), mode="colour", width=W, height=H, scale_bar=False)
    fg = _foreground(img)
    rows, cols = np.nonzero(fg)
    left = img[rows.mean().astype(int), cols.min() + 5]
    right = img[rows.mean().astype(int), cols.max() - 5]
    assert left[0] > 150 and left[2] < 50
    assert right[2] > 150 and right[0] < 50


def test_nearer_surface_hides_the_farther_one() -> None:
    near, far = _square(colours=True), _square()
    far_v = far.vertices_mm + np.array([0.0, 0.0, 50.0])
    both = MeshData(
        np.concatenate([far_v, near.vertices_mm]),
        np.concatenate([far.triangles, near.triangles + far.n_vertices]),
        colors=np.concatenate([np.full((far.n_vertices, 3), 0, np.uint8), near.colors]),
    )
    img = render_mesh(both, mode="colour", width=W, height=H, scale_bar=False)
    fg = img[_foreground(img)]
    assert np.mean(fg.max(axis=1) > 100) > 0.97  # the red/blue near square, not the black far one


def test_height_mode_colours_near_differently_from_far() -> None:
    img = render_mesh(_square(tilt=np.deg2rad(45)), mode="height", width=W, height=H, scale_bar=False)
    rows, cols = np.nonzero(_foreground(img))
    r = int(rows.mean())
    near, far = img[r, cols.min() + 3].astype(int), img[r, cols.max() - 3].astype(int)
    assert near[0] > near[2] and far[2] > far[0]  # turbo: near red, far blue


def test_scale_bar_is_drawn_only_when_asked() -> None:
    plain = render_mesh(_square(), width=W, height=H, scale_bar=False)
    bar = render_mesh(_square(), width=W, height=H)
    assert np.any(bar != plain)
    assert np.all(bar[: H // 2] == plain[: H // 2])  # bottom left only


def test_cloud_render_covers_the_surface() -> None:
    u, v = np.meshgrid(np.linspace(-20, 20, 81), np.linspace(-20, 20, 81))
    cloud = PointCloudData(np.column_stack([u.ravel(), v.ravel(), np.full(u.size, 500.0)]))
    img = render_cloud(cloud, width=W, height=H, scale_bar=False)
    rows, cols = np.nonzero(_foreground(img))
    box = _foreground(img)[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    assert box.mean() > 0.99  # the splats close the surface


def test_save_png_round_trip_and_no_overwrite(tmp_path: Path) -> None:
    import cv2

    img = render_mesh(_square(colours=True), mode="colour", width=W, height=H)
    out = save_png(tmp_path / "m.png", img)
    np.testing.assert_array_equal(cv2.imread(str(out))[:, :, ::-1], img)
    with pytest.raises(OutputExistsError):
        save_png(out, img)
    with pytest.raises(InputError, match="png"):
        save_png(tmp_path / "m.jpg", img)


def test_bad_inputs() -> None:
    with pytest.raises(InputError, match="mode"):
        render_mesh(_square(), mode="xray")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="width"):
        render_mesh(_square(), width=3)
    with pytest.raises(InputError, match="at least one triangle"):
        render_mesh(MeshData(np.zeros((3, 3)), np.empty((0, 3), np.int64)))
    with pytest.raises(InputError, match="azimuth_rad"):
        render_cloud(PointCloudData(np.zeros((4, 3))), azimuth_rad=float("nan"))


def test_readme_picture_is_small() -> None:
    picture = Path(__file__).resolve().parents[2] / "docs" / "images" / "skull_mesh.png"
    assert picture.stat().st_size < 400_000
