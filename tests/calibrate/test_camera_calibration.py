"""Camera calibration (Zhang via OpenCV) on synthetic board views with known noise."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import CalibrationError, InputError
from lightscan._core.types import ImageSize
from lightscan.calibrate.camera import BoardView, LensModel, calibrate_camera
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

BOARD = Board("checkerboard", 9, 7, 20.0)
TRUE = CameraModel(
    ImageSize(640, 480), np.array([[800.0, 0, 322.0], [0, 805.0, 236.0], [0, 0, 1]]), [-0.1, 0.05, 0, 0, 0]
)
ROTATIONS = [
    (0.4, 0, 0),
    (-0.4, 0.1, 0),
    (0, 0.4, 0.1),
    (0.1, -0.4, 0),
    (0.3, 0.3, -0.1),
    (-0.3, -0.3, 0.2),
    (0.2, -0.2, 0.3),
    (-0.2, 0.25, -0.2),
]
SIGMA_PX = 0.1
#: The RMS of the residual distance is sigma * sqrt(2 - p / N) (p parameters, N points); with 8
#: views x 63 points its sampling spread is ~3 %: allow 10 %.
RMS_REL_TOL = 0.10
#: Focal length accuracy at this noise (std from OpenCV is ~0.3 px): within 0.1 %.
F_REL_TOL = 1e-3
#: Principal point (std ~0.3 px): within 1 px.
PP_TOL_PX = 1.0


def _views(noise: float, rng: int = 0, bad_view: int | None = None) -> list[BoardView]:
    gen = np.random.default_rng(rng)
    obj = BOARD.object_points()
    centre = obj.mean(axis=0)
    out = []
    for i, rv in enumerate(ROTATIONS):
        rot = Pose.from_rvec_tvec(rv, (0, 0, 0)).rotation
        pose = Pose(rot, np.array([0.0, 0.0, 450.0]) - rot @ centre)
        uv = TRUE.project(pose.apply(obj))
        sigma = 2.0 if i == bad_view else noise
        out.append(BoardView(f"view{i}", obj, uv + gen.normal(0, sigma, uv.shape)))
    return out


def test_exact_points_recover_the_camera() -> None:
    res = calibrate_camera(_views(0.0), TRUE.size)
    assert res.rms_px < 1e-6
    assert np.allclose(res.camera.matrix, TRUE.matrix, atol=1e-5)
    assert np.allclose(res.camera.distortion, TRUE.distortion, atol=1e-8)


def test_noise_gives_the_expected_rms_and_accuracy() -> None:
    views = _views(SIGMA_PX)
    res = calibrate_camera(views, TRUE.size)
    n = sum(v.n_points for v in views)
    p = res.lens_model.n_intrinsics + 6 * len(views)
    expected = SIGMA_PX * np.sqrt(2 - p / n)
    print(f"rms {res.rms_px:.4f} px, expected {expected:.4f}; fx err {res.camera.fx / TRUE.fx - 1:.2e}")
    assert res.rms_px == pytest.approx(expected, rel=RMS_REL_TOL)
    assert abs(res.camera.fx / TRUE.fx - 1) < F_REL_TOL and abs(res.camera.fy / TRUE.fy - 1) < F_REL_TOL
    assert abs(res.camera.cx - TRUE.cx) < PP_TOL_PX and abs(res.camera.cy - TRUE.cy) < PP_TOL_PX
    assert len(res.view_rms_px) == len(views) and set(res.parameter_std) == {"fx", "fy", "cx", "cy", "k1", "k2"}
    assert res.to_dict()["views"][0]["name"] == "view0"


def test_outlier_view_is_reported_and_left_out() -> None:
    res = calibrate_camera(_views(SIGMA_PX, bad_view=3), TRUE.size)
    assert "view3" in res.rejected and "outlier" in res.rejected["view3"]
    assert "view3" not in res.view_names
    keep = calibrate_camera(_views(SIGMA_PX, bad_view=3), TRUE.size, outlier_factor=None)
    assert "view3" in keep.view_names and keep.rms_px > res.rms_px


def test_too_few_views_and_points() -> None:
    views = _views(SIGMA_PX)
    few = [views[0], views[1], BoardView("tiny", BOARD.object_points()[:4], views[2].image_points[:4])]
    with pytest.raises(CalibrationError, match=r"too few views.*tiny: only 4 board points"):
        calibrate_camera(few, TRUE.size)
    with pytest.raises(InputError, match="unique"):
        calibrate_camera([views[0], views[0], views[1]], TRUE.size)


def test_lens_models() -> None:
    for name in LensModel.PRESETS:
        lm = LensModel.preset(name)
        assert LensModel.from_dict(lm.to_dict()) == lm
        k, _d = lm.unpack(lm.pack(TRUE), TRUE)
        assert len(lm.parameter_names()) == lm.n_intrinsics == len(lm.pack(TRUE))
        assert np.allclose(k[:2, :2].diagonal()[0], TRUE.fx)
    res = calibrate_camera(_views(SIGMA_PX), TRUE.size, lens_model=LensModel.preset("slstudio"))
    assert res.camera.fx == res.camera.fy
    assert (res.camera.cx, res.camera.cy) == (319.5, 239.5)
    assert np.count_nonzero(res.camera.distortion) == 1
    with pytest.raises(InputError, match="lens model"):
        LensModel.preset("fisheye")
