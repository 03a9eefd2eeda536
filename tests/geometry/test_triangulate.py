"""Tests of triangulation: project -> triangulate round trips, noise propagation, masks, errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode import Correspondence
from lightscan.geometry import CameraModel, Pose, RigModel
from lightscan.geometry.triangulate import closest_point_rays, intersect_ray_plane, triangulate

SEED = 1234
# Exact projector coordinates must give the points back to float64 round-off: with ~1 mm/px depth
# sensitivity and ~1e-10 px solver/undistortion residuals, 1e-6 mm leaves a wide margin.
POINT_TOL_MM = 1e-6
RESIDUAL_TOL_MM = 1e-6
# The exact solver must reproject onto the decoded projector column far better than 1e-4 px.
REPROJECT_TOL_PX = 1e-6
# Noise on the projector column (px), and the round-off floor of a comparison of points (mm).
NOISE_SIGMA_PX = 0.05
ROUND_OFF_MM = 1e-9
# Sample standard deviation from ~40k pixels: relative standard error ~ 1 / sqrt(2 N) < 0.5 %.
STD_REL_TOL = 0.03

CAM_DISTORTION = [-0.22, 0.07, 0.0011, -0.0013, 0.01]
PROJ_DISTORTION = [-0.09, 0.04, 0.0021, 0.0009, -0.01]


def _camera() -> CameraModel:
    return CameraModel.from_fov(ImageSize(320, 240), 0.8, distortion=CAM_DISTORTION)


def _projector(distortion=PROJ_DISTORTION) -> CameraModel:
    # A DLP-like projector: principal point low in the image (offset throw), a little skew.
    k = np.array([[430.0, 0.4, 201.3], [0.0, 428.0, 262.0], [0.0, 0.0, 1.0]])
    return CameraModel(ImageSize(400, 300), k, distortion)


def _proj_from_cam() -> Pose:
    # Projector 150 mm to the right of the camera, turned towards the camera's axis.
    return Pose.from_rvec_tvec([0.02, 0.25, 0.01], [-150.0, 5.0, 30.0])


def _rig(projector: CameraModel | None = None) -> RigModel:
    return RigModel.single(_camera(), _projector() if projector is None else projector, _proj_from_cam())


def _exact_rays(camera: CameraModel) -> np.ndarray:
    """Pixel-centre rays (z = 1) from OpenCV's undistortion iterated to convergence (independent oracle)."""
    grid = camera.pixel_grid().reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    xy = cv2.undistortPoints(grid, camera.matrix, camera.distortion, criteria=criteria)
    xy = xy.reshape(camera.size.height, camera.size.width, 2)
    return np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)


