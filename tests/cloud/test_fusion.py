"""Fusion of several cameras' point maps: the world frame, depth along a camera, concatenation."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.cloud.fusion import depth_along_camera, fuse_pointmaps, grey_colors, pointmap_in_world
from lightscan.geometry.pointmap import PointMap
from lightscan.sim import scaled_rig_model


def _map(points: np.ndarray, valid: np.ndarray, frame: str) -> PointMap:
    p = np.where(valid[..., None], points, np.nan)
    return PointMap(p, valid, frame)


@pytest.fixture(scope="module")
def rig():
    return scaled_rig_model(0.125, n_cameras=2)


def test_camera_frame_map_is_moved_to_the_world(rig) -> None:
    rng = np.random.default_rng(3)
    world = rng.uniform(-50, 50, (4, 5, 3)) + np.array([0.0, 0.0, 500.0])
    valid = rng.random((4, 5)) > 0.3
    in_cam1 = rig.cams_from_world[1].apply(world.reshape(-1, 3)).reshape(world.shape)
    moved = pointmap_in_world(_map(in_cam1, valid, "cam1"), rig, 1)
    assert moved.frame == "world"
    np.testing.assert_allclose(moved.points_mm[valid], world[valid], atol=1e-9)
    assert np.isnan(moved.points_mm[~valid]).all()
    same = _map(world, valid, "world")
    assert pointmap_in_world(same, rig, 1) is same  # already in the world frame
    with pytest.raises(InputError, match="cam1"):
        pointmap_in_world(_map(in_cam1, valid, "cam0"), rig, 1)


def test_depth_along_each_camera(rig) -> None:
    world = np.array([[[0.0, 0.0, 500.0], [10.0, -5.0, 480.0]]])
    valid = np.array([[True, False]])
    pm = _map(world, valid, "world")
    assert depth_along_camera(pm, rig, 0)[0, 0] == pytest.approx(500.0)
    d1 = depth_along_camera(pm, rig, 1)
    assert d1[0, 0] == pytest.approx(rig.cams_from_world[1].apply(world[0, :1])[0, 2])
    assert np.isnan(d1[0, 1])


def test_fuse_concatenates_valid_points_in_order() -> None:
    a = _map(np.arange(12.0).reshape(2, 2, 3), np.array([[True, False], [True, True]]), "world")
    b = _map(-np.arange(6.0).reshape(1, 2, 3), np.array([[False, True]]), "world")
    pts, cols = fuse_pointmaps([a, b])
    np.testing.assert_array_equal(pts, np.concatenate([a.points(), b.points()]))
    assert cols is None and len(pts) == a.count + b.count == 4
    grey = [grey_colors(np.full((2, 2), 255, np.uint8), a.valid), grey_colors(np.zeros((1, 2), np.uint16), b.valid)]
    pts, cols = fuse_pointmaps([a, b], grey)
    assert cols.shape == (4, 3) and cols[:3].min() == 255 and cols[3].max() == 0
    with pytest.raises(InputError, match="world-frame"):
        fuse_pointmaps([a, _map(np.zeros((1, 1, 3)), np.ones((1, 1), bool), "cam1")])
    with pytest.raises(InputError, match=r"colors\[1\]"):
        fuse_pointmaps([a, b], [grey[0], grey[0]])
