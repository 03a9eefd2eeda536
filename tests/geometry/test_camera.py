"""Tests of CameraModel: projection against OpenCV, inverse mappings, rays, files, bad input."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from lightscan._core.errors import InputError, LightscanError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry import CameraModel

SEED = 20240611
# Pixel agreement with cv2.projectPoints: both evaluate the same polynomial in float64 (~1e-13 px at 1000 px).
PROJECT_TOL_PX = 1e-9
# Round trips through the iterative undistortion should be limited by float64 only.
ROUND_TRIP_TOL_PX = 1e-9
# What the current fixed-point undistortion (stopping on a squared step of 1e-14) achieves on this lens.
CURRENT_ROUND_TRIP_TOL_PX = 1e-4
UNIT_NORM_TOL = 1e-12

DISTORTION = np.array([-0.21, 0.06, 0.0012, -0.0009, 0.01])


def _camera(distortion=DISTORTION, skew: float = 0.0) -> CameraModel:
    k = np.array([[800.0, skew, 331.2], [0.0, 795.0, 236.9], [0.0, 0.0, 1.0]])
    return CameraModel(ImageSize(640, 480), k, distortion)


def _points_in_view(camera: CameraModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random points whose undistorted normalized coordinates stay inside the image."""
    half_w = 0.5 * camera.size.width / camera.fx
    half_h = 0.5 * camera.size.height / camera.fy
    z = rng.uniform(200.0, 2000.0, n)
    x = rng.uniform(-half_w, half_w, n) * z
    y = rng.uniform(-half_h, half_h, n) * z
    return np.stack([x, y, z], axis=-1)


def test_project_matches_opencv():
    rng = np.random.default_rng(SEED)
    cam = _camera()
    pts = _points_in_view(cam, 2000, rng)
    ours = cam.project(pts)
    theirs, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.matrix, cam.distortion)
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), rtol=0, atol=PROJECT_TOL_PX)


def test_project_batch_shape_and_behind_is_nan():
    cam = _camera()
    pts = np.zeros((4, 5, 3))
    pts[..., 2] = 500.0
    pts[0, 0, 2] = -10.0
    pts[1, 1, 2] = 0.0
    uv = cam.project(pts)
    assert uv.shape == (4, 5, 2)
    assert np.isnan(uv[0, 0]).all() and np.isnan(uv[1, 1]).all()
    np.testing.assert_allclose(uv[2, 2], [cam.cx, cam.cy], atol=1e-12)


def test_from_fov_centre_projects_to_image_centre():
    cam = CameraModel.from_fov(ImageSize(640, 480), fov_x_rad=0.8)
    np.testing.assert_allclose(cam.project(np.array([0.0, 0.0, 500.0])), [319.5, 239.5], atol=1e-12)
    # The half field of view maps to the left/right image border (pixel edge at -0.5 and W - 0.5).
    edge = np.array([np.tan(0.4) * 500.0, 0.0, 500.0])
    np.testing.assert_allclose(cam.project(edge)[0], 639.5, atol=1e-9)


def _grid(camera: CameraModel, step: int = 7) -> np.ndarray:
    return camera.pixel_grid()[::step, ::step].reshape(-1, 2)


def test_pixel_round_trip_with_distortion_to_float_precision():
    cam = _camera()
    uv = _grid(cam)
    back = cam.normalized_to_pixel(cam.pixel_to_normalized(uv))
    np.testing.assert_allclose(back, uv, rtol=0, atol=ROUND_TRIP_TOL_PX)


def test_pixel_round_trip_with_distortion_current_accuracy():
    cam = _camera(skew=0.7)
    uv = _grid(cam)
    back = cam.normalized_to_pixel(cam.pixel_to_normalized(uv))
    np.testing.assert_allclose(back, uv, rtol=0, atol=CURRENT_ROUND_TRIP_TOL_PX)


def test_pixel_round_trip_without_distortion_is_exact():
    cam = _camera(distortion=np.zeros(5), skew=1.3)
    uv = _grid(cam)
    back = cam.normalized_to_pixel(cam.pixel_to_normalized(uv))
    np.testing.assert_allclose(back, uv, rtol=0, atol=1e-12)


def test_normalized_round_trip_with_distortion():
    rng = np.random.default_rng(SEED)
    cam = _camera()
    xy = rng.uniform(-0.35, 0.35, (500, 2))
    back = cam.pixel_to_normalized(cam.normalized_to_pixel(xy))
    # CURRENT_ROUND_TRIP_TOL_PX expressed in normalized units.
    np.testing.assert_allclose(back, xy, rtol=0, atol=CURRENT_ROUND_TRIP_TOL_PX / cam.fx)


