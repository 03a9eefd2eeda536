"""Cross-validation of a camera-projector calibration: held-out views, folds, the weakly-constrained rule.

Synthetic detections (true pixels plus Gaussian noise, no rendering) on the full-size virtual rig
(1280x1024 camera: what synthetic detections cost does not depend on the resolution, and the
weakly-constrained limits are meant for a rig of that size), except the workflow test, which
renders a small virtual rig.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import CalibrationError, FileFormatError, InputError, MissingFileError
from lightscan.calibrate import trust
from lightscan.calibrate.board_shape import BoardShape, compare_board_models
from lightscan.calibrate.projector import calibrate_projector_camera
from lightscan.calibrate.workflow import CalibrationOptions, calibrate_virtual
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.sim.board import random_board_poses
from lightscan.sim.default_rig import scaled_rig_model

RIG = scaled_rig_model(1.0)
SMALL_RIG = scaled_rig_model(0.25)
BOARD = Board("checkerboard", 9, 7, 12.0)
NOISE_PX = 0.1
#: A baseline 0.2 % long: every held-out board comes out 2000 ppm large, four times the limit.
BAD_BASELINE = 2e-3
#: A principal point this far off (px) leaves held-out residuals of about this size, against 0.14 px in-sample.
PRINCIPAL_SHIFT_PX = 3.0


def _calibrate(views):
    return calibrate_projector_camera(views, RIG.cameras[0].size, RIG.projector.size, outlier_factor=None)


@pytest.fixture(scope="module")
def eight():
    views = trust.synthetic_board_views(
        RIG, BOARD, random_board_poses(RIG, BOARD, 8, rng=21), noise_px=NOISE_PX, rng=22
    )
    return views, _calibrate(views)


def test_well_constrained_calibration_passes(eight) -> None:
    views, full = eight
    cv = trust.cross_validate(views, _calibrate, full, max_folds=4)
    assert cv.n_folds == 4
    assert sorted(v.name for v in cv.views) == sorted(v.name for v in views)
    assert [v.fold for v in cv.views if v.name == "view5"] == [5 % 4]
    for v in cv.views:
        assert v.board is not None
        print(
            f"{v.name}: in/held-out RMS {v.in_sample_rms_px:.3f}/{v.held_out_rms_px:.3f} px, "
            f"corner {v.in_sample_board.corner_rms_um:.1f}/{v.board.corner_rms_um:.1f} µm, "
            f"scale {v.in_sample_board.scale_error_ppm:+.0f}/{v.board.scale_error_ppm:+.0f} ppm"
        )
        assert abs(v.board.scale_error_ppm) < trust.MAX_HELD_OUT_SCALE_PPM
        assert v.board.corner_rms_um < trust.MAX_HELD_OUT_CORNER_UM
    held = np.mean([v.held_out_rms_px for v in cv.views])
    in_sample = np.mean([v.in_sample_rms_px for v in cv.views])
    # a view the calibration did not see reprojects no better than one it fitted (on average), and not far worse
    assert in_sample <= held < trust.MAX_HELD_OUT_RATIO * in_sample
    assert not cv.weakly_constrained and cv.reasons == ()


def test_leave_one_out_up_to_max_folds(eight) -> None:
    views, _ = eight
    five = views[:5]
    cv = trust.cross_validate(five, _calibrate, _calibrate(five))
    assert cv.n_folds == 5 and sorted(v.fold for v in cv.views) == [0, 1, 2, 3, 4]
    with pytest.raises(InputError, match="max_folds"):
        trust.cross_validate(five, _calibrate, _calibrate(five), max_folds=1)


def test_scale_error_flags_weakly_constrained(eight) -> None:
    views, full = eight
    pfc = full.proj_from_cam

    def too_long(train):
        cal = _calibrate(train)
        p = cal.proj_from_cam
        return dataclasses.replace(cal, proj_from_cam=Pose(p.rotation, p.translation_mm * (1 + BAD_BASELINE)))

    cv = trust.cross_validate(views, too_long, full, max_folds=4)
    assert pfc is full.proj_from_cam
    assert cv.weakly_constrained
    flagged = {r.split(":")[0] for r in cv.reasons if "scale error" in r}
    assert flagged == {v.name for v in views}
    assert json.loads(json.dumps(cv.to_dict()))["thresholds"]["max_abs_scale_error_ppm"] == 500.0


def test_reprojection_ratio_flags_weakly_constrained(eight) -> None:
    views, full = eight

    def shifted(train):
        # the camera's principal point 3 px off: the held-out boards still fit a pose, but badly
        cal = _calibrate(train)
        k = np.array(cal.camera.matrix)
        k[0, 2] += PRINCIPAL_SHIFT_PX
        return dataclasses.replace(cal, camera=CameraModel(cal.camera.size, k, cal.camera.distortion))

    cv = trust.cross_validate(views, shifted, full, max_folds=4)
    assert cv.weakly_constrained
    assert any("reprojection RMS" in r for r in cv.reasons)
    assert all(v.held_out_rms_px > trust.MAX_HELD_OUT_RATIO * v.in_sample_rms_px for v in cv.views)


def test_failed_fold_flags_weakly_constrained(eight) -> None:
    views, full = eight

    def fails(train):
        raise CalibrationError("too few views: 2 usable, need 3")

    cv = trust.cross_validate(views[:4], fails, full)
    assert cv.weakly_constrained and all("failed" in r for r in cv.reasons)
    assert all(v.board is None and np.isnan(v.held_out_rms_px) for v in cv.views)


def test_rig_workflow_writes_the_trust_report(tmp_path: Path) -> None:
    run = calibrate_virtual(
        tmp_path / "rig",
        rig=SMALL_RIG,
        n_views=5,
        options=CalibrationOptions(board=BOARD),
        rng=3,
        cross_validate=True,
    )
    assert run.trust is not None and run.trust.cross_validation is not None
    assert run.trust.cross_validation.n_folds == len(run.result.views)
    doc = json.loads((tmp_path / "rig" / "trust.json").read_text())
    assert doc["format"] == "lightscan-calibration-trust"
    assert len(doc["cross_validation"]["views"]) == len(run.result.views)
    text = run.report_path.read_text()
    assert "3-D self-check" in text and "Cross-validation" in text and "uncertainty.png" in text
    assert (tmp_path / "rig" / "uncertainty.png").is_file()
    for key in ("board_corner_rms_um", "board_scale_error_ppm", "held_out_max_abs_scale_error_ppm"):
        assert np.isfinite(run.extra[key])
    print({k: run.extra[k] for k in run.extra if k.startswith(("board", "held", "worst"))})
    # the measuring code reads the uncertainty back from the folder
    loaded = trust.RigUncertainty.load(tmp_path / "rig")
    p, q = np.array([0.0, 0.0, 450.0]), np.array([40.0, 10.0, 470.0])
    assert loaded.length_std_mm(p, q) == pytest.approx(trust.RigUncertainty(run.result).length_std_mm(p, q), rel=1e-6)
    (tmp_path / "rig" / "trust.json").write_text(json.dumps({**doc, "rig_parameters": None}))
    with pytest.raises(FileFormatError, match="rig parameters"):
        trust.RigUncertainty.load(tmp_path / "rig")
    with pytest.raises(MissingFileError, match=r"trust\.json"):
        trust.RigUncertainty.load(tmp_path)


# -- the non-flat board, tested by cross-validation ---------------------------------------------------------------------
#: A board bowed by 0.3 mm along x and 0.1 mm along y at its edges (heights in mm of x'^2, x'y', y'^2).
TRUE_BOW_MM = (0.3, 0.0, 0.1)
#: The estimated coefficients from 8 views with 0.1 px noise (mm).
BOW_TOL_MM = 0.03


class _BentBoard:
    """The board as it really is: its points lifted by the bow (synthetic_board_views needs only object_points)."""

    def __init__(self, shape: BoardShape) -> None:
        self.shape = shape

    def object_points(self) -> np.ndarray:
        return self.shape.apply(BOARD.object_points())


@pytest.mark.slow
def test_a_bent_board_is_estimated_and_preferred_by_cross_validation() -> None:
    poses = random_board_poses(RIG, BOARD, 8, rng=21)
    true = dataclasses.replace(BoardShape.flat(BOARD.object_points(), 2), coefficients=TRUE_BOW_MM)
    bent = trust.synthetic_board_views(RIG, _BentBoard(true), poses, noise_px=NOISE_PX, rng=22)
    declared_flat = [dataclasses.replace(v, object_points=BOARD.object_points()) for v in bent]
    sizes = (RIG.cameras[0].size, RIG.projector.size)
    cmp = compare_board_models(declared_flat, *sizes, outlier_factor=None)
    print(
        f"bent board: estimated {np.round(cmp.shape.coefficients, 4)} mm; held-out corner RMS "
        f"flat {np.mean(cmp.flat_corner_rms_um):.0f} / shaped {np.mean(cmp.shaped_corner_rms_um):.0f} µm, "
        f"max |scale| flat {max(map(abs, cmp.flat_scale_ppm)):.0f} / shaped {max(map(abs, cmp.shaped_scale_ppm)):.0f} ppm"
    )
    assert np.allclose(cmp.shape.coefficients, TRUE_BOW_MM, atol=BOW_TOL_MM)
    assert cmp.prefer_shaped
    # on a flat board the shape comes out near zero and is not preferred
    flat = trust.synthetic_board_views(RIG, BOARD, poses, noise_px=NOISE_PX, rng=22)
    cmp_flat = compare_board_models(flat, *sizes, outlier_factor=None)
    print(f"flat board: estimated {np.round(cmp_flat.shape.coefficients, 4)} mm, preferred {cmp_flat.prefer_shaped}")
    assert np.allclose(cmp_flat.shape.coefficients, 0.0, atol=BOW_TOL_MM)
    assert not cmp_flat.prefer_shaped


def test_board_shape_basics() -> None:
    obj = BOARD.object_points()
    shape = dataclasses.replace(BoardShape.flat(obj, 2), coefficients=(0.2, 0.0, 0.0))
    z = shape.apply(obj)[:, 2]
    assert z.max() == pytest.approx(0.2) and z.min() == pytest.approx(0.0)
    assert shape.peak_to_valley_mm(obj) == pytest.approx(0.2)
    assert BoardShape.from_dict(json.loads(json.dumps(shape.to_dict()))) == shape
    with pytest.raises(InputError, match="degree"):
        BoardShape(5, (0.0,) * 3, (0.0, 0.0), (1.0, 1.0))
    with pytest.raises(InputError, match="coefficients"):
        BoardShape(2, (0.0,), (0.0, 0.0), (1.0, 1.0))
