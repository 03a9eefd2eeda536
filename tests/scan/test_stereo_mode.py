"""Stereo mode on the virtual rig: two calibrated cameras, the projector's pose never used.

The accuracy claim: the RMS distance of the stereo points from the true surface is within
1.2x of the error predicted from the decoders' per-pixel uncertainty. The prediction is
derived here from the ground truth, independently of the library's matching:

* camera 0's decoded coordinates ``(u_p, v_p)`` differ from the true ones at its pixel centre
  by independent errors of standard deviation ``uncertainty_px`` per axis (the Gray code's
  stripe width / sqrt(12));
* a decoded coordinate error ``delta`` moves the matched place in camera 1 by ``J1 delta``,
  ``J1 = d(x1, y1)/d(u_p, v_p)`` the inverse of the gradient of camera 1's *true* projector
  coordinates (ground truth maps) at the match;
* the point moves by ``S J1 delta``, ``S = dX/d(x1, y1)`` by central differences of
  ``cv2.triangulatePoints`` (camera 0's ray fixed); along the true normal ``n`` the error is
  ``n^T S J1 delta``;
* camera 1's own window fit adds, per axis, its sample uncertainty squared times the fit's
  leverage at the match (``StereoMatch.leverage``, the fitted model's variance per unit sample
  variance).

predicted RMS = sqrt(mean((sigma_0^2 + leverage sigma_1^2) |n^T S J1|^2)).

With one decoded axis (``u``) the match slides along the epipolar line ``e`` (the image in camera 1
of camera 0's ray, found by projecting two true points of that ray): ``J1 = e / (grad u1 . e)``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from typer.testing import CliRunner

from lightscan._core.errors import CalibrationError, MissingFileError, ShapeError
from lightscan._core.images import write_image_stack
from lightscan._core.types import ImageSize
from lightscan.calibrate.opencv_stereo import StereoRig
from lightscan.cli.main import app
from lightscan.cloud.io import read_ply
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.stereo import opencv_gray_codec, reconstruct_stereo, stereo_from_stacks
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

SCALE = 0.25  # 320x256 cameras, 320x200 projector
#: The accuracy claim: RMS error within this factor of the prediction (both ways).
PREDICTION_FACTOR = 1.2
#: Half-step of the finite differences of the triangulated point (camera px).
STEP_PX = 0.5
#: Least fraction of camera 0's decoded plane pixels matched in camera 1 (the plane fills both views;
#: only the image border, where the fit window leaves the image, may be lost).
MIN_MATCHED_FRACTION = 0.95

runner = CliRunner()


def _stereo_rig(model: object) -> StereoRig:
    cams = model.cameras  # type: ignore[attr-defined]
    poses = model.cams_from_world  # type: ignore[attr-defined]
    return StereoRig(cams, poses, source="virtual rig cameras")


@pytest.fixture(scope="module")
def plane_scan() -> tuple[object, object, StereoRig]:
    model = scaled_rig_model(SCALE, n_cameras=2)
    vrig = make_virtual_rig("plane", model=model, rng=7)
    codec = codec_from_name("gray", model.projector.size, axes="uv")
    stacks = Sequencer(vrig.projector, vrig.cameras).run(codec.generate()).stacks
    rig = _stereo_rig(model)
    return vrig, stereo_from_stacks(stacks, rig, codec), rig


def _triangulate(rig: StereoRig, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    c0, c1 = rig.cameras
    pose = rig.cams_from_world[1]
    n0 = cv2.undistortPoints(x0.reshape(-1, 1, 2), c0.matrix, c0.distortion).reshape(-1, 2)
    n1 = cv2.undistortPoints(x1.reshape(-1, 1, 2), c1.matrix, c1.distortion).reshape(-1, 2)
    p0 = np.hstack([np.eye(3), np.zeros((3, 1))])
    p1 = np.hstack([pose.rotation, pose.translation_mm.reshape(3, 1)])
    h = cv2.triangulatePoints(p0, p1, n0.T, n1.T)
    return (h[:3] / h[3]).T


def test_rms_error_within_1_2x_of_the_prediction_from_decoder_uncertainty(plane_scan) -> None:  # type: ignore[no-untyped-def]
    vrig, result, rig = plane_scan
    truth0, truth1 = vrig.truth(0), vrig.truth(1)
    corr0 = result.correspondences[0]
    match = result.matches[0]
    pts = result.points
    assert match.count >= MIN_MATCHED_FRACTION * int((corr0.valid & truth0.lit).sum())
    ok = pts.valid & truth0.lit
    rows, cols = np.nonzero(ok)
    normals = truth0.normals[rows, cols]
    err_n = np.sum((pts.points_mm[rows, cols] - truth0.points_mm[rows, cols]) * normals, axis=-1)
    rms = float(np.sqrt(np.mean(err_n**2)))

    x0 = np.stack([cols, rows], axis=-1).astype(np.float64)
    x1 = match.uv[rows, cols]
    gy_u, gx_u = np.gradient(truth1.u_proj)
    gy_v, gx_v = np.gradient(truth1.v_proj)

    def at(a: np.ndarray) -> np.ndarray:
        return map_coordinates(a, [x1[:, 1], x1[:, 0]], order=1, mode="nearest")

    grad = np.stack([np.stack([at(gx_u), at(gy_u)], -1), np.stack([at(gx_v), at(gy_v)], -1)], -2)
    j1 = np.linalg.inv(grad)
    steps = (np.array([STEP_PX, 0.0]), np.array([0.0, STEP_PX]))
    sens = np.stack(
        [(_triangulate(rig, x0, x1 + d) - _triangulate(rig, x0, x1 - d)) / (2 * STEP_PX) for d in steps], axis=-1
    )
    g_n = np.einsum("ni,nij,njk->nk", normals, sens, j1)
    sigma0 = corr0.uncertainty_px[rows, cols].astype(np.float64)
    var_axis = sigma0**2 + match.leverage[rows, cols] * match.sample_sigma_px[rows, cols] ** 2
    finite = np.all(np.isfinite(g_n), axis=-1) & np.isfinite(var_axis)
    assert finite.mean() > 0.99
    predicted = float(np.sqrt(np.mean(var_axis[finite] * np.sum(g_n[finite] ** 2, axis=-1))))
    print(f"stereo plane: RMS normal error {rms:.4f} mm, predicted {predicted:.4f} mm, ratio {rms / predicted:.3f}")
    assert predicted / PREDICTION_FACTOR <= rms <= PREDICTION_FACTOR * predicted
    # The library's own per-point sigma (3-D, first order) tells the same story.
    sigma_lib = float(np.sqrt(np.mean(pts.sigma_mm[ok] ** 2)))
    err3 = np.linalg.norm(pts.points_mm[ok] - truth0.points_mm[ok], axis=-1)
    rms3 = float(np.sqrt(np.mean(err3**2)))
    assert sigma_lib / PREDICTION_FACTOR <= rms3 <= PREDICTION_FACTOR * sigma_lib


@pytest.fixture(scope="module")
def plane_scan_u_only() -> tuple[object, object, StereoRig]:
    model = scaled_rig_model(SCALE, n_cameras=2)
    vrig = make_virtual_rig("plane", model=model, rng=11)
    codec = codec_from_name("gray", model.projector.size, axes="u")
    stacks = Sequencer(vrig.projector, vrig.cameras).run(codec.generate()).stacks
    rig = _stereo_rig(model)
    return vrig, stereo_from_stacks(stacks, rig, codec), rig


def test_one_axis_along_the_epipolar_line_within_1_2x_of_the_prediction(plane_scan_u_only) -> None:  # type: ignore[no-untyped-def]
    vrig, result, rig = plane_scan_u_only
    truth0, truth1 = vrig.truth(0), vrig.truth(1)
    corr0, match, pts = result.correspondences[0], result.matches[0], result.points
    assert corr0.axes == "u"
    assert match.count >= MIN_MATCHED_FRACTION * int((corr0.valid & truth0.lit).sum())
    ok = pts.valid & truth0.lit
    rows, cols = np.nonzero(ok)
    normals = truth0.normals[rows, cols]
    err_n = np.sum((pts.points_mm[rows, cols] - truth0.points_mm[rows, cols]) * normals, axis=-1)
    rms = float(np.sqrt(np.mean(err_n**2)))

    x0 = np.stack([cols, rows], axis=-1).astype(np.float64)
    x1 = match.uv[rows, cols]
    # The epipolar direction at the match: camera 0's ray through the true point, seen by camera 1.
    true_pts = truth0.points_mm[rows, cols]
    ray = true_pts / np.linalg.norm(true_pts, axis=-1, keepdims=True)
    pose = rig.cams_from_world[1]
    ends = [rig.cameras[1].project((true_pts + s * ray) @ pose.rotation.T + pose.translation_mm) for s in (-1, 1)]
    e = ends[1] - ends[0]
    e /= np.linalg.norm(e, axis=-1, keepdims=True)
    gy_u, gx_u = np.gradient(truth1.u_proj)
    grad_u = np.stack(
        [map_coordinates(g, [x1[:, 1], x1[:, 0]], order=1, mode="nearest") for g in (gx_u, gy_u)], axis=-1
    )
    j1 = e / np.sum(grad_u * e, axis=-1, keepdims=True)  # camera px per projector px, along the line
    steps = (np.array([STEP_PX, 0.0]), np.array([0.0, STEP_PX]))
    sens = np.stack(
        [(_triangulate(rig, x0, x1 + d) - _triangulate(rig, x0, x1 - d)) / (2 * STEP_PX) for d in steps], axis=-1
    )
    g_n = np.einsum("ni,nij,nj->n", normals, sens, j1)
    var = corr0.uncertainty_px[rows, cols] ** 2 + match.leverage[rows, cols] * match.sample_sigma_px[rows, cols] ** 2
    finite = np.isfinite(g_n) & np.isfinite(var)
    assert finite.mean() > 0.99
    predicted = float(np.sqrt(np.mean(var[finite] * g_n[finite] ** 2)))
    print(
        f"stereo plane, u only: RMS normal error {rms:.4f} mm, predicted {predicted:.4f} mm, ratio {rms / predicted:.3f}"
    )
    assert predicted / PREDICTION_FACTOR <= rms <= PREDICTION_FACTOR * predicted
    # The match lies on the epipolar line: the rays meet (only round-off left).
    assert float(np.max(pts.residual_mm[pts.valid])) < 1e-6


def test_residuals_are_ray_distances(plane_scan) -> None:  # type: ignore[no-untyped-def]
    """Two rays from matched pixels nearly meet: the median residual is below the predicted point sigma."""
    _, result, _ = plane_scan
    pts = result.points
    assert pts.count > 0
    assert np.all(pts.n_views[pts.valid] == 2)
    assert float(np.median(pts.residual_mm[pts.valid])) < float(np.sqrt(np.mean(pts.sigma_mm[pts.valid] ** 2)))


# --------------------------------------------------------------------------- OpenCV capture + CLI


def _write_calibration(path: Path, rig: StereoRig) -> Path:
    c0, c1 = rig.cameras
    pose = rig.cams_from_world[1]
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("M1", c0.matrix)
    fs.write("D1", c0.distortion.reshape(1, 5))
    fs.write("M2", c1.matrix)
    fs.write("D2", c1.distortion.reshape(1, 5))
    fs.write("R", pose.rotation)
    fs.write("T", pose.translation_mm.reshape(3, 1))
    fs.write("image_width", c0.size.width)
    fs.write("image_height", c0.size.height)
    fs.release()
    return path


@pytest.fixture(scope="module")
def opencv_capture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, object]:
    """An OpenCV GrayCodePattern capture (patterns, white, black) of the virtual sphere, cam0/ and cam1/."""
    model = scaled_rig_model(SCALE, n_cameras=2)
    size = model.projector.size
    vrig = make_virtual_rig("sphere", model=model, rng=3)
    pattern = cv2.structured_light.GrayCodePattern.create(size.width, size.height)
    ok, images = pattern.generate()
    assert ok
    black, white = pattern.getImagesForShadowMasks(np.zeros(size.shape, np.uint8), np.zeros(size.shape, np.uint8))
    frames = np.stack([*images, white, black])
    stacks = Sequencer(vrig.projector, vrig.cameras).run(frames).stacks
    root = tmp_path_factory.mktemp("opencv_capture")
    for i, stack in enumerate(stacks):
        write_image_stack(root / "captures" / f"cam{i}", stack, prefix="pattern_")
    calib = _write_calibration(root / "stereo_calib.yml", _stereo_rig(model))
    return root / "captures", calib, vrig


def test_cli_reconstructs_an_opencv_capture_with_layout_opencv(opencv_capture, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    captures, calib, vrig = opencv_capture
    out = tmp_path / "scan"
    args = ["reconstruct", str(captures), "--stereo-calibration", str(calib), "--projector-size", "320x200"]
    result = runner.invoke(app, [*args, "--layout", "opencv", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "ray residual" in result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stats"]["mode"] == "stereo" and manifest["stats"]["layout"] == "opencv"
    assert manifest["outputs"]["view"] == "view.png" and (out / "view.png").is_file()
    cloud = read_ply(out / "cloud.ply")
    with np.load(out / "cam0" / "pointmap.npz") as npz:
        maps = dict(npz)
    assert cloud.points_mm.shape[0] == manifest["stats"]["valid_pixels"] == int(maps["valid"].sum())
    header = (out / "cloud.ply").read_bytes()[:600].decode("ascii", "replace")
    assert "property float residual_mm" in header and "property float uncertainty_mm" in header
    # Against the truth: the sphere's points lie within 1.2x of their own predicted sigma (RMS, 3-D).
    truth = vrig.truth(0)
    ok = maps["valid"] & truth.lit
    err = np.linalg.norm(maps["points_mm"][ok] - truth.points_mm[ok], axis=-1)
    predicted = float(np.sqrt(np.mean(maps["sigma_mm"][ok].astype(np.float64) ** 2)))
    assert float(np.sqrt(np.mean(err**2))) <= PREDICTION_FACTOR * predicted
    assert ok.sum() > 0.5 * truth.lit.sum()


def test_missing_cam1_is_a_clear_error(tmp_path: Path, opencv_capture) -> None:  # type: ignore[no-untyped-def]
    _, calib, _ = opencv_capture
    (tmp_path / "cam0").mkdir()
    with pytest.raises(MissingFileError, match=r"cam0/ and cam1/.*has no cam1/"):
        reconstruct_stereo(tmp_path, calib, tmp_path / "out", projector_size=ImageSize(320, 200), layout="opencv")
    result = runner.invoke(
        app,
        ["reconstruct", str(tmp_path), "--stereo-calibration", str(calib), "--projector-size", "320x200"],
    )
    assert result.exit_code == 1
    assert "has no cam1/" in result.output and "Traceback" not in result.output


def test_calibration_for_another_image_size_is_a_clear_error(tmp_path: Path, opencv_capture) -> None:  # type: ignore[no-untyped-def]
    captures, _, _ = opencv_capture
    model = scaled_rig_model(0.5, n_cameras=2)  # 640x512 cameras
    calib = _write_calibration(tmp_path / "big.yml", _stereo_rig(model))
    with pytest.raises(CalibrationError, match=r"640x512 images, the captures are 320x256"):
        reconstruct_stereo(captures, calib, tmp_path / "out", projector_size=ImageSize(320, 200), layout="opencv")


def test_wrong_frame_count_for_the_layout_is_a_clear_error(tmp_path: Path, opencv_capture) -> None:  # type: ignore[no-untyped-def]
    captures, calib, _ = opencv_capture
    # OpenCV's layout for 320x200 has 2 x 9 + 2 x 8 + 2 = 36 frames; a 256x200 projector has 34.
    with pytest.raises(ShapeError, match=r"expected 34"):
        reconstruct_stereo(captures, calib, tmp_path / "out", projector_size=ImageSize(256, 200), layout="opencv")
    assert opencv_gray_codec(ImageSize(320, 200)).n_frames == 36


#: Four cameras around the projector against two: three independent matches per point instead of one.
#: Measured on this plane (160x128 cameras): 0.64 mm against 1.30 mm RMS (2.0x); the limit leaves room for other seeds.
MIN_GAIN_FOUR_CAMERAS = 1.5
#: A smaller rig for the four-camera test (160x128 cameras).
SMALL_SCALE = 0.125


def test_four_cameras_are_more_precise_than_two() -> None:
    """Stereo mode is not limited to a pair: every camera's rays meet in one least-squares point."""
    model = scaled_rig_model(SMALL_SCALE, n_cameras=4)
    vrig = make_virtual_rig("plane", model=model, rng=5)
    codec = codec_from_name("gray", model.projector.size, axes="uv")
    stacks = Sequencer(vrig.projector, vrig.cameras).run(codec.generate()).stacks
    truth = vrig.truth(0)
    rms = {}
    for n in (2, 4):
        rig = StereoRig(model.cameras[:n], model.cams_from_world[:n])
        pts = stereo_from_stacks(stacks[:n], rig, codec).points
        ok = pts.valid & truth.lit
        assert np.all(pts.n_views[ok] == n)
        err_n = np.sum((pts.points_mm[ok] - truth.points_mm[ok]) * truth.normals[ok], axis=-1)
        rms[n] = float(np.sqrt(np.mean(err_n**2)))
    print(f"stereo plane: RMS normal error {rms[2]:.4f} mm with 2 cameras, {rms[4]:.4f} mm with 4")
    assert rms[4] * MIN_GAIN_FOUR_CAMERAS < rms[2]
