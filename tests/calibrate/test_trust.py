"""3-D self-check and calibration uncertainty on the virtual rig (synthetic detections, no rendering).

The calibrations here are made from synthetic board observations: the true camera and projector
pixels of every board point (:func:`~lightscan.calibrate.trust.synthetic_board_views`) with
Gaussian noise of ``NOISE_PX``, calibrated by :func:`calibrate_projector_camera` (joint
refinement) — the statistics of the bundle adjustment are then exactly those it assumes.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan.calibrate import trust
from lightscan.calibrate.projector import ParameterCovariance, calibrate_projector_camera
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.sim.board import random_board_poses
from lightscan.sim.default_rig import scaled_rig_model

RIG = scaled_rig_model(0.25)
BOARD = Board("checkerboard", 9, 7, 12.0)
#: Noise of each synthetic image coordinate (px): a good corner detector's.
NOISE_PX = 0.1
#: An injected relative error of 0.1 %.
INJECTED = 1e-3
#: Noiseless data: what float64 and the solver's tolerances leave (µm, ppm).
EXACT_UM = 0.01
EXACT_PPM = 0.01
#: A baseline 0.1 % long scales every triangulated point by exactly 1.001 (the rays do not change);
#: what is left is the undistortion's convergence (ppm).
BASELINE_PPM_TOL = 1.0
#: With a focal error the reconstruction is not a pure similarity (it bends slightly): the
#: similarity scale and the mean relative error of all corner-to-corner lengths differ by
#: a few ppm; allowed (ppm):
SCALE_AGREEMENT_PPM = 20.0
#: Both focal lengths 0.1 % long shrink the scene by about 0.1 %: the board scale errors of the
#: views lie within this of -1000 ppm (ppm).
FOCAL_SCALE_SPREAD_PPM = 200.0
#: Coverage of the 95 % interval (1.96 sigma) over 50 calibrations x 19 lengths: the lengths of one
#: calibration are correlated, so the sampling error is larger than for 950 independent draws.
COVERAGE_K = 1.96
MIN_COVERAGE, MAX_COVERAGE = 0.88, 0.99
#: The RMS of the normalized errors (error / stated sigma) should be 1.
Z_RMS_RANGE = (0.8, 1.25)
N_CALIBRATIONS = 50


def _calibrate(poses, noise_px: float, rng) -> tuple:
    views = trust.synthetic_board_views(RIG, BOARD, poses, noise_px=noise_px, rng=rng)
    cal = calibrate_projector_camera(views, RIG.cameras[0].size, RIG.projector.size, outlier_factor=None)
    return cal, views


@pytest.fixture(scope="module")
def exact():
    return _calibrate(random_board_poses(RIG, BOARD, 6, rng=1), 0.0, 0)


def _focal_scaled(model: CameraModel, factor: float) -> CameraModel:
    k = np.array(model.matrix)
    k[0, 0] *= factor
    k[1, 1] *= factor
    return CameraModel(model.size, k, model.distortion)


def test_exact_calibration_measures_the_board_exactly(exact) -> None:
    cal, views = exact
    check = trust.self_check(cal, views)
    print(f"noiseless: corner RMS {check.corner_rms_um:.2e} µm, scale {check.scale_error_ppm:.2e} ppm")
    assert len(check.views) == len(views)
    assert check.corner_rms_um < EXACT_UM
    assert check.max_abs_scale_error_ppm < EXACT_PPM
    assert check.flatness_rms_um < EXACT_UM


def test_baseline_error_is_reported_as_its_scale(exact) -> None:
    cal, views = exact
    pfc = cal.proj_from_cam
    wrong = dataclasses.replace(cal, proj_from_cam=Pose(pfc.rotation, pfc.translation_mm * (1 + INJECTED)))
    check = trust.self_check(wrong, views)
    scales = [v.scale_error_ppm for v in check.views]
    print(f"baseline +0.1 %: scale errors {np.round(scales, 2)} ppm")
    assert np.allclose(scales, INJECTED * 1e6, atol=BASELINE_PPM_TOL)
    assert check.corner_rms_um > 10  # a rigid fit cannot absorb a scale


def test_focal_error_scale_agrees_with_the_measured_lengths(exact) -> None:
    cal, views = exact
    wrong = dataclasses.replace(
        cal, camera=_focal_scaled(cal.camera, 1 + INJECTED), projector=_focal_scaled(cal.projector, 1 + INJECTED)
    )
    check = trust.self_check(wrong, views)
    for v, b in zip(views, check.views, strict=True):
        pts = trust.triangulate_points(wrong, v.image_points, v.projector_points)
        i, j = np.triu_indices(len(pts), 1)
        true_len = np.linalg.norm(v.object_points[i] - v.object_points[j], axis=1)
        length_error_ppm = 1e6 * float(np.mean(np.linalg.norm(pts[i] - pts[j], axis=1) / true_len - 1))
        print(f"{v.name}: self-check {b.scale_error_ppm:+.1f} ppm, mean length error {length_error_ppm:+.1f} ppm")
        assert abs(b.scale_error_ppm - length_error_ppm) < SCALE_AGREEMENT_PPM
        assert abs(b.scale_error_ppm + INJECTED * 1e6) < FOCAL_SCALE_SPREAD_PPM


def test_check_board_points_definitions() -> None:
    obj = BOARD.object_points()
    pose = Pose.from_rvec_tvec([0.2, -0.1, 0.3], [10.0, -5.0, 400.0])
    s = 1 + 5e-4
    scaled = pose.apply(obj * s)
    b = trust.check_board_points("scaled", obj, scaled)
    assert b.scale_error_ppm == pytest.approx(500.0, abs=1e-6)
    assert b.flatness_rms_um < 1e-6 and b.n_points == len(obj)
    bumped = obj.copy()
    bumped[:, 2] = 0.05 * np.cos(bumped[:, 0] / 20.0)  # a 50 µm waviness
    b2 = trust.check_board_points("bumped", obj, pose.apply(bumped))
    assert 20 < b2.flatness_rms_um < 50 and b2.flatness_pv_um <= 100 + 1e-6
    with pytest.raises(ShapeError, match="points_mm"):
        trust.check_board_points("x", obj, scaled[:, :2])
    nan = np.full_like(scaled, np.nan)
    with pytest.raises(InputError, match="at least 4"):
        trust.check_board_points("x", obj, nan)


def test_length_uncertainty_covers_the_true_length_error() -> None:
    """50 calibrations from 6 random poses each: the stated sigma of 19 box lengths against their true error."""
    gen = np.random.default_rng(7)
    pfc = RIG.proj_from_cam(0)
    z_all = []
    for _ in range(N_CALIBRATIONS):
        cal, views = _calibrate(random_board_poses(RIG, BOARD, 6, rng=gen), NOISE_PX, gen)
        unc = trust.RigUncertainty(cal)
        p, q = trust.box_lengths(*trust.board_volume(cal, views))
        std = unc.length_std_mm(p, q)

        def measured(x: np.ndarray, cal=cal) -> np.ndarray:
            # true pixels of true points (camera frame), triangulated with the calibration
            return trust.triangulate_points(cal, RIG.cameras[0].project(x), RIG.projector.project(pfc.apply(x)))

        err = np.linalg.norm(measured(p) - measured(q), axis=1) - np.linalg.norm(p - q, axis=1)
        z_all.append(err / std)
    z = np.concatenate(z_all)
    coverage = float(np.mean(np.abs(z) <= COVERAGE_K))
    z_rms = float(np.sqrt(np.mean(z**2)))
    print(f"{N_CALIBRATIONS} calibrations: coverage of ±{COVERAGE_K} sigma {coverage:.3f}, RMS(err/sigma) {z_rms:.3f}")
    assert MIN_COVERAGE <= coverage <= MAX_COVERAGE
    assert Z_RMS_RANGE[0] <= z_rms <= Z_RMS_RANGE[1]


def test_point_covariance_and_length_std() -> None:
    gen = np.random.default_rng(3)
    cal, _views = _calibrate(random_board_poses(RIG, BOARD, 6, rng=gen), NOISE_PX, gen)
    unc = trust.RigUncertainty(cal)
    pts = np.array([[0.0, 0.0, 450.0], [30.0, -20.0, 420.0], [-25.0, 15.0, 500.0]])
    cov = unc.point_covariance_mm(pts)
    assert cov.shape == (3, 3, 3)
    assert np.allclose(cov, np.transpose(cov, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(cov) > -1e-15)
    # a length's variance from the joint covariance of its two end points
    jac = unc.point_jacobian(pts[:2])
    u = (pts[0] - pts[1]) / np.linalg.norm(pts[0] - pts[1])
    g = u @ (jac[0] - jac[1])
    assert unc.length_std_mm(pts[0], pts[1]) == pytest.approx(float(np.sqrt(g @ unc.covariance @ g)), rel=1e-9)
    assert np.asarray(unc.length_std_mm(pts[:2], pts[1:])).shape == (2,)
    with pytest.raises(ShapeError, match="points_world"):
        unc.point_covariance_mm(pts[:, :2])
    with pytest.raises(InputError, match="non-zero length"):
        unc.length_std_mm(pts[0], pts[0])
    umap = unc.volume_map(np.array([-30.0, -30.0, 400.0]), np.array([30.0, 30.0, 500.0]), n_slices=2, n_grid=3)
    assert umap.point_std_um.shape == (2, 3, 3) and umap.worst_length_std_um > 0
    # deeper is less certain on this rig
    assert np.median(umap.point_std_um[1]) > np.median(umap.point_std_um[0])


def test_no_covariance_without_the_joint_refinement(exact) -> None:
    cal, views = exact
    separate = dataclasses.replace(cal, covariance=None)
    with pytest.raises(CalibrationError, match="covariance"):
        trust.RigUncertainty(separate)
    report = trust.assess_calibration(separate, views)
    assert report.uncertainty is None and report.notes


def test_covariance_names_and_round_trip(exact) -> None:
    cal, _ = exact
    cov = cal.covariance
    assert cov is not None
    assert cov.names[0] == "projector.fx" and "camera0.fx" in cov.names and cov.names[-1] == "camera0.cam_from_proj.tz"
    back = ParameterCovariance.from_dict(json.loads(json.dumps(cov.to_dict())))
    assert back.names == cov.names and np.array_equal(back.matrix, cov.matrix)
    assert cov.std["camera0.fx"] == pytest.approx(cal.parameter_std["camera"]["fx"], rel=1e-9)


def test_trust_report_json() -> None:
    gen = np.random.default_rng(5)
    noisy, nviews = _calibrate(random_board_poses(RIG, BOARD, 5, rng=gen), NOISE_PX, gen)
    report = trust.assess_calibration(noisy, nviews, board=BOARD, advise=True)
    doc = json.loads(json.dumps(report.to_dict()))
    assert doc["format"] == "lightscan-calibration-trust" and doc["version"] == 1
    assert len(doc["self_check"]["views"]) == len(nviews)
    assert len(doc["advice"]["advised"]) == 3
    titles = [t.title for t in report.tables()]
    assert any("self-check" in t for t in titles) and any("poses to add" in t for t in titles)
