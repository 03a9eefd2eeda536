"""Several cameras sharing one projector: every device in one frame, with the errors of each."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import CalibrationError, InputError
from lightscan.calibrate.multi import MultiView, calibrate_multi_camera
from lightscan.calibrate.report import write_calibration_report
from lightscan.geometry.pose import Pose
from lightscan.sim import scaled_rig_model
from lightscan.sim.board import random_board_poses

BOARD = Board("checkerboard", 9, 7, 12.0)
#: Corner noise per coordinate: what the renderer's images give (detection RMS 0.02-0.03 px).
SIGMA_PX = 0.03
#: Pose accuracy at 0.03 px noise over 15 views: ~0.1 mm and ~0.03 deg (camera 1 sees the boards obliquely).
MAX_TRANSLATION_ERROR_MM = 0.5  # 0.17 % of the 300 mm camera separation
MAX_ROTATION_ERROR_DEG = 0.05  # the requirement
MAX_FOCAL_REL_ERROR = 1e-3
#: RMS of a residual distance with sigma per coordinate is ~sigma * sqrt(2).
RMS_RANGE_PX = (0.8 * SIGMA_PX * np.sqrt(2) * 0.9, 1.2 * SIGMA_PX * np.sqrt(2))


@pytest.fixture(scope="module")
def two_camera():
    rig = scaled_rig_model(0.5, n_cameras=2)
    poses = random_board_poses(rig, BOARD, 15, rng=5)
    gen = np.random.default_rng(6)
    obj = BOARD.object_points()
    views = []
    for k, pose in enumerate(poses):
        pts = pose.apply(obj)
        imgs, prjs = [], []
        uv_p = rig.projector.project(rig.proj_from_world.apply(pts))
        for i, (cam, cfw) in enumerate(zip(rig.cameras, rig.cams_from_world, strict=True)):
            if i == 1 and k == 0:  # camera 1 did not find the board in the first view
                imgs.append(None)
                prjs.append(None)
                continue
            imgs.append(cam.project(cfw.apply(pts)) + gen.normal(0, SIGMA_PX, (len(obj), 2)))
            prjs.append(uv_p + gen.normal(0, SIGMA_PX, (len(obj), 2)))
        views.append(MultiView(f"view{k}", obj, tuple(imgs), tuple(prjs)))
    result = calibrate_multi_camera(views, [c.size for c in rig.cameras], rig.projector.size)
    return rig, views, result


def _angle_deg(a: Pose, b: Pose) -> float:
    r = a.rotation @ b.rotation.T
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def test_all_devices_in_one_frame(two_camera) -> None:
    rig, _views, res = two_camera
    est = res.rig
    assert est.cams_from_world[0] == Pose.identity() or np.allclose(est.cams_from_world[0].matrix, np.eye(4))
    for i in range(2):
        cfw_err = np.linalg.norm(est.cams_from_world[i].translation_mm - rig.cams_from_world[i].translation_mm)
        pfc_err = np.linalg.norm(est.proj_from_cam(i).translation_mm - rig.proj_from_cam(i).translation_mm)
        ang = _angle_deg(est.proj_from_cam(i), rig.proj_from_cam(i))
        print(f"camera {i}: cam_from_world error {cfw_err:.4f} mm, proj_from_cam {pfc_err:.4f} mm, {ang:.5f} deg; "
              f"RMS {res.camera_rms_px[i]:.4f} px")  # fmt: skip
        assert cfw_err < MAX_TRANSLATION_ERROR_MM and pfc_err < MAX_TRANSLATION_ERROR_MM
        assert ang < MAX_ROTATION_ERROR_DEG
        assert abs(est.cameras[i].fx / rig.cameras[i].fx - 1) < MAX_FOCAL_REL_ERROR
    # the two cameras relative to each other
    c1_from_c0 = est.cams_from_world[1] @ est.cams_from_world[0].inverse()
    true_c1_from_c0 = rig.cams_from_world[1] @ rig.cams_from_world[0].inverse()
    assert np.linalg.norm(c1_from_c0.translation_mm - true_c1_from_c0.translation_mm) < MAX_TRANSLATION_ERROR_MM
    assert abs(est.projector.fx / rig.projector.fx - 1) < MAX_FOCAL_REL_ERROR


def test_errors_of_each_device(two_camera) -> None:
    _rig, _views, res = two_camera
    for rms in (*res.camera_rms_px, res.projector_rms_px):
        assert RMS_RANGE_PX[0] < rms < RMS_RANGE_PX[1]
    assert "camera 1 / view0" in res.rejected
    assert len(res.camera_view_errors[0]) == 15 and len(res.camera_view_errors[1]) == 14
    calib = res.to_rig_calibration("two cameras")
    assert len(calib.camera_rms_px) == 2
    assert res.to_dict()["camera_rms_px"] == list(res.camera_rms_px)


def test_multi_report(two_camera, tmp_path) -> None:
    _rig, _views, res = two_camera
    path = write_calibration_report(tmp_path / "rep", res)
    text = path.read_text()
    assert "camera 1 / view0" in text and "Projector pose relative to camera 1" in text


def test_multi_errors(two_camera) -> None:
    rig, views, _ = two_camera
    with pytest.raises(InputError, match="2 cameras"):
        calibrate_multi_camera(views, [rig.cameras[0].size] * 3, rig.projector.size)
    with pytest.raises(CalibrationError, match="camera 0: too few views"):
        calibrate_multi_camera(views[:2], [c.size for c in rig.cameras], rig.projector.size)


def test_parameter_std_predicts_the_errors(two_camera) -> None:
    """The joint fit's standard deviations are kept per device and bound the true errors (4 sigma)."""
    rig, _views, res = two_camera
    assert len(res.camera_parameter_std) == 2 and len(res.camera_pose_std) == 2
    devices = [(res.rig.cameras[i], rig.cameras[i], res.camera_parameter_std[i]) for i in range(2)] + [
        (res.rig.projector, rig.projector, res.projector_parameter_std)
    ]
    for est, true, std in devices:
        for name, value, truth in (("cx", est.cx, true.cx), ("cy", est.cy, true.cy)):
            print(f"{name}: error {value - truth:+.4f} px, std {std[name]:.4f} px")
            assert 0 < std[name] < 1.0  # finite and informative at 0.03 px corner noise
            assert abs(value - truth) < 4 * std[name]
    for i in range(2):
        t_err = res.rig.cams_from_world[i] @ res.rig.proj_from_world.inverse()
        t_true = rig.cams_from_world[i] @ rig.proj_from_world.inverse()
        d = np.abs(t_err.translation_mm - t_true.translation_mm)
        sigma = res.camera_pose_std[i][3:]
        print(f"camera {i}: cam_from_proj translation error {d} mm, std {sigma} mm")
        assert np.all(sigma > 0) and np.all(d < 4 * sigma + 1e-9)
    text = res.to_dict()
    assert text["camera_pose_std"][1]["t_mm"] == res.camera_pose_std[1][3:].tolist()
