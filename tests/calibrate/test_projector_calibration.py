"""Projector calibration as an inverse camera and the joint refinement, against the virtual rig's truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan.calibrate.camera import LensModel
from lightscan.calibrate.projector import (
    JointObservation,
    ProjectorView,
    calibrate_projector_camera,
    joint_refine,
    projector_corners,
)
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.calibrate.workflow import CalibrationOptions, collect_projector_views, truth_comparison
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.patterns.phase_shift import PhaseCueCodec, PhaseCueParams
from lightscan.sim import scaled_rig_model
from lightscan.sim.board import random_board_poses, render_calibration_captures

BOARD = Board("checkerboard", 9, 7, 12.0)
N_VIEWS = 8
# The requirements on the virtual rig.
MAX_FOCAL_REL_ERROR = 1e-3
MAX_PRINCIPAL_POINT_ERROR_PX = 1.0
MAX_BASELINE_REL_ERROR = 1e-3
MAX_ROTATION_ERROR_DEG = 0.05
#: Reprojection RMS vs the measured RMS error of the inputs (corner detection against the true
#: pixels): a least-squares fit leaves sqrt(1 - p/n) ~ 0.95 of the noise; allow 0.75 .. 1.25.
RMS_RATIO_RANGE = (0.75, 1.25)
#: Projector coordinates read at the corners from 4-step phase maps (pitch 40 px): a few hundredths.
MAX_PROJECTOR_CORNER_RMS_PX = 0.05


@pytest.fixture(scope="module")
def virtual():
    rig = scaled_rig_model(0.5)
    codec = PhaseCueCodec(PhaseCueParams(rig.projector.size, axes="uv", n_steps=4, n_periods=16))
    poses = random_board_poses(rig, BOARD, N_VIEWS, rng=10)
    captures = render_calibration_captures(rig, BOARD, poses, codec, rng=11)
    options = CalibrationOptions(board=BOARD)
    views, not_used, size = collect_projector_views([(v.name, v.stacks[0]) for v in captures.views], codec, options)
    truth = {v.name: v for v in captures.views}
    result = calibrate_projector_camera(views, size, rig.projector.size)
    return rig, codec, captures, views, truth, result, not_used


def _input_errors(views, truth):
    det, prj = [], []
    for v in views:
        t_img, t_prj = truth[v.name].image_points[0], truth[v.name].projector_points
        if np.abs(v.image_points - t_img).max() > 1:
            t_img, t_prj = t_img[::-1], t_prj[::-1]
        det.append(v.image_points - t_img)
        prj.append((v.projector_points - t_prj)[v.projector_valid])
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1))))  # noqa: E731
    return rms(det), rms(prj)


def test_projector_corners_match_truth(virtual) -> None:
    _rig, codec, captures, views, truth, _res, not_used = virtual
    assert not not_used and len(views) == N_VIEWS
    det_rms, prj_rms = _input_errors(views, truth)
    print(f"corner detection RMS {det_rms:.4f} px, projector corners RMS {prj_rms:.4f} px")
    assert prj_rms < MAX_PROJECTOR_CORNER_RMS_PX
    assert all(v.projector_valid.all() for v in views)
    # the (possibly patented) local homography is offered and works, but is not the default
    v0 = captures.views[0]
    corr = codec.decode(v0.stacks[0])
    hom = projector_corners(corr, views[0].image_points, method="local_homography")
    poly = projector_corners(corr, views[0].image_points)
    assert hom.valid.all() and np.abs(hom.points - poly.points).max() < 0.3


def test_virtual_rig_is_recovered(virtual) -> None:
    rig, _codec, _c, _views, _truth, res, _ = virtual
    cmp = truth_comparison(res, rig)
    print({k: f"{v:.3g}" for k, v in cmp.items()})
    for key in ("camera_fx", "camera_fy", "projector_fx", "projector_fy"):
        assert abs(cmp[f"{key}_rel_error"]) < MAX_FOCAL_REL_ERROR
    for key in ("camera_cx", "camera_cy", "projector_cx", "projector_cy"):
        assert abs(cmp[f"{key}_error_px"]) < MAX_PRINCIPAL_POINT_ERROR_PX
    assert abs(cmp["baseline_rel_error"]) < MAX_BASELINE_REL_ERROR
    assert cmp["rotation_error_deg"] < MAX_ROTATION_ERROR_DEG
    assert res.joint and not res.rejected


def test_reprojection_errors_match_the_corner_noise(virtual) -> None:
    _rig, _codec, _c, views, truth, res, _ = virtual
    det_rms, prj_rms = _input_errors(views, truth)
    cam_ratio, prj_ratio = res.camera_rms_px / det_rms, res.projector_rms_px / prj_rms
    print(f"camera RMS {res.camera_rms_px:.4f} / noise {det_rms:.4f} = {cam_ratio:.3f}; "
          f"projector RMS {res.projector_rms_px:.4f} / noise {prj_rms:.4f} = {prj_ratio:.3f}")  # fmt: skip
    assert RMS_RATIO_RANGE[0] < cam_ratio < RMS_RATIO_RANGE[1]
    assert RMS_RATIO_RANGE[0] < prj_ratio < RMS_RATIO_RANGE[1]
    assert len(res.views) == N_VIEWS and res.stereo_rms_px > 0


def test_separate_calibration_and_files(virtual, tmp_path: Path) -> None:
    rig, _codec, _c, views, _truth, res, _ = virtual
    sep = calibrate_projector_camera(views, rig.cameras[0].size, rig.projector.size, joint=False)
    assert not sep.joint and sep.stereo_rms_px >= res.stereo_rms_px - 1e-9  # the joint fit is never worse
    from lightscan.calibrate.rig_file import save_rig_calibration

    path = save_rig_calibration(tmp_path / "rig.json", res.to_rig_calibration("test"))
    back = load_rig_calibration(path)
    assert back == res.to_rig_calibration("test")
    assert back.model.proj_from_cam(0).translation_mm == pytest.approx(res.proj_from_cam.translation_mm)
    assert res.to_dict()["baseline_mm"] == pytest.approx(res.baseline_mm)


def test_joint_refine_converges_from_a_perturbed_start() -> None:
    """Exact synthetic points: the bundle adjustment (analytic Jacobian) returns the truth."""
    cam = CameraModel.from_fov(scaled_rig_model(0.5).cameras[0].size, 0.8, [-0.05, 0, 0, 0, 0])
    prj = CameraModel.from_fov(scaled_rig_model(0.5).projector.size, 0.6, [0.02, 0, 0, 0, 0])
    cam_from_proj = Pose.from_rvec_tvec((0, -0.3, 0.02), (150.0, 5.0, 20.0))
    obj = BOARD.object_points()
    boards = [
        Pose.from_rvec_tvec(rv, (-50, -40, 480)) for rv in [(0.3, 0, 0), (0, 0.3, 0), (-0.2, -0.2, 0.1), (0.2, -0.3, 0)]
    ]
    obs = []
    for k, b in enumerate(boards):
        obs.append(JointObservation(0, k, obj, prj.project(b.apply(obj))))
        obs.append(JointObservation(1, k, obj, cam.project((cam_from_proj @ b).apply(obj))))
    lens = LensModel(1, False, False, False)
    start_c = CameraModel(cam.size, cam.matrix * [[1.01], [0.99], [1]], [0, 0, 0, 0, 0])
    start_p = CameraModel(prj.size, prj.matrix * [[0.99], [1.01], [1]], [0, 0, 0, 0, 0])
    start_pose = Pose.from_rvec_tvec(cam_from_proj.rvec + 0.01, cam_from_proj.translation_mm + 3.0)
    start_boards = [Pose.from_rvec_tvec(b.rvec + 0.01, b.translation_mm + 2.0) for b in boards]
    res = joint_refine([start_p, start_c], [lens, lens], [Pose.identity(), start_pose], start_boards, obs)
    assert res.cost_rms_px < 1e-8
    assert np.allclose(res.models[0].matrix, prj.matrix, atol=1e-6)
    assert np.allclose(res.models[1].matrix, cam.matrix, atol=1e-6)
    assert np.allclose(res.sensors_from_proj[1].translation_mm, cam_from_proj.translation_mm, atol=1e-6)


def test_projector_corner_errors() -> None:
    size = scaled_rig_model(0.25).projector.size
    u = np.tile(np.arange(40.0), (30, 1))
    only_u = Correspondence(u, None, np.ones((30, 40), bool), size)
    with pytest.raises(InputError, match="u_proj and v_proj"):
        projector_corners(only_u, np.array([[10.0, 10.0]]))
    v = np.tile(np.arange(30.0)[:, None], (1, 40))
    both = Correspondence(u, v, np.ones((30, 40), bool), size)
    pc = projector_corners(both, np.array([[20.3, 15.6], [-3.0, -3.0], [np.nan, 3.0]]), window_px=5)
    assert pc.valid.tolist() == [True, False, False]
    assert pc.points[0] == pytest.approx([20.3, 15.6], abs=1e-9)
    with pytest.raises(InputError, match="method"):
        projector_corners(both, np.zeros((1, 2)), method="moreno")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="ProjectorView"):
        calibrate_projector_camera([object()], size, size)  # type: ignore[list-item]
    assert ProjectorView("v", np.zeros((2, 3)), np.zeros((2, 2)), np.full((2, 2), np.nan)).projector_valid.sum() == 0
