"""OpenCV-written stereo calibrations (cv2.FileStorage, YAML and XML) read back into a StereoRig."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lightscan._core.errors import CalibrationError, FileFormatError, MissingFileError
from lightscan._core.types import ImageSize
from lightscan.calibrate.opencv_stereo import (
    StereoRig,
    load_opencv_stereo_calibration,
    load_stereo_rig,
    save_stereo_rig,
)
from lightscan.sim.default_rig import scaled_rig_model

SIZE = ImageSize(320, 256)
K1 = np.array([[625.0, 0.0, 159.5], [0.0, 626.0, 127.5], [0.0, 0.0, 1.0]])
K2 = np.array([[630.0, 0.0, 161.0], [0.0, 629.0, 126.0], [0.0, 0.0, 1.0]])
D1 = np.array([[-0.05, 0.01, 0.001, -0.0005, 0.002]])
D2 = np.array([[-0.04, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # the rational model's 8, k4..k6 zero
RVEC = np.array([[0.0], [-0.55], [0.01]])
R, _ = cv2.Rodrigues(RVEC)
T = np.array([[-280.0], [1.5], [75.0]])
#: Double-precision FileStorage round trip (OpenCV writes 16-17 significant digits).
EXACT = 1e-12


def _write(path: Path, entries: dict[str, object]) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        fs.write(key, value)
    fs.release()
    return path


def _check(rig: StereoRig, k2: np.ndarray = K2) -> None:
    assert rig.n_cameras == 2
    assert rig.cameras[0].size == SIZE and rig.cameras[1].size == SIZE
    np.testing.assert_allclose(rig.cameras[0].matrix, K1, atol=EXACT)
    np.testing.assert_allclose(rig.cameras[1].matrix, k2, atol=EXACT)
    np.testing.assert_allclose(rig.cameras[0].distortion, D1.ravel(), atol=EXACT)
    np.testing.assert_allclose(rig.cameras[1].distortion, D2.ravel()[:5], atol=EXACT)
    assert rig.cams_from_world[0].rotation.tolist() == np.eye(3).tolist()
    np.testing.assert_allclose(rig.cams_from_world[1].rotation, R, atol=1e-12)
    np.testing.assert_allclose(rig.cams_from_world[1].translation_mm, T.ravel(), atol=EXACT)
    assert rig.baseline_mm() == pytest.approx(float(np.linalg.norm(T)), abs=1e-9)


@pytest.mark.parametrize("suffix", [".yml", ".yaml", ".xml"])
def test_one_file_with_m1_d1_and_image_size_keys(tmp_path: Path, suffix: str) -> None:
    path = _write(
        tmp_path / f"stereo{suffix}",
        {
            "M1": K1,
            "D1": D1,
            "M2": K2,
            "D2": D2,
            "R": R,
            "T": T,
            "image_width": SIZE.width,
            "image_height": SIZE.height,
            "rms": 0.31,
        },
    )
    rig = load_opencv_stereo_calibration(path)
    _check(rig)
    assert rig.rms_px == pytest.approx(0.31)


def test_opencv_sample_intrinsics_and_extrinsics_files(tmp_path: Path) -> None:
    """OpenCV's stereo_calib sample: intrinsics.yml (M1 D1 M2 D2) and extrinsics.yml (R T R1 R2 P1 P2 Q), no size."""
    intr = _write(tmp_path / "intrinsics.yml", {"M1": K1, "D1": D1, "M2": K2, "D2": D2})
    extr = _write(
        tmp_path / "extrinsics.yml",
        {"R": R, "T": T, "R1": np.eye(3), "R2": np.eye(3), "P1": np.eye(3, 4), "P2": np.eye(3, 4), "Q": np.eye(4)},
    )
    with pytest.raises(FileFormatError, match="no image size"):
        load_opencv_stereo_calibration([intr, extr])
    rig = load_opencv_stereo_calibration([intr, extr], image_size=SIZE)
    _check(rig)
    assert rig.rms_px is None


def test_camera_matrix_names_rodrigues_rotation_and_size_vector(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "calib.xml",
        {
            "cameraMatrix1": K1,
            "distCoeffs1": D1,
            "cameraMatrix2": K2,
            "distCoeffs2": D2,
            "R": RVEC,
            "T": T,
            "imageSize": np.array([[SIZE.width, SIZE.height]], dtype=np.float64),
        },
    )
    _check(load_opencv_stereo_calibration(path))