def test_pixel_rays_unit_norm_and_direction():
    cam = _camera()
    rays = cam.pixel_rays()
    assert rays.shape == (480, 640, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=UNIT_NORM_TOL)
    assert np.all(rays[..., 2] > 0)
    # A ray points at the pixel it came from (to the accuracy of the undistortion).
    uv = cam.project(rays * 700.0)
    np.testing.assert_allclose(uv, cam.pixel_grid(), rtol=0, atol=CURRENT_ROUND_TRIP_TOL_PX)


def test_unproject_projects_back_and_has_the_depth():
    rng = np.random.default_rng(SEED)
    cam = _camera()
    uv = _grid(cam, 13)
    depth = rng.uniform(300.0, 900.0, len(uv))
    pts = cam.unproject(uv, depth)
    np.testing.assert_array_equal(pts[:, 2], depth)
    np.testing.assert_allclose(cam.project(pts), uv, rtol=0, atol=CURRENT_ROUND_TRIP_TOL_PX)


def test_undistort_image_points_is_the_pinhole_projection():
    cam = _camera()
    pts = _points_in_view(cam, 300, np.random.default_rng(SEED))
    pinhole = CameraModel(cam.size, cam.matrix).project(pts)
    np.testing.assert_allclose(cam.undistort_image_points(cam.project(pts)), pinhole, atol=CURRENT_ROUND_TRIP_TOL_PX)


def test_contains_uses_pixel_edges():
    cam = _camera()
    uv = np.array([[-0.5, 0.0], [-0.51, 0.0], [639.5, 479.5], [639.6, 10.0], [np.nan, 3.0]])
    np.testing.assert_array_equal(cam.contains(uv), [True, False, True, False, False])


def test_properties():
    cam = _camera(skew=0.5)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (800.0, 795.0, 331.2, 236.9)
    assert cam.has_distortion and not _camera(np.zeros(5)).has_distortion


def test_arrays_are_read_only_copies():
    k = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    cam = CameraModel(ImageSize(640, 480), k)
    k[0, 0] = 1.0
    assert cam.fx == 800.0
    with pytest.raises(ValueError):
        cam.matrix[0, 0] = 5.0


def test_short_distortion_is_padded():
    cam = _camera(distortion=[-0.1, 0.02])
    np.testing.assert_array_equal(cam.distortion, [-0.1, 0.02, 0, 0, 0])


def test_to_dict_from_dict_exact_through_json():
    cam = _camera(skew=0.25)
    data = json.loads(json.dumps(cam.to_dict()))
    back = CameraModel.from_dict(data)
    assert back.size == cam.size
    np.testing.assert_array_equal(back.matrix, cam.matrix)
    np.testing.assert_array_equal(back.distortion, cam.distortion)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"matrix": np.eye(2)}, ShapeError),
        ({"matrix": [[-800.0, 0, 320], [0, 800, 240], [0, 0, 1]]}, InputError),
        ({"matrix": [[800.0, 0, 320], [0, 800, 240], [0, 0, 2]]}, InputError),
        ({"matrix": [[800.0, 0, 320], [3, 800, 240], [0, 0, 1]]}, InputError),
        ({"matrix": [[np.nan, 0, 320], [0, 800, 240], [0, 0, 1]]}, InputError),
        ({"distortion": np.zeros(6)}, InputError),
        ({"distortion": [np.inf, 0, 0, 0, 0]}, InputError),
        ({"size": (640, 480)}, InputError),
    ],
)
def test_bad_construction_raises(kwargs, error):
    args = {"size": ImageSize(640, 480), "matrix": np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])}
    args.update(kwargs)
    with pytest.raises(error):
        CameraModel(**args)


def test_bad_calls_raise():
    cam = _camera()
    with pytest.raises(InputError, match="points_cam"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(InputError, match="uv"):
        cam.pixel_to_normalized(np.zeros((4, 3)))
    with pytest.raises(InputError, match="fov_x_rad"):
        CameraModel.from_fov(ImageSize(64, 48), fov_x_rad=np.pi)
    with pytest.raises(InputError, match="matrix"):
        CameraModel.from_dict({"size": {"width": 4, "height": 4}})


def test_errors_derive_from_the_package_base():
    with pytest.raises(LightscanError):
        CameraModel(ImageSize(4, 4), np.eye(2))
