"""Camera-pair (stereo) calibrations as OpenCV writes them, and the calibrated camera set they give.

A stereo calibration describes two cameras and the pose between them; no projector.
OpenCV's ``cv2.stereoCalibrate`` returns camera matrices, distortion vectors and ``R``, ``T``
with ``X_2 = R @ X_1 + T`` (``cam1_from_cam0`` in lightscan's zero-based names), and
programs store them in ``cv::FileStorage`` files (YAML or XML) under one of a few key
conventions. :func:`load_opencv_stereo_calibration` reads any of them, from one file or
from the two files of OpenCV's ``stereo_calib`` sample (``intrinsics.yml`` and
``extrinsics.yml``); the keys of all files given are merged.

============  ==========================================================  ===============
role          accepted keys (first present wins)                          unit
============  ==========================================================  ===============
camera 0      ``M1``, ``K1``, ``cameraMatrix1``, ``camera_matrix_1``      px (3x3)
lens 0        ``D1``, ``distCoeffs1``, ``dist_coeffs_1``, ``dist1``       (4-14 values)
camera 1      ``M2``, ``K2``, ``cameraMatrix2``, ``camera_matrix_2``      px (3x3)
lens 1        ``D2``, ``distCoeffs2``, ``dist_coeffs_2``, ``dist2``       (4-14 values)
pose          ``R`` (3x3 or a 3-vector Rodrigues rotation), ``T``        mm
image size    ``image_width`` + ``image_height``, ``imageSize``,          px
              ``image_size``, ``width`` + ``height``
error         ``rms``, ``stereo_rms``, ``reprojection_error``              px
============  ==========================================================  ===============

The size may instead be given to the reader (``image_size=``); OpenCV's sample does not
store it. ``T`` is in the unit of the board's square size used in the calibration, which
must be millimetres. Distortion vectors are accepted when every coefficient after ``k3``
is zero (lightscan's lens model has ``k1, k2, p1, p2, k3``); a camera matrix whose
principal point lies outside the image size is refused (a calibration for another
resolution).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import CalibrationError, FileFormatError, InputError, MissingFileError
from lightscan._core.files import atomic_write_text
from lightscan._core.types import ImageSize
from lightscan.calibrate.opencv_storage import _SUFFIXES, _lens, _matrix, _open, _real, _rotation
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

__all__ = [
    "STEREO_KEYS",
    "STEREO_RIG_VERSION",
    "StereoRig",
    "load_opencv_stereo_calibration",
    "load_stereo_rig",
    "save_stereo_rig",
]

#: Version of the JSON document of :meth:`StereoRig.to_dict`.
STEREO_RIG_VERSION = 1

#: Key names per role, tried in this order (see the module notes).
STEREO_KEYS: dict[str, tuple[str, ...]] = {
    "matrix0": ("M1", "K1", "cameraMatrix1", "camera_matrix_1"),
    "distortion0": ("D1", "distCoeffs1", "dist_coeffs_1", "dist1"),
    "matrix1": ("M2", "K2", "cameraMatrix2", "camera_matrix_2"),
    "distortion1": ("D2", "distCoeffs2", "dist_coeffs_2", "dist2"),
    "rotation": ("R",),
    "translation": ("T",),
    "error": ("rms", "stereo_rms", "reprojection_error"),
}
_SIZE_PAIRS = (("image_width", "image_height"), ("width", "height"))
_SIZE_VECTORS = ("imageSize", "image_size")


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Calibrated cameras that see one scene; no projector.

    Attributes
    ----------
    cameras : tuple of CameraModel
        Two or more cameras (intrinsics, image size, distortion).
    cams_from_world : tuple of Pose
        ``cam_i_from_world`` (mm); the world frame is camera 0's frame for files read
        by :func:`load_opencv_stereo_calibration`.
    rms_px : float or None
        RMS reprojection error of the stereo calibration (px), when known.
    source : str
        Free text on where the calibration comes from.

    Raises
    ------
    InputError
        Fewer than two cameras, one pose per camera missing, or a negative error.
    """

    cameras: tuple[CameraModel, ...]
    cams_from_world: tuple[Pose, ...]
    rms_px: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "cams_from_world", tuple(self.cams_from_world))
        if len(self.cameras) < 2:
            raise InputError(f"StereoRig.cameras: expected at least two cameras, got {len(self.cameras)}")
        if len(self.cams_from_world) != len(self.cameras):
            raise InputError(
                f"StereoRig: expected one pose per camera, got {len(self.cameras)} cameras "
                f"and {len(self.cams_from_world)} poses"
            )
        for i, (cam, pose) in enumerate(zip(self.cameras, self.cams_from_world, strict=True)):
            if not isinstance(cam, CameraModel):
                raise InputError(f"StereoRig.cameras[{i}]: expected a CameraModel, got {type(cam).__name__}")
            if not isinstance(pose, Pose):
                raise InputError(f"StereoRig.cams_from_world[{i}]: expected a Pose, got {type(pose).__name__}")
        if self.rms_px is not None and not (np.isfinite(self.rms_px) and self.rms_px >= 0):
            raise InputError(f"StereoRig.rms_px: expected a finite number >= 0 (px) or None, got {self.rms_px!r}")
        if not isinstance(self.source, str):
            raise InputError(f"StereoRig.source: expected a string, got {type(self.source).__name__}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StereoRig):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def baseline_mm(self, index: int = 1) -> float:
        """Distance between the centres of camera 0 and camera ``index`` (mm)."""
        if not 0 <= index < self.n_cameras:
            raise InputError(f"index: expected 0..{self.n_cameras - 1}, got {index!r}")
        c0 = self.cams_from_world[0].inverse().translation_mm
        ci = self.cams_from_world[index].inverse().translation_mm
        return float(np.linalg.norm(ci - c0))

    def check_capture_size(self, index: int, height: int, width: int) -> None:
        """Raise :class:`CalibrationError` when captures of camera ``index`` are not its image size."""
        size = self.cameras[index].size
        if (size.height, size.width) != (height, width):
            raise CalibrationError(
                f"camera {index}: the stereo calibration is for {size.width}x{size.height} images, "
                f"the captures are {width}x{height}"
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": STEREO_RIG_VERSION,
            "kind": "stereo",
            "cameras": [
                {"model": c.to_dict(), "cam_from_world": p.to_dict()}
                for c, p in zip(self.cameras, self.cams_from_world, strict=True)
            ],
            "rms_px": self.rms_px,
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StereoRig:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            For a document of another kind or version, or malformed entries.
        """
        if not isinstance(data, dict):
            raise InputError(f"StereoRig: expected a mapping, got {type(data).__name__}")
        if data.get("kind") != "stereo" or data.get("version") != STEREO_RIG_VERSION:
            raise InputError(
                f"StereoRig: expected kind 'stereo' version {STEREO_RIG_VERSION}, "
                f"got kind {data.get('kind')!r} version {data.get('version')!r}"
            )
        try:
            cams = data["cameras"]
            return cls(
                tuple(CameraModel.from_dict(c["model"]) for c in cams),
                tuple(Pose.from_dict(c["cam_from_world"]) for c in cams),
                None if data.get("rms_px") is None else float(data["rms_px"]),
                str(data.get("source", "")),
            )
        except (KeyError, TypeError) as exc:
            raise InputError(f"StereoRig: malformed document ({exc})") from None


def save_stereo_rig(path: str | os.PathLike[str], rig: StereoRig, *, overwrite: bool = False) -> Path:
    """Write a :class:`StereoRig` as JSON, atomically.

    Raises
    ------
    InputError
        When ``rig`` is not a StereoRig.
    OutputExistsError
        When ``path`` exists and ``overwrite`` is False.
    """
    import json

    if not isinstance(rig, StereoRig):
        raise InputError(f"rig: expected a StereoRig, got {type(rig).__name__}")
    return atomic_write_text(path, json.dumps(rig.to_dict(), indent=2) + "\n", overwrite=overwrite)


def load_stereo_rig(path: str | os.PathLike[str]) -> StereoRig:
    """Read a :class:`StereoRig` JSON file (see :func:`save_stereo_rig`).

    Raises
    ------
    MissingFileError
        When ``path`` does not exist.
    FileFormatError
        When it is not JSON or not a stereo rig document.
    """
    import json

    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"path: no stereo rig file at {p}")
    try:
        return StereoRig.from_dict(json.loads(p.read_text(encoding="utf-8")))
    except (json.JSONDecodeError, UnicodeDecodeError, InputError) as exc:
        raise FileFormatError(f"{p}: not a stereo rig file ({exc})") from None


def _first_key(present: dict[str, Any], role: str) -> tuple[str, Any] | None:
    for key in STEREO_KEYS[role]:
        if key in present:
            return key, present[key]
    return None


def _file_size(present: dict[str, Any]) -> ImageSize | None:
    for wk, hk in _SIZE_PAIRS:
        if wk in present and hk in present:
            values = []
            for key in (wk, hk):
                fs, path = present[key]
                value = _real(fs, key, path)
                if value != int(value) or value < 1:
                    raise FileFormatError(f"{path}: key {key!r}: expected a positive integer (px), got {value!r}")
                values.append(int(value))
            return ImageSize(values[0], values[1])
    for key in _SIZE_VECTORS:
        if key in present:
            fs, path = present[key]
            node = fs.getNode(key)
            if node.isSeq():
                values = [node.at(i).real() for i in range(node.size())]
            elif node.isMap():
                values = _matrix(fs, key, path).reshape(-1).tolist()
            else:
                values = []
            if len(values) != 2 or any(v != int(v) or v < 1 for v in values):
                raise FileFormatError(f"{path}: key {key!r}: expected [width, height] in px, got {values!r}")
            return ImageSize(int(values[0]), int(values[1]))
    return None


def _stereo_rotation(fs: Any, key: str, path: Path) -> np.ndarray:
    import cv2

    r = _matrix(fs, key, path)
    if r.size == 3:
        r, _ = cv2.Rodrigues(r.reshape(3, 1))
    return _rotation(np.asarray(r, dtype=np.float64), key, path)


def _check_principal_point(camera: CameraModel, index: int, where: str) -> None:
    size = camera.size
    if not (0 <= camera.cx <= size.width - 1 and 0 <= camera.cy <= size.height - 1):
        raise CalibrationError(
            f"{where}: camera {index}'s principal point ({camera.cx:.1f}, {camera.cy:.1f}) px lies outside "
            f"the {size.width}x{size.height} image: the calibration is for another image size"
        )


def load_opencv_stereo_calibration(
    paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    *,
    image_size: ImageSize | None = None,
) -> StereoRig:
    """Read a two-camera calibration from OpenCV FileStorage files (XML or YAML).

    Parameters
    ----------
    paths : path or sequence of paths
        One file with every key, or several whose keys are merged (e.g. OpenCV's
        ``intrinsics.yml`` and ``extrinsics.yml``); a key in two files is taken from the first.
    image_size : ImageSize, optional
        The size of both cameras' images (px), used instead of (or when the files lack)
        the size keys.

    Returns
    -------
    StereoRig
        Camera 0 at the world origin, camera 1 at ``cam1_from_cam0 = (R, T)``.

    Raises
    ------
    MissingFileError
        When a file does not exist.
    FileFormatError
        When OpenCV cannot parse a file, a role has none of its keys (the message lists
        the keys found and the keys accepted), there is no image size, or a value is
        malformed (wrong shape, a non-rotation, unsupported distortion).
    CalibrationError
        When a principal point lies outside the image size (a calibration for another size).
    InputError
        For an unsupported suffix or an ``image_size`` that is not an ImageSize.

    Examples
    --------
    >>> rig = load_opencv_stereo_calibration(["intrinsics.yml", "extrinsics.yml"],
    ...                                      image_size=ImageSize(1280, 1024))  # doctest: +SKIP
    >>> round(rig.baseline_mm(), 1)  # doctest: +SKIP
    300.0
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files = [Path(p) for p in paths]
    if not files:
        raise InputError("paths: expected at least one calibration file, got none")
    if image_size is not None and not isinstance(image_size, ImageSize):
        raise InputError(f"image_size: expected an ImageSize or None, got {type(image_size).__name__}")
    for path in files:
        if not path.exists():
            raise MissingFileError(f"paths: no calibration file at {path}")
        if path.suffix.lower() not in _SUFFIXES:
            raise InputError(f"paths: expected names ending in one of {list(_SUFFIXES)}, got {path.name!r}")
        if not path.is_file():
            raise FileFormatError(f"{path}: expected a file, got a directory")
    storages = [_open(path) for path in files]
    try:
        present: dict[str, Any] = {}
        for fs, path in zip(storages, files, strict=True):
            for key in fs.root().keys():
                present.setdefault(key, (fs, path))
        where = ", ".join(p.name for p in files)
        found: dict[str, tuple[str, Any]] = {}
        for role in ("matrix0", "distortion0", "matrix1", "distortion1", "rotation", "translation"):
            hit = _first_key(present, role)
            if hit is None:
                raise FileFormatError(
                    f"{where}: no stereo calibration: none of the keys {list(STEREO_KEYS[role])} "
                    f"({role}) is present. Keys found: {', '.join(sorted(present)) or 'none'}"
                )
            found[role] = hit
        size = image_size if image_size is not None else _file_size(present)
        if size is None:
            raise FileFormatError(
                f"{where}: no image size: expected keys image_width/image_height, width/height, imageSize or "
                "image_size, or give image_size"
            )
        cameras = []
        for i in (0, 1):
            mkey, (mfs, mpath) = found[f"matrix{i}"]
            dkey, (dfs, dpath) = found[f"distortion{i}"]
            if mfs is not dfs:
                # _lens reads both keys from one storage: read each from its own file.
                k = _matrix(mfs, mkey, mpath)
                d = _matrix(dfs, dkey, dpath).reshape(-1)
                cam = _lens_from_arrays(k, d, size, mkey, dkey, where)
            else:
                cam = _lens(mfs, mkey, dkey, size, mpath)
            _check_principal_point(cam, i, where)
            cameras.append(cam)
        rkey, (rfs, rpath) = found["rotation"]
        tkey, (tfs, tpath) = found["translation"]
        rotation = _stereo_rotation(rfs, rkey, rpath)
        translation = _matrix(tfs, tkey, tpath).reshape(-1)
        if translation.size != 3 or not np.all(np.isfinite(translation)):
            raise FileFormatError(f"{tpath}: key {tkey!r}: expected a finite 3-vector (mm)")
        if not np.linalg.norm(translation) > 0:
            raise FileFormatError(f"{tpath}: key {tkey!r}: the two cameras are at the same place (T = 0)")
        rms = None
        err = _first_key(present, "error")
        if err is not None:
            ekey, (efs, epath) = err
            rms = _real(efs, ekey, epath)
            if not (np.isfinite(rms) and rms >= 0):
                raise FileFormatError(f"{epath}: key {ekey!r}: expected an RMS error >= 0 (px), got {rms!r}")
        keys_used = "/".join(found[r][0] for r in ("matrix0", "distortion0", "matrix1", "distortion1"))
    finally:
        for fs in storages:
            fs.release()
    return StereoRig(
        (cameras[0], cameras[1]),
        (Pose.identity(), Pose(rotation, translation)),
        rms,
        f"OpenCV stereo calibration {where} ({keys_used}, R, T)",
    )


def _lens_from_arrays(k: np.ndarray, d: np.ndarray, size: ImageSize, mkey: str, dkey: str, where: str) -> CameraModel:
    if k.shape != (3, 3):
        raise FileFormatError(f"{where}: key {mkey!r}: expected a 3x3 camera matrix, got shape {k.shape}")
    if d.size not in (4, 5, 8, 12, 14):
        raise FileFormatError(
            f"{where}: key {dkey!r}: expected 4, 5, 8, 12 or 14 distortion coefficients, got {d.size}"
        )
    if np.any(d[5:] != 0):
        raise FileFormatError(
            f"{where}: key {dkey!r}: coefficients after k3 are not zero ({d[5:].tolist()}); "
            "lightscan's lens model has k1, k2, p1, p2, k3 only"
        )
    d5 = np.zeros(5)
    d5[: min(5, d.size)] = d[:5]
    try:
        return CameraModel(size, k, d5)
    except InputError as exc:
        raise FileFormatError(f"{where}: keys {mkey!r}/{dkey!r}: {exc}") from None
