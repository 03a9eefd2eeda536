"""Light spot and light stripe triangulation, and plane fitting."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.light_plane import (
    Plane,
    PlaneFit,
    fit_plane,
    projector_column_plane,
    ray_plane_points,
    spot_depth,
    spot_point,
    stripe_points,
)
from lightscan.geometry.pose import Pose

SEED = 31
#: Float64 rounding of the closed forms (mm).
EXACT_MM = 1e-9
#: Noise of the synthetic plane points (mm) and the sampling tolerance of their fitted RMS: the RMS of
#: N = 2000 Gaussian residuals has a relative standard error 1 / sqrt(2 N) = 1.6 %; 5 of them.
NOISE_MM = 0.05
RMS_REL = 5 / math.sqrt(2 * 2000)


def test_spot_matches_the_intersection_of_the_two_rays() -> None:
    rng = np.random.default_rng(SEED)
    b = 120.0
    alpha = rng.uniform(0.3, 1.4, 50)
    beta = rng.uniform(0.3, 1.4, 50)
    p = spot_point(b, alpha, beta)
    # the camera ray from the origin at alpha to the baseline (+x), the light ray from (b, 0, 0) at beta (towards -x)
    cam_dir = np.stack([np.cos(alpha), np.zeros(50), np.sin(alpha)], axis=-1)
    light_dir = np.stack([-np.cos(beta), np.zeros(50), np.sin(beta)], axis=-1)
    s_cam = p[:, 2] / cam_dir[:, 2]
    s_light = p[:, 2] / light_dir[:, 2]
    np.testing.assert_allclose(s_cam[:, None] * cam_dir, p, atol=EXACT_MM)
    np.testing.assert_allclose(np.array([b, 0, 0]) + s_light[:, None] * light_dir, p, atol=EXACT_MM)
    np.testing.assert_allclose(spot_depth(b, alpha, beta), p[:, 2], atol=EXACT_MM)
    assert math.isnan(float(spot_depth(b, 2.0, 1.5)))  # alpha + beta >= pi: the rays diverge
    for bad in (dict(baseline_mm=0.0), dict(alpha_rad=0.0), dict(beta_rad=math.pi)):
        args = {"baseline_mm": b, "alpha_rad": 1.0, "beta_rad": 1.0, **bad}
        with pytest.raises(InputError, match=next(iter(bad))):
            spot_depth(**args)


def test_stripe_points_lie_on_the_plane_and_reproject() -> None:
    camera = CameraModel.from_fov(ImageSize(160, 120), 0.9, distortion=[-0.05, 0, 0, 0, 0])
    light = Plane((0.9, 0.05, 0.3), 60.0)
    rng = np.random.default_rng(SEED)
    uv = rng.uniform([0, 0], [159, 119], (200, 2))
    points = stripe_points(camera, uv, light)
    ok = np.isfinite(points).all(axis=1)
    assert ok.mean() > 0.4
    np.testing.assert_allclose(light.distance_mm(points[ok]), 0.0, atol=EXACT_MM)
    np.testing.assert_allclose(camera.project(points[ok]), uv[ok], atol=1e-6)
    # rays meeting the plane behind the camera give NaN
    assert np.isnan(ray_plane_points(np.array([[0.0, 0.0, 1.0]]), Plane((0, 0, 1.0), -5.0))).all()
    with pytest.raises(ShapeError):
        ray_plane_points(np.zeros((3, 2)), light)


def test_fit_plane_recovers_a_noisy_plane() -> None:
    rng = np.random.default_rng(SEED)
    truth = Plane((0.2, -0.4, 1.0), 500.0)
    n = np.asarray(truth.normal)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    st = rng.uniform(-100, 100, (2000, 2))
    points = truth.offset_mm * n + st[:, :1] * e1 + st[:, 1:] * e2 + rng.normal(0, NOISE_MM, (2000, 1)) * n
    fit = fit_plane(points)
    assert abs(fit.rms_mm / NOISE_MM - 1) <= RMS_REL
    assert fit.n_points == 2000 and fit.max_abs_mm >= fit.rms_mm
    np.testing.assert_allclose(fit.plane.normal, truth.normal, atol=1e-3)
    assert PlaneFit.from_dict(json.loads(json.dumps(fit.to_dict()))) == fit
    with pytest.raises(InputError, match="collinear"):
        fit_plane(np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3.0]]))
    with pytest.raises(InputError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))


def test_plane_transform_and_round_trip() -> None:
    plane = Plane((0.0, 0.0, 2.0), 800.0)
    assert plane.normal == (0.0, 0.0, 1.0) and plane.offset_mm == 400.0
    pose = Pose.from_rvec_tvec([0.1, 0.2, -0.3], [5.0, 6.0, 7.0])
    pts = np.array([[0.0, 0.0, 400.0], [10.0, -3.0, 400.0], [7.0, 2.0, 400.0]])
    np.testing.assert_allclose(plane.transformed(pose).distance_mm(pose.apply(pts)), 0.0, atol=EXACT_MM)
    assert Plane.from_dict(json.loads(json.dumps(plane.to_dict()))) == plane
    with pytest.raises(InputError, match="normal"):
        Plane((0.0, 0.0, 0.0), 1.0)


def test_projector_column_plane_holds_the_column_rays() -> None:
    projector = CameraModel.from_fov(ImageSize(320, 200), 0.7)
    cam_from_proj = Pose.from_rvec_tvec([0.0, -0.15, 0.0], [150.0, 0.0, 0.0])
    u = 123.4
    plane = projector_column_plane(projector, cam_from_proj, u)
    rays = projector.pixel_rays(np.array([[u, v] for v in np.linspace(0, 199, 7)]))
    points = cam_from_proj.apply(rays * 500.0)
    np.testing.assert_allclose(plane.distance_mm(points), 0.0, atol=EXACT_MM)
    np.testing.assert_allclose(plane.distance_mm(cam_from_proj.translation_mm[None]), 0.0, atol=EXACT_MM)