def _scene(rig: RigModel, rng_seed: int = SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random depths 400-700 mm per camera pixel; returns (points_cam, uv_proj, inside)."""
    cam = rig.cameras[0]
    depth = np.random.default_rng(rng_seed).uniform(400.0, 700.0, cam.size.shape)
    points = _exact_rays(cam) * depth[..., None]
    uv = rig.projector.project(rig.proj_from_cam().apply(points))
    inside = rig.projector.contains(uv)
    return points, uv, inside


def _corr(uv: np.ndarray, inside: np.ndarray, size: ImageSize, axes: str = "uv") -> Correspondence:
    u = np.where(inside, uv[..., 0], np.nan) if "u" in axes else None
    v = np.where(inside, uv[..., 1], np.nan) if "v" in axes else None
    return Correspondence(u, v, inside.copy(), size)


# -- primitives ------------------------------------------------------------------------


def test_closest_point_rays_known_values():
    points, residual = closest_point_rays([0, 0, 0], [2, 0, 0], [5, 1, -3], [0, 0, 1])
    np.testing.assert_allclose(points, [5.0, 0.5, 0.0], atol=1e-12)
    assert residual == pytest.approx(1.0, abs=1e-12)


def test_closest_point_rays_intersecting_and_batched():
    rng = np.random.default_rng(SEED)
    target = rng.uniform(-100, 100, (5, 7, 3))
    oa, ob = rng.uniform(-10, 10, (5, 7, 3)), rng.uniform(-10, 10, (5, 7, 3))
    points, residual = closest_point_rays(oa, target - oa, ob, 3.0 * (target - ob))
    assert points.shape == (5, 7, 3) and residual.shape == (5, 7)
    np.testing.assert_allclose(points, target, atol=1e-9)
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)


def test_closest_point_rays_parallel_is_nan():
    points, residual = closest_point_rays(
        [[0, 0, 0], [0, 0, 0]], [[0, 0, 1], [0, 0, 1]], [1, 0, 0], [[0, 0, 2], [0, 0, 0]]
    )
    assert np.isnan(points).all() and np.isnan(residual).all()


def test_intersect_ray_plane():
    o = np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 2, 3]])
    d = np.array([[0.0, 0, 1], [1, 0, 0], [0, 0, -1], [1, 1, 1]])
    # plane z = 10 for all; third ray points away, second is parallel.
    p = intersect_ray_plane(o, d, [0, 0, 2.0], 20.0)
    np.testing.assert_allclose(p[0], [0, 0, 10], atol=1e-12)
    assert np.isnan(p[1]).all() and np.isnan(p[2]).all()
    np.testing.assert_allclose(p[3], [8, 9, 10], atol=1e-12)


def test_primitives_reject_bad_shapes():
    with pytest.raises(ShapeError, match="dirs_a"):
        closest_point_rays(np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3))
    with pytest.raises(ShapeError, match="plane_normals"):
        intersect_ray_plane(np.zeros(3), np.ones(3), np.ones((2, 4)), 1.0)


# -- round trips -----------------------------------------------------------------------


@pytest.mark.parametrize("method", ["u", "v", "uv"])
def test_round_trip_with_distortion_on_both_devices(method):
    rig = _rig()
    points, uv, inside = _scene(rig)
    assert inside.mean() > 0.5
    pm = triangulate(_corr(uv, inside, rig.projector.size), rig, method=method)
    assert pm.frame == "world"
    np.testing.assert_array_equal(pm.valid, inside)
    err = np.linalg.norm(pm.points_mm[inside] - points[inside], axis=-1)
    assert err.max() < POINT_TOL_MM
    assert np.isnan(pm.points_mm[~inside]).all()
    if method == "uv":
        assert np.nanmax(pm.residual_mm) < RESIDUAL_TOL_MM
    else:
        assert pm.residual_mm is None


@pytest.mark.parametrize("axis", [0, 1])
def test_exact_solution_reprojects_onto_the_decoded_coordinate(axis):
    rig = _rig()
    _, uv, inside = _scene(rig, SEED + 1)
    pm = triangulate(_corr(uv, inside, rig.projector.size, "uv"[axis]), rig)
    back = rig.projector.project(rig.proj_from_cam().apply(pm.points()))
    assert np.abs(back[:, axis] - uv[inside][:, axis]).max() < REPROJECT_TOL_PX


def test_auto_picks_uv_when_both_are_decoded():
    rig = _rig()
    _, uv, inside = _scene(rig)
    assert triangulate(_corr(uv, inside, rig.projector.size), rig).residual_mm is not None
    assert triangulate(_corr(uv, inside, rig.projector.size, "v"), rig).residual_mm is None


def test_without_projector_distortion_ignore_equals_exact():
    rig = _rig(_projector(np.zeros(5)))
    points, uv, inside = _scene(rig)
    corr = _corr(uv, inside, rig.projector.size, "u")
    exact = triangulate(corr, rig, projector_distortion="exact")
    ignore = triangulate(corr, rig, projector_distortion="ignore")
    np.testing.assert_array_equal(exact.points_mm, ignore.points_mm)
    assert np.abs(exact.points_mm[inside] - points[inside]).max() < POINT_TOL_MM


def test_ignore_is_exact_only_on_the_principal_row():
    rig = _rig()
    points, uv, inside = _scene(rig)
    pm = triangulate(_corr(uv, inside, rig.projector.size, "u"), rig, projector_distortion="ignore")
    err = np.linalg.norm(pm.points_mm - points, axis=-1)
    near_row = inside & (np.abs(uv[..., 1] - rig.projector.cy) < 0.5)
    far = inside & (np.abs(uv[..., 1] - rig.projector.cy) > 100)
    assert near_row.sum() > 50 and far.sum() > 50
    # Distortion bends the column: ignoring it costs millimetres far from the principal row, nothing on it.
    assert np.median(err[far]) > 1.0
    assert np.median(err[far]) > 100 * np.median(err[near_row])


def test_world_frame_and_second_camera():
    cam, proj = _camera(), _projector()
    cam1_from_world = Pose.from_rvec_tvec([0.1, -0.3, 0.05], [20.0, -40.0, 300.0])
    proj_from_world = _proj_from_cam() @ cam1_from_world
    other = CameraModel.from_fov(ImageSize(64, 48), 0.5)
    rig = RigModel(proj, (other, cam), proj_from_world, (Pose.identity(), cam1_from_world))
    single = RigModel.single(cam, proj, _proj_from_cam())
    points_cam, uv, inside = _scene(single)
    pm = triangulate(_corr(uv, inside, proj.size), rig, camera_index=1)
    expected = cam1_from_world.inverse().apply(points_cam)
    assert np.linalg.norm(pm.points_mm[inside] - expected[inside], axis=-1).max() < POINT_TOL_MM
    with pytest.raises(CalibrationError):
        triangulate(_corr(uv, inside, proj.size), rig, camera_index=0)


# -- noise -----------------------------------------------------------------------------


def test_noise_on_u_propagates_to_first_order():
    rig = _rig(_projector(np.zeros(5)))
    points, uv, inside = _scene(rig)
    rng = np.random.default_rng(SEED + 5)
    du = rng.normal(0.0, NOISE_SIGMA_PX, uv.shape[:2])
    noisy = uv.copy()
    noisy[..., 0] += du
    pm = triangulate(_corr(noisy, inside, rig.projector.size, "u"), rig)
    ok = pm.valid
    assert ok.sum() > 0.99 * inside.sum()

    # First order: lam(u) = -(n.t)/(n.a) with n = K[0] - u K[2], a = R d  =>  dlam/du = (t_z n.a - n.t a_z)/(n.a)^2.
    pose = rig.proj_from_cam()
    k = rig.projector.matrix
    rays = points[ok] / np.linalg.norm(points[ok], axis=-1, keepdims=True)
    a = rays @ pose.rotation.T
    t = pose.translation_mm
    n = k[0][None, :] - uv[ok][:, 0:1] * k[2][None, :]
    na, nt = np.einsum("ij,ij->i", n, a), n @ t
    dlam_du = (t[2] * na - nt * a[:, 2]) / na**2
    predicted = points[ok] + (dlam_du * du[ok])[:, None] * rays
    deviation = np.linalg.norm(pm.points_mm[ok] - predicted, axis=-1)
    # lam(u) is a Moebius function: lam'' = 2 a_z lam' / (n.a); the deviation from the first-order
    # prediction must be the second-order term |lam''| du^2 / 2 (bounded here by twice that).
    second_order = np.abs(2 * a[:, 2] * dlam_du / na) * du[ok] ** 2 / 2
    assert np.all(deviation <= 2 * second_order + ROUND_OFF_MM)
    assert np.median(deviation / second_order) == pytest.approx(1.0, rel=0.05)
    # And statistically: the depth error has the propagated standard deviation.
    dz = pm.points_mm[ok][:, 2] - points[ok][:, 2]
    sigma_z = NOISE_SIGMA_PX * np.sqrt(np.mean((dlam_du * rays[:, 2]) ** 2))
    assert np.std(dz) == pytest.approx(sigma_z, rel=STD_REL_TOL)


def test_uv_residual_and_max_residual_mask():
    rig = _rig()
    _, uv, inside = _scene(rig)
    rng = np.random.default_rng(SEED + 6)
    noisy = uv + rng.normal(0.0, NOISE_SIGMA_PX, uv.shape)
    corr = _corr(noisy, inside, rig.projector.size)
    full = triangulate(corr, rig)
    res = full.residual_mm
    assert np.isfinite(res[inside]).all() and np.isnan(res[~inside]).all()
    # Noise of 0.05 px at ~0.5 mm per px gives residuals of a few hundredths of a mm.
    assert 1e-3 < np.median(res[inside]) < 0.1
    limit = float(np.median(res[inside]))
    cut = triangulate(corr, rig, max_residual_mm=limit)
    np.testing.assert_array_equal(cut.valid, inside & (res <= limit))
    np.testing.assert_array_equal(cut.residual_mm, res)
    assert np.isnan(cut.points_mm[inside & (res > limit)]).all()


# -- masks -----------------------------------------------------------------------------


def test_invalid_and_nan_pixels_are_masked():
    rig = _rig()
    _, uv, inside = _scene(rig)
    corr = _corr(uv, inside, rig.projector.size)
    valid = corr.valid.copy()
    valid[100:110, 150:170] = False
    u = corr.u_proj.copy()
    u[50, 60:80] = np.nan  # decoded as valid but not finite
    corr = Correspondence(u, corr.v_proj, valid, corr.projector_size)
    for method in ("u", "uv"):
        pm = triangulate(corr, rig, method=method)
        assert not pm.valid[100:110, 150:170].any() and not pm.valid[50, 60:80].any()
        assert np.isnan(pm.points_mm[~pm.valid]).all()
    # Row-only triangulation does not need u.
    assert triangulate(corr, rig, method="v").valid[50, 60:80].all()


def test_points_behind_the_camera_are_masked():
    rig = _rig()
    points, _, _ = _scene(rig)
    # Coordinates of the mirror points -0.05 X: on each pixel's line, but behind the camera.
    mirror_proj = rig.proj_from_cam().apply(-0.05 * points)
    in_front_of_projector = mirror_proj[..., 2] > 1.0
    uv = rig.projector.project(mirror_proj)
    usable = in_front_of_projector & np.isfinite(uv).all(axis=-1)
    assert usable.sum() > 1000
    corr = Correspondence(
        np.where(usable, uv[..., 0], np.nan), np.where(usable, uv[..., 1], np.nan), usable, rig.projector.size
    )
    for method in ("u", "v", "uv"):
        assert triangulate(corr, rig, method=method).count == 0


def test_points_behind_the_projector_are_masked():
    cam = _camera()
    proj = _projector(np.zeros(5))
    # The projector stands 300 mm in front of the camera, facing the same way: the scene is behind it.
    rig = RigModel.single(cam, proj, Pose(np.eye(3), [-100.0, 0.0, -300.0]))
    depth = np.full(cam.size.shape, 200.0)
    points = _exact_rays(cam) * depth[..., None]
    y = rig.proj_from_cam().apply(points)
    assert (y[..., 2] < 0).all()
    uv = proj.normalized_to_pixel(y[..., :2] / y[..., 2:])  # the pixels whose lines pass through the points
    valid = np.ones(cam.size.shape, dtype=bool)
    corr = Correspondence(uv[..., 0], uv[..., 1], valid, proj.size)
    for method in ("u", "v", "uv"):
        assert triangulate(corr, rig, method=method).count == 0


# -- errors ----------------------------------------------------------------------------


def test_wrong_capture_size_raises_calibration_error():
    rig = _rig()
    shape = (120, 160)
    corr = Correspondence(np.zeros(shape), None, np.ones(shape, dtype=bool), rig.projector.size)
    with pytest.raises(CalibrationError, match="320x240"):
        triangulate(corr, rig)


def test_wrong_projector_size_raises_calibration_error():
    rig = _rig()
    shape = rig.cameras[0].size.shape
    corr = Correspondence(np.zeros(shape), None, np.ones(shape, dtype=bool), ImageSize(800, 600))
    with pytest.raises(CalibrationError, match="projector"):
        triangulate(corr, rig)


def test_bad_method_and_options_raise_input_error():
    rig = _rig()
    shape = rig.cameras[0].size.shape
    corr_u = Correspondence(np.zeros(shape), None, np.ones(shape, dtype=bool), rig.projector.size)
    with pytest.raises(InputError, match=r"'auto', 'u'.*got 'uv'"):
        triangulate(corr_u, rig, method="uv")
    with pytest.raises(InputError, match="got 'v'"):
        triangulate(corr_u, rig, method="v")
    with pytest.raises(InputError, match="method"):
        triangulate(corr_u, rig, method="plane")
    with pytest.raises(InputError, match="max_residual_mm"):
        triangulate(corr_u, rig, max_residual_mm=0.1)
    with pytest.raises(InputError, match="projector_distortion"):
        triangulate(corr_u, rig, projector_distortion="approx")
    corr_uv = Correspondence(np.zeros(shape), np.zeros(shape), np.ones(shape, dtype=bool), rig.projector.size)
    with pytest.raises(InputError, match="max_residual_mm"):
        triangulate(corr_uv, rig, max_residual_mm=-1.0)
    with pytest.raises(InputError, match="camera index"):
        triangulate(corr_uv, rig, camera_index=3)
    with pytest.raises(InputError, match="corr"):
        triangulate(np.zeros(shape), rig)


# -- real data -------------------------------------------------------------------------


@pytest.mark.realdata
def test_rebuilds_the_slstudio_reference_cloud_from_its_planes():
    """SLStudio's skull cloud: pinhole rays at the sub-pixel edge positions against the column planes."""
    from pathlib import Path

    from lightscan.calibrate import load_rig_calibration

    root = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "slstudio"
    calib_file, cloud = root / "calibration" / "calibration.xml", root / "skull_gray" / "pointCloud.mat"
    if not (calib_file.is_file() and cloud.is_file()):
        pytest.skip(f"SLStudio example data not found under {root}")
    scipy_io = pytest.importorskip("scipy.io")
    xyz = scipy_io.loadmat(str(cloud))["xyz"]
    points = xyz[np.isfinite(xyz).all(axis=-1)]
    calib = load_rig_calibration(calib_file)
    cam, proj, pose = calib.model.cameras[0], calib.model.projector, calib.model.proj_from_cam()
    pin_cam, pin_proj = CameraModel(cam.size, cam.matrix), CameraModel(proj.size, proj.matrix)
    uv_cam = pin_cam.project(points)  # SLStudio's sub-pixel edge positions in its undistorted images
    u_proj = np.round((pin_proj.project(pose.apply(points))[:, 0] - 1.5) / 2) * 2 + 1.5
    rays = np.concatenate([pin_cam.pixel_to_normalized(uv_cam), np.ones((len(points), 1))], axis=-1)
    k = proj.matrix
    normals_proj = k[0][None, :] - u_proj[:, None] * k[2][None, :]
    rebuilt = intersect_ray_plane(
        np.zeros(3), rays, normals_proj @ pose.rotation, -(normals_proj @ pose.translation_mm)
    )
    # float32 arithmetic in SLStudio: 1e-5 px on the column at ~0.3 mm/px, plus ~1e-7 relative of 500 mm.
    assert np.abs(rebuilt - points).max() < 1e-4
