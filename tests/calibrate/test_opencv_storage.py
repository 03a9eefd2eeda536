"""Tests of OpenCV FileStorage calibrations: SLStudio's real file, key sets, round trips, errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError
from lightscan._core.types import ImageSize
from lightscan.calibrate import (
    OPENCV_KEY_SETS,
    RigCalibration,
    load_opencv_calibration,
    load_rig_calibration,
    save_opencv_calibration,
)
from lightscan.geometry import CameraModel, Pose, RigModel

SLSTUDIO_CALIBRATION = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "slstudio" / "calibration"
SLSTUDIO_FILE = SLSTUDIO_CALIBRATION / "calibration.xml"
# The file stores matrices as float32: 24-bit mantissa, relative spacing 2**-23 (printed to 9 digits).
FLOAT32_REL = 2.0**-23
# float32 storage leaves a rotation orthonormal to ~1e-7; after re-orthonormalization it is float64-exact.
ORTHO_TOL = 1e-14
ERROR_TOL_PX = 5e-4  # the README quotes the errors to three decimals


def _write(path: Path, entries: dict) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        fs.write(key, value)
    fs.release()
    return path


def _calib() -> RigCalibration:
    cam = CameraModel(
        ImageSize(1688, 1352), [[2195.1, 0.2, 843.5], [0, 2194.7, 675.5], [0, 0, 1]], [-0.058, 0.01, 1e-4, -2e-4, 0.001]
    )
    proj = CameraModel(
        ImageSize(1824, 1140), [[2601.5, 0, 866.5], [0, 2601.5, 1109.1], [0, 0, 1]], [-0.0315, 0, 0, 0, 0]
    )
    pose = Pose.from_rvec_tvec([0.14, 0.23, 0.13], [-145.28, -36.5, 67.92])
    return RigCalibration(RigModel.single(cam, proj, pose), (0.28,), 0.46, 0.42, "unit test <rig> & more")


# -- the real SLStudio file --------------------------------------------------------------


@pytest.mark.realdata
def test_slstudio_calibration_file():
    if not SLSTUDIO_FILE.is_file():
        pytest.skip(f"SLStudio example data not found at {SLSTUDIO_FILE}")
    calib = load_rig_calibration(SLSTUDIO_FILE)
    assert "slstudio" in calib.source
    cam, proj = calib.model.cameras[0], calib.model.projector
    assert cam.fx == pytest.approx(2195.12036, rel=FLOAT32_REL)
    assert cam.fy == pytest.approx(2195.12036, rel=FLOAT32_REL)
    assert (cam.cx, cam.cy) == (843.5, 675.5)
    assert cam.distortion[0] == pytest.approx(-5.80352657e-02, rel=FLOAT32_REL)
    assert cam.size == ImageSize(1688, 1352)
    assert proj.size == ImageSize(1824, 1140)
    assert proj.fx == pytest.approx(2601.52563, rel=FLOAT32_REL)
    assert proj.cy == pytest.approx(1109.11121, rel=FLOAT32_REL)
    pose = calib.model.proj_from_cam(0)
    np.testing.assert_allclose(pose.translation_mm, [-145.282562, -36.4983406, 67.9231644], rtol=FLOAT32_REL)
    r = pose.rotation
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=ORTHO_TOL)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=ORTHO_TOL)
    stored = np.array(
        [
            [9.64402318e-01, -1.20346159e-01, 2.35467508e-01],
            [1.53437316e-01, 9.79882836e-01, -1.27619177e-01],
            [-2.15372086e-01, 1.59205735e-01, 9.63466883e-01],
        ]
    )
    np.testing.assert_allclose(r, stored, atol=1e-6)  # re-orthonormalization moved it by float32 round-off only
    assert calib.camera_rms_px == pytest.approx((0.282,), abs=ERROR_TOL_PX)
    assert calib.projector_rms_px == pytest.approx(0.463, abs=ERROR_TOL_PX)
    assert calib.stereo_rms_px == pytest.approx(0.422, abs=ERROR_TOL_PX)
    # The camera looks at a scene about 400-600 mm away that the projector lights.
    centre = np.array([0.0, 0.0, 500.0])
    assert proj.contains(proj.project(pose.apply(centre)))


# -- round trips ----------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".xml", ".yml", ".yaml"])
def test_save_load_round_trip_is_exact(tmp_path, suffix):
    calib = _calib()
    path = save_opencv_calibration(tmp_path / f"calib{suffix}", calib)
    back = load_opencv_calibration(path)
    for a, b in ((calib.model.cameras[0], back.model.cameras[0]), (calib.model.projector, back.model.projector)):
        assert a.size == b.size
        np.testing.assert_array_equal(a.matrix, b.matrix)
        np.testing.assert_array_equal(a.distortion, b.distortion)
    np.testing.assert_array_equal(back.model.proj_from_cam().rotation, calib.model.proj_from_cam().rotation)
    np.testing.assert_array_equal(back.model.proj_from_cam().translation_mm, calib.model.proj_from_cam().translation_mm)
    assert (back.camera_rms_px, back.projector_rms_px, back.stereo_rms_px) == (
        calib.camera_rms_px,
        calib.projector_rms_px,
        calib.stereo_rms_px,
    )
    assert "slstudio" in back.source and calib.source in back.source
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"calib{suffix}"]


def test_saved_file_has_slstudio_keys(tmp_path):
    path = save_opencv_calibration(tmp_path / "calibration.xml", RigCalibration(_calib().model))
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    keys = set(fs.root().keys())
    fs.release()
    assert keys == {"Kc", "kc", "Kp", "kp", "Rp", "Tp", "frameWidth", "frameHeight", "screenResX", "screenResY"}


def test_save_keeps_the_pose_not_the_world_frame(tmp_path):
    calib = _calib()
    cam_from_world = Pose.from_rvec_tvec([0.3, 0, 0], [10, 20, 30])
    model = RigModel(
        calib.model.projector,
        calib.model.cameras,
        calib.model.proj_from_cam() @ cam_from_world,
        (cam_from_world,),
    )
    back = load_opencv_calibration(save_opencv_calibration(tmp_path / "c.xml", RigCalibration(model)))
    np.testing.assert_allclose(back.model.proj_from_cam().matrix, model.proj_from_cam().matrix, atol=1e-12)
    np.testing.assert_array_equal(back.model.cams_from_world[0].matrix, np.eye(4))


def test_save_refuses_overwrite_and_multi_camera(tmp_path):
    path = save_opencv_calibration(tmp_path / "c.yml", _calib())
    with pytest.raises(OutputExistsError):
        save_opencv_calibration(path, _calib())
    save_opencv_calibration(path, _calib(), overwrite=True)
    m = _calib().model
    two = RigModel(m.projector, m.cameras * 2, m.proj_from_world, m.cams_from_world * 2)
    with pytest.raises(InputError, match="one camera"):
        save_opencv_calibration(tmp_path / "two.xml", RigCalibration(two))
    with pytest.raises(InputError, match="ending in"):
        save_opencv_calibration(tmp_path / "c.json", _calib())


# -- rotations stored in single precision ----------------------------------------------------


def _slstudio_entries(rotation: np.ndarray) -> dict:
    return {
        "Kc": np.array([[1000.0, 0, 320], [0, 1000, 240], [0, 0, 1]], np.float32),
        "kc": np.zeros((5, 1), np.float32),
        "Kp": np.array([[1200.0, 0, 400], [0, 1200, 500], [0, 0, 1]], np.float32),
        "kp": np.zeros((5, 1), np.float32),
        "Rp": rotation,
        "Tp": np.array([[-100.0], [0], [10]], np.float32),
        "frameWidth": 640,
        "frameHeight": 480,
        "screenResX": 800,
        "screenResY": 600,
    }


def test_float32_rotation_is_reorthonormalized(tmp_path):
    exact = Pose.from_rvec_tvec([0.2, -0.4, 0.1], [0, 0, 0]).rotation
    stored = exact.astype(np.float32)
    path = _write(tmp_path / "c.xml", _slstudio_entries(stored))
    r = load_opencv_calibration(path).model.proj_from_cam().rotation
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=ORTHO_TOL)
    np.testing.assert_allclose(r, exact, atol=4 * FLOAT32_REL)


@pytest.mark.parametrize(
    ("rotation", "message"),
    [
        (np.eye(3) * 1.001, "not a rotation"),
        (np.diag([1.0, 1.0, -1.0]), "reflection"),
        (np.eye(2), "3x3"),
    ],
)
def test_bad_rotation_is_a_format_error(tmp_path, rotation, message):
    path = _write(tmp_path / "c.xml", _slstudio_entries(rotation))
    with pytest.raises(FileFormatError, match=message):
        load_opencv_calibration(path)


# -- other key sets ---------------------------------------------------------------------------


def test_opencv_stereo_key_set(tmp_path):
    calib = _calib()
    cam, proj, pose = calib.model.cameras[0], calib.model.projector, calib.model.proj_from_cam()
    entries = {
        "K1": cam.matrix.copy(),
        "D1": cam.distortion.reshape(1, 5).copy(),
        "K2": proj.matrix.copy(),
        "D2": np.append(proj.distortion, [0.0, 0.0, 0.0]).reshape(1, 8),  # rational model, unused terms zero
        "R": pose.rotation.copy(),
        "T": pose.translation_mm.reshape(3, 1).copy(),
        "rms": 0.5,
        "image_width": 1688,
        "image_height": 1352,
        "projector_width": 1824,
        "projector_height": 1140,
    }
    back = load_opencv_calibration(_write(tmp_path / "stereo.yml", entries))
    assert "opencv-stereo" in back.source
    np.testing.assert_array_equal(back.model.cameras[0].matrix, cam.matrix)
    np.testing.assert_array_equal(back.model.projector.distortion, proj.distortion)
    np.testing.assert_array_equal(back.model.proj_from_cam().translation_mm, pose.translation_mm)
    assert back.stereo_rms_px == 0.5 and back.camera_rms_px is None


def test_opencv_camera_key_set_with_sizes_given(tmp_path):
    calib = _calib()
    cam, proj, pose = calib.model.cameras[0], calib.model.projector, calib.model.proj_from_cam()
    entries = {
        "camera_matrix": cam.matrix.copy(),
        "distortion_coefficients": cam.distortion[:4].reshape(4, 1).copy(),
        "avg_reprojection_error": 0.3,
        "projector_matrix": proj.matrix.copy(),
        "projector_distortion_coefficients": proj.distortion.reshape(5, 1).copy(),
        "R": pose.rotation.copy(),
        "T": pose.translation_mm.reshape(1, 3).copy(),
    }
    path = _write(tmp_path / "c.xml", entries)
    with pytest.raises(FileFormatError, match="image_width"):
        load_opencv_calibration(path)
    back = load_opencv_calibration(path, camera_size=ImageSize(1688, 1352), projector_size=ImageSize(1824, 1140))
    assert "opencv-camera" in back.source
    assert back.model.cameras[0].size == ImageSize(1688, 1352)
    np.testing.assert_array_equal(back.model.cameras[0].distortion, np.append(cam.distortion[:4], 0.0))
    assert back.camera_rms_px == (0.3,) and back.projector_rms_px is None


def test_camera_only_file_lists_keys_found_and_expected(tmp_path):
    entries = {
        "camera_matrix": np.eye(3),
        "distortion_coefficients": np.zeros((5, 1)),
        "image_width": 640,
        "image_height": 480,
    }
    path = _write(tmp_path / "camera.xml", entries)
    with pytest.raises(FileFormatError) as info:
        load_opencv_calibration(path)
    msg = str(info.value)
    assert "Keys found: camera_matrix, distortion_coefficients, image_height, image_width" in msg
    for name in OPENCV_KEY_SETS:
        assert f"{name}:" in msg
    assert "missing: projector_matrix, projector_distortion_coefficients" in msg
    assert "Kc" in msg


def test_unsupported_distortion_terms(tmp_path):
    entries = _slstudio_entries(np.eye(3))
    entries["kc"] = np.array([[0.1, 0, 0, 0, 0, 0.02, 0, 0]])
    with pytest.raises(FileFormatError, match="after k3"):
        load_opencv_calibration(_write(tmp_path / "c.xml", entries))


def test_wrong_value_types(tmp_path):
    entries = _slstudio_entries(np.eye(3))
    entries["frameWidth"] = 640.5
    with pytest.raises(FileFormatError, match="frameWidth"):
        load_opencv_calibration(_write(tmp_path / "a.xml", entries))
    entries = _slstudio_entries(np.eye(3))
    entries["Kc"] = "not a matrix"
    with pytest.raises(FileFormatError, match="'Kc'"):
        load_opencv_calibration(_write(tmp_path / "b.xml", entries))
    entries = _slstudio_entries(np.eye(3))
    entries["stereo_error"] = -0.2
    with pytest.raises(FileFormatError, match="stereo_error"):
        load_opencv_calibration(_write(tmp_path / "c.xml", entries))


def test_unreadable_and_missing_files(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text('<?xml version="1.0"?>\n<opencv_storage>\n<a>1</a\n')
    with pytest.raises(FileFormatError, match=r"bad\.xml"):
        load_opencv_calibration(bad)
    with pytest.raises(MissingFileError):
        load_opencv_calibration(tmp_path / "absent.xml")
    (tmp_path / "c.txt").write_text("x")
    with pytest.raises(InputError):
        load_opencv_calibration(tmp_path / "c.txt")
    with pytest.raises(InputError, match="camera_size"):
        load_opencv_calibration(bad, camera_size=(640, 480))


@pytest.mark.realdata
def test_slstudio_point_cloud_agrees_with_the_pose_convention():
    """The published skull cloud lies on projector column boundaries only if Rp, Tp are proj_from_cam.

    SLStudio decodes Gray-code edges (code words of 2 columns: boundaries at u_p = 2k + 1.5
    in the pixel-centre convention) in undistorted images, so under the loaded calibration each
    published point projects, with the pinhole projector, onto such a boundary, and, with the
    pinhole camera, onto its own pixel row.
    """
    cloud = SLSTUDIO_CALIBRATION.parent / "skull_gray" / "pointCloud.mat"
    if not (SLSTUDIO_FILE.is_file() and cloud.is_file()):
        pytest.skip(f"SLStudio example data not found under {SLSTUDIO_CALIBRATION.parent}")
    scipy_io = pytest.importorskip("scipy.io")
    xyz = scipy_io.loadmat(str(cloud))["xyz"]
    valid = np.isfinite(xyz).all(axis=-1)
    rows, _ = np.nonzero(valid)
    calib = load_opencv_calibration(SLSTUDIO_FILE)
    cam, proj, pose = calib.model.cameras[0], calib.model.projector, calib.model.proj_from_cam()
    # SLStudio computes in float32: ~1e-7 relative at ~1000 px and ~500 mm.
    column_tol_px, row_tol_px = 5e-5, 5e-6
    u_proj = CameraModel(proj.size, proj.matrix).project(pose.apply(xyz[valid]))[:, 0]
    offset = (u_proj - 1.5) / 2
    assert np.abs(offset - np.round(offset)).max() * 2 < column_tol_px
    v_cam = CameraModel(cam.size, cam.matrix).project(xyz[valid])[:, 1]
    assert np.abs(v_cam - rows).max() < row_tol_px
    # With the inverse pose the points would be nowhere near column boundaries.
    wrong = CameraModel(proj.size, proj.matrix).project(pose.inverse().apply(xyz[valid]))[:, 0]
    wrong_offset = (wrong - 1.5) / 2
    assert np.median(np.abs(wrong_offset - np.round(wrong_offset))) * 2 > 0.1
