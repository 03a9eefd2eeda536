"""Tests of Pose: inverse, composition, application, OpenCV rotation vectors, look_at, files, bad input."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry import CameraModel, Pose

SEED = 7
# Composition and inversion round off at a few ulps of the translation (hundreds of mm).
POSE_TOL_MM = 1e-11
ROT_TOL = 1e-13


def _random_pose(rng: np.random.Generator) -> Pose:
    return Pose.from_rvec_tvec(rng.normal(0, 1.0, 3), rng.uniform(-500, 500, 3))


def test_inverse_is_the_inverse():
    rng = np.random.default_rng(SEED)
    pose = _random_pose(rng)
    ident = pose @ pose.inverse()
    np.testing.assert_allclose(ident.rotation, np.eye(3), atol=ROT_TOL)
    np.testing.assert_allclose(ident.translation_mm, 0.0, atol=POSE_TOL_MM)
    pts = rng.uniform(-1000, 1000, (50, 3))
    np.testing.assert_allclose(pose.inverse().apply(pose.apply(pts)), pts, atol=POSE_TOL_MM)


def test_compose_is_apply_in_sequence():
    rng = np.random.default_rng(SEED + 1)
    a_from_b, b_from_c = _random_pose(rng), _random_pose(rng)
    pts = rng.uniform(-1000, 1000, (4, 6, 3))
    np.testing.assert_allclose((a_from_b @ b_from_c).apply(pts), a_from_b.apply(b_from_c.apply(pts)), atol=POSE_TOL_MM)
    np.testing.assert_allclose((a_from_b @ b_from_c).matrix, a_from_b.matrix @ b_from_c.matrix, atol=POSE_TOL_MM)


def test_apply_and_apply_direction():
    pose = Pose.from_rvec_tvec([0.0, 0.0, np.pi / 2], [10.0, 20.0, 30.0])
    np.testing.assert_allclose(pose.apply([1.0, 0.0, 0.0]), [10.0, 21.0, 30.0], atol=1e-12)
    np.testing.assert_allclose(pose.apply_direction([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(pose.center_mm, [10.0, 20.0, 30.0])


def test_rvec_round_trip_and_opencv_agreement():
    rng = np.random.default_rng(SEED + 2)
    rvec = rng.normal(0, 0.8, 3)
    pose = Pose.from_rvec_tvec(rvec, [1.0, 2.0, 3.0])
    expected, _ = cv2.Rodrigues(rvec)
    np.testing.assert_allclose(pose.rotation, expected, atol=ROT_TOL)
    np.testing.assert_allclose(pose.rvec, rvec, atol=1e-12)


def test_look_at_axes():
    eye = np.array([100.0, -50.0, -400.0])
    target = np.array([0.0, 0.0, 300.0])
    world_from_cam = Pose.look_at(eye, target)
    r = world_from_cam.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=ROT_TOL)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    forward = (target - eye) / np.linalg.norm(target - eye)
    np.testing.assert_allclose(world_from_cam.apply_direction([0, 0, 1.0]), forward, atol=1e-12)
    np.testing.assert_array_equal(world_from_cam.center_mm, eye)
    # The target lands on the principal point; the world "up" (default -y) appears at the top of the image.
    cam = CameraModel.from_fov(ImageSize(64, 48), 0.8)
    cam_from_world = world_from_cam.inverse()
    np.testing.assert_allclose(cam.project(cam_from_world.apply(target)), [cam.cx, cam.cy], atol=1e-9)
    above = cam.project(cam_from_world.apply(target + np.array([0.0, -10.0, 0.0])))
    assert above[1] < cam.cy
    # The camera x axis is horizontal in the world (perpendicular to up).
    assert abs(world_from_cam.apply_direction([1.0, 0, 0]) @ np.array([0.0, -1.0, 0.0])) < 1e-12


def test_look_at_custom_up():
    world_from_cam = Pose.look_at([0, 0, 0], [0, 0, 100], up=(1.0, 0, 0))
    # Up = +x appears at the top of the image: camera -y is world +x.
    np.testing.assert_allclose(world_from_cam.apply_direction([0, -1.0, 0]), [1.0, 0, 0], atol=1e-12)


def test_matrix_is_homogeneous():
    pose = _random_pose(np.random.default_rng(SEED + 3))
    m = pose.matrix
    assert m.shape == (4, 4)
    np.testing.assert_array_equal(m[3], [0, 0, 0, 1])
    p = np.array([3.0, -4.0, 5.0])
    np.testing.assert_allclose((m @ np.append(p, 1.0))[:3], pose.apply(p), atol=POSE_TOL_MM)


def test_to_dict_from_dict_exact_through_json():
    pose = _random_pose(np.random.default_rng(SEED + 4))
    back = Pose.from_dict(json.loads(json.dumps(pose.to_dict())))
    np.testing.assert_array_equal(back.rotation, pose.rotation)
    np.testing.assert_array_equal(back.translation_mm, pose.translation_mm)


def test_float32_rotation_is_accepted():
    # Calibration files often store rotations in float32 (orthonormal to ~1e-7).
    r = Pose.from_rvec_tvec([0.1, -0.2, 0.3], [0, 0, 0]).rotation.astype(np.float32)
    pose = Pose(r, [0, 0, 0])
    np.testing.assert_array_equal(pose.rotation, r.astype(np.float64))


def test_arrays_are_read_only():
    pose = Pose()
    with pytest.raises(ValueError):
        pose.rotation[0, 0] = 2.0
    with pytest.raises(ValueError):
        pose.translation_mm[0] = 2.0


@pytest.mark.parametrize(
    ("rotation", "translation", "error"),
    [
        (np.eye(2), np.zeros(3), ShapeError),
        (np.eye(3), np.zeros(4), ShapeError),
        (np.diag([1.0, 1.0, -1.0]), np.zeros(3), InputError),
        (np.eye(3) * 1.01, np.zeros(3), InputError),
        (np.full((3, 3), np.nan), np.zeros(3), InputError),
        (np.eye(3), [0.0, np.inf, 0.0], InputError),
    ],
)
def test_bad_construction_raises(rotation, translation, error):
    with pytest.raises(error):
        Pose(rotation, translation)


def test_bad_calls_raise():
    pose = Pose()
    with pytest.raises(InputError, match="points"):
        pose.apply(np.zeros((3, 2)))
    with pytest.raises(InputError, match="directions"):
        pose.apply_direction(np.zeros(4))
    with pytest.raises(InputError, match="differ"):
        Pose.look_at([1.0, 2, 3], [1.0, 2, 3])
    with pytest.raises(InputError, match="parallel"):
        Pose.look_at([0, 0, 0], [0, 10.0, 0])
    with pytest.raises(InputError, match="translation_mm"):
        Pose.from_dict({"rotation": np.eye(3).tolist()})


def test_matmul_with_non_pose_is_type_error():
    with pytest.raises(TypeError):
        Pose() @ 3