def test_k1_k2_names(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "calib.yaml",
        {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": R, "T": T, "width": SIZE.width, "height": SIZE.height},
    )
    _check(load_opencv_stereo_calibration(path))


def test_calibration_of_a_virtual_rig_from_cv2_stereo_calibrate_layout(tmp_path: Path) -> None:
    """The virtual two-camera rig written as OpenCV writes stereoCalibrate's output reads back exactly."""
    model = scaled_rig_model(0.25, n_cameras=2)
    c0, c1 = model.cameras
    pose = model.cams_from_world[1]
    path = _write(
        tmp_path / "rig.yml",
        {
            "M1": c0.matrix,
            "D1": c0.distortion.reshape(1, 5),
            "M2": c1.matrix,
            "D2": c1.distortion.reshape(1, 5),
            "R": pose.rotation,
            "T": pose.translation_mm.reshape(3, 1),
            "image_width": c0.size.width,
            "image_height": c0.size.height,
        },
    )
    rig = load_opencv_stereo_calibration(path)
    np.testing.assert_allclose(rig.cams_from_world[1].rotation, pose.rotation, atol=EXACT)
    np.testing.assert_allclose(rig.cams_from_world[1].translation_mm, pose.translation_mm, atol=EXACT)
    assert rig.cameras[1] == c1


def test_json_round_trip(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "s.yml",
        {"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": T, "image_width": 320, "image_height": 256},
    )
    rig = load_opencv_stereo_calibration(path)
    out = save_stereo_rig(tmp_path / "stereo.json", rig)
    assert load_stereo_rig(out) == rig
    assert StereoRig.from_dict(rig.to_dict()) == rig


def test_missing_keys_are_named(tmp_path: Path) -> None:
    path = _write(tmp_path / "s.yml", {"M1": K1, "D1": D1, "M2": K2, "R": R, "T": T})
    with pytest.raises(FileFormatError, match=r"D2.*distortion1.*Keys found: D1, M1, M2, R, T"):
        load_opencv_stereo_calibration(path, image_size=SIZE)


def test_calibration_for_another_image_size_is_refused(tmp_path: Path) -> None:
    """A 1280x1024 calibration (principal point near 640, 512) given as 320x256 images."""
    big = np.array([[2500.0, 0, 639.5], [0, 2500.0, 511.5], [0, 0, 1]])
    path = _write(tmp_path / "s.yml", {"M1": big, "D1": D1, "M2": big, "D2": D1, "R": R, "T": T})
    with pytest.raises(CalibrationError, match="another image size"):
        load_opencv_stereo_calibration(path, image_size=SIZE)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError):
        load_opencv_stereo_calibration(tmp_path / "none.yml")
    bad = tmp_path / "bad.yml"
    bad.write_text("not: [a, valid\n")
    with pytest.raises(FileFormatError):
        load_opencv_stereo_calibration(bad, image_size=SIZE)
    flipped = _write(tmp_path / "f.yml", {"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": -np.eye(3), "T": T})
    with pytest.raises(FileFormatError, match="reflection"):
        load_opencv_stereo_calibration(flipped, image_size=SIZE)
    rational = _write(
        tmp_path / "r.yml",
        {"M1": K1, "D1": np.array([[0.1, 0, 0, 0, 0, 0.3, 0, 0]]), "M2": K2, "D2": D2, "R": R, "T": T},
    )
    with pytest.raises(FileFormatError, match="after k3"):
        load_opencv_stereo_calibration(rational, image_size=SIZE)


def test_one_dimensional_arrays_as_cv2_writes_them(tmp_path: Path) -> None:
    """cv2 writes 1-D arrays (a distortion vector of shape (5,), T of shape (3,)) as !!opencv-nd-matrix."""
    path = _write(
        tmp_path / "s.yml",
        {"M1": K1, "D1": D1.ravel(), "M2": K2, "D2": D2.ravel(), "R": R, "T": T.ravel()},
    )
    assert "opencv-nd-matrix" in path.read_text()
    _check(load_opencv_stereo_calibration(path, image_size=SIZE))
